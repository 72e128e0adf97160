"""Benchmarks are timed by pytest-benchmark; run them with `pytest benchmarks --benchmark-enable`."""
