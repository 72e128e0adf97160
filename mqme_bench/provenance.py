"""Where a result came from: the mqme-bench source (commit, dirty), the method file, the hardware.

``git_state`` is the commit of the checkout the package runs from (or the commit pip recorded
for an install from a git URL), never that of a repository the package merely sits in;
``method_file_info`` hashes the file that produced a result and asks git whether it is tracked
and unmodified; ``hardware_info`` says what ran it (``HARDWARE_KEYS``). Results files
(``mqme_bench.results``) record all three.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import re
import subprocess
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from mqme_bench.atomic import ATOMIC_TEMP

HARDWARE_KEYS: Final = ("platform", "python", "cpu", "cpu_count", "device", "gpu", "torch", "torch_threads")
"""The keys of ``hardware_info`` (a results file's ``hardware``)."""


@dataclass(frozen=True)
class MethodFile:
    """The file that produced a result: ``path``, its ``sha256`` and whether git has it tracked and unmodified."""

    path: str
    sha256: str
    git_clean: bool | None


def package_checkout() -> Path | None:
    """The root of the mqme-bench source checkout this package runs from, or None (an installed release).

    It is the folder above the ``mqme_bench`` package when that folder holds this project's
    ``pyproject.toml`` and a ``.git``: a virtual environment or a dependency inside someone
    else's repository never makes that repository's commit ours.
    """
    root = Path(__file__).resolve().parent.parent
    try:
        if (root / ".git").exists() and 'name = "mqme-bench"' in (root / "pyproject.toml").read_text():
            return root
    except OSError:
        pass
    return None


def _git(root: Path, *args: str) -> str:
    done = subprocess.run(["git", *args], cwd=root, capture_output=True, text=True, check=True, timeout=10)
    return done.stdout


def installed_commit() -> str | None:
    """The commit pip recorded for an install from a git URL (``direct_url.json``'s ``vcs_info``), or None."""
    from importlib import metadata

    try:
        text = metadata.distribution("mqme-bench").read_text("direct_url.json")
        commit = json.loads(text or "{}").get("vcs_info", {}).get("commit_id")
    except (metadata.PackageNotFoundError, ValueError, AttributeError):
        return None
    return commit if isinstance(commit, str) and re.fullmatch(r"[0-9a-f]{40}", commit) else None


def git_state(root: str | os.PathLike | None = None) -> tuple[str | None, bool | None]:
    """(commit, dirty) of the mqme-bench source this package runs from; (None, None) if unknown.

    From a checkout (default: ``package_checkout()``): its HEAD, and dirty if it has uncommitted
    changes or untracked files that are not ignored (other than ``ATOMIC_TEMP``'s). From an install
    out of a git URL: the commit pip recorded (``installed_commit``), not dirty. A release install records None: its
    ``package_version`` names it.
    """
    folder = Path(root) if root is not None else package_checkout()
    if folder is None:
        commit = installed_commit() if root is None else None
        return (commit, False) if commit is not None else (None, None)
    try:
        commit = _git(folder, "rev-parse", "HEAD").strip()
        status = _git(folder, "status", "--porcelain", "--untracked-files=normal")
    except (OSError, subprocess.SubprocessError):
        return None, None
    changes = [line for line in status.splitlines() if line.strip() and not ATOMIC_TEMP.fullmatch(line)]
    return commit, bool(changes)


def method_file_info(path: str | os.PathLike) -> MethodFile:
    """The sha256 of ``path`` and whether it is tracked and unmodified in the package checkout (None outside it)."""
    path = Path(path).resolve()
    sha = hashlib.sha256(path.read_bytes()).hexdigest()
    root = package_checkout()
    if root is None or not path.is_relative_to(root):
        return MethodFile(path=path.name, sha256=sha, git_clean=None)
    rel = str(path.relative_to(root))
    try:
        tracked = _git(root, "ls-files", "--", rel).strip() == rel
        changed = _git(root, "status", "--porcelain", "--", rel).strip() != ""
    except (OSError, subprocess.SubprocessError):
        return MethodFile(path=rel, sha256=sha, git_clean=None)
    return MethodFile(path=rel, sha256=sha, git_clean=tracked and not changed)


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def hardware_info(device: str = "cpu") -> dict[str, Any]:
    """What ran a job: OS, Python, CPU model and usable cores, torch version and threads, device, GPU.

    torch is optional: without it ``torch`` and ``torch_threads`` are null.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:
        cores = os.cpu_count() or 0
    info: dict[str, Any] = {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu": _cpu_name(),
        "cpu_count": cores,
        "device": device,
        "gpu": None,
        "torch": None,
        "torch_threads": None,
    }
    try:
        import torch
    except ImportError:
        return info
    info["torch"], info["torch_threads"] = torch.__version__, torch.get_num_threads()
    if device.startswith("cuda") and torch.cuda.is_available():
        info["gpu"] = torch.cuda.get_device_name(torch.device(device))
    return info
