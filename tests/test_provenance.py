"""Provenance: the commit recorded is the mqme-bench checkout's own, never that of a repository around it."""

from __future__ import annotations

import subprocess

from mqme_bench import atomic, provenance, results


def test_a_foreign_repository_is_never_taken_for_the_package_checkout(tmp_path, monkeypatch):
    subprocess.run(["git", "init", "-q", str(tmp_path)], check=True)
    (tmp_path / "pyproject.toml").write_text('[project]\nname = "someone-else"\n')
    fake = tmp_path / "mqme_bench" / "provenance.py"
    fake.parent.mkdir()
    fake.write_text("")
    monkeypatch.setattr(provenance, "__file__", str(fake))
    monkeypatch.setattr(provenance, "installed_commit", lambda: None)
    assert provenance.package_checkout() is None
    assert provenance.git_state() == (None, None)
    monkeypatch.setattr(provenance, "installed_commit", lambda: "c" * 40)  # pip install git+https://...@<commit>
    assert provenance.git_state() == ("c" * 40, False)


def test_results_still_offers_what_moved_out_of_it():
    assert results.git_state is provenance.git_state and results.hardware_info is provenance.hardware_info
    assert results.method_file_info is provenance.method_file_info and results.MethodFile is provenance.MethodFile
    assert results.write_atomic is atomic.write_atomic and results.current_umask is atomic.current_umask
    assert results.package_checkout is provenance.package_checkout and results.HARDWARE_KEYS == provenance.HARDWARE_KEYS
