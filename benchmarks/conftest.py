"""Benchmarks are timed by pytest-benchmark; run them with `pytest benchmarks --benchmark-enable`."""

from __future__ import annotations

import importlib.util
import sys
from collections.abc import Callable
from pathlib import Path
from types import ModuleType

import pytest

ALGORITHMS = Path(__file__).resolve().parent.parent / "algorithms"


@pytest.fixture(scope="session")
def load_algorithm() -> Callable[[str], ModuleType]:
    """``load_algorithm(name)``: ``algorithms/<name>.py`` imported as a module (its ``__main__`` block does not run)."""

    def load(name: str) -> ModuleType:
        spec = importlib.util.spec_from_file_location(f"bench_{name}", ALGORITHMS / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[spec.name] = module  # dataclasses resolve their annotations through sys.modules
        spec.loader.exec_module(module)
        return module

    return load


@pytest.fixture(scope="module")
def one_thread():
    """One torch thread and one numba thread, as ``--torch-threads 1`` sets them in a method run.

    numba's OpenMP layer raises the process's OpenMP thread count to its own (one per core) when
    the renderer first runs in parallel, and torch's intra-op pool follows it.
    """
    torch = pytest.importorskip("torch")
    import numba

    threads, numba_threads = torch.get_num_threads(), numba.get_num_threads()
    torch.set_num_threads(1)
    numba.set_num_threads(1)
    yield
    numba.set_num_threads(numba_threads)
    torch.set_num_threads(threads)
