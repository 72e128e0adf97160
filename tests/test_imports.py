"""The library's modules import one another without a cycle, and the leaderboard's tools need no learning stack.

A reviewer validates a submission and rebuilds the leaderboard with ``mqme-bench leaderboard
validate|build``: neither loads torch, the RL library or the ONNX runtime (``import mqme_bench``
registers the environments, so gymnasium is always there).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "mqme_bench"


def _module_names() -> dict[str, Path]:
    names = {}
    for path in PACKAGE.rglob("*.py"):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return names


def _imports(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Each module's imports of other modules of the package, lazy ones (inside functions) included."""

    def owner(name: str) -> str | None:
        while name not in modules and "." in name:
            name = name.rsplit(".", 1)[0]
        return name if name in modules else None

    edges: dict[str, set[str]] = {m: set() for m in modules}
    for module, path in modules.items():
        for node in ast.walk(ast.parse(path.read_text())):
            targets = []
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                targets = [f"{node.module}.{a.name}" for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            for target in targets:
                found = owner(target) if target.startswith("mqme_bench.") else None
                if found not in (None, module, "mqme_bench"):  # every module imports the package root first
                    edges[module].add(found)
    return edges


def _cycle(edges: dict[str, set[str]]) -> list[str] | None:
    """A cycle of imports (its modules in order, the first again at the end), or None."""
    state: dict[str, str] = {}
    path: list[str] = []

    def visit(module: str) -> list[str] | None:
        state[module], path[len(path) :] = "open", [module]
        for target in sorted(edges[module]):
            if state.get(target) == "open":
                return path[path.index(target) :] + [target]
            if target not in state and (found := visit(target)):
                return found
        state[module] = "done"
        path.pop()
        return None

    for module in sorted(edges):
        if module not in state and (found := visit(module)):
            return found
    return None


def test_no_two_modules_of_the_library_import_each_other_even_lazily():
    edges = _imports(_module_names())
    assert edges["mqme_bench.grid"] >= {"mqme_bench.leaderboard.build", "mqme_bench.method_specs"}  # the check sees
    assert _cycle(edges) is None, " -> ".join(_cycle(edges) or [])


def test_the_cycle_check_finds_a_cycle():
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b"}, "b": set()}) is None


def test_validating_and_building_the_leaderboard_load_no_learning_stack():
    code = (
        "import sys\n"
        "from mqme_bench import cli\n"
        "from mqme_bench.leaderboard import build, submission\n"
        "parser = cli.build_parser()\n"
        "stack = ('torch', 'torchvision', 'stable_baselines3', 'onnxruntime', 'tyro')\n"
        "heavy = [m for m in stack if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "", f"validate/build import {out}"
