"""The guide for a new method, ``docs/adding-a-method.md``, as a newcomer follows it: its commands run as written.

The first section's commands are read from the guide and run, in order, in a temporary checkout
holding only ``docs/method_template.py`` and an empty ``algorithms/``: the template copied in as a
new method, linted, run once with ``--config smoke``, swept over seeds 0-4 and validated as a
submission. The code the guide quotes is the template's, to the character.
"""

from __future__ import annotations

import shlex
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from mqme_bench.protocol import SMOKE
from mqme_bench.results import read_result

ROOT = Path(__file__).resolve().parent.parent
GUIDE = ROOT / "docs" / "adding-a-method.md"
TEMPLATE = ROOT / "docs" / "method_template.py"
FIRST_SECTION = "## Your first method, end to end"


def guide_commands() -> list[list[str]]:
    """The command lines of the first bash block of the guide's first section."""
    section = GUIDE.read_text().split(FIRST_SECTION, 1)[1]
    block = section.split("```bash\n", 1)[1].split("```", 1)[0]
    return [shlex.split(line, comments=True) for line in block.splitlines() if line.strip()]


def python_blocks() -> list[str]:
    """The guide's Python code blocks, dedented."""
    return [textwrap.dedent(b.split("```", 1)[0]) for b in GUIDE.read_text().split("```python\n")[1:]]


def test_the_code_the_guide_quotes_is_the_templates():
    template = TEMPLATE.read_text()
    quoted = [b for b in python_blocks() if b.startswith(("@dataclass", "def "))]
    assert len(quoted) == 2
    for block in quoted:
        assert block in template, block


def test_the_first_section_starts_from_the_template_and_ends_validating_a_smoke_submission():
    commands = guide_commands()
    assert commands[0] == ["cp", "docs/method_template.py", "algorithms/my_method.py"]
    assert ["python", "algorithms/my_method.py", "--config", "smoke"] in commands
    assert commands[-1][:3] == ["mqme-bench", "leaderboard", "validate"]


@pytest.mark.slow
def test_a_newcomer_gets_the_template_through_smoke_and_validate_with_the_guides_commands(tmp_path):
    """Five smoke seeds in subprocesses, two at a time, then their artefacts rescored: 3 min on a loaded 2-core CPU."""
    repo = tmp_path / "checkout"
    (repo / "docs").mkdir(parents=True)
    (repo / "algorithms").mkdir()
    shutil.copyfile(TEMPLATE, repo / "docs" / "method_template.py")
    bin_dir = Path(sys.executable).parent
    outputs = []
    for command in guide_commands():
        cwd = repo
        if command[0] == "ruff":  # the checkout's ruff settings (and first-party mqme_bench): run from ROOT
            command, cwd = [str(bin_dir / "ruff"), *command[1:-1], str(repo / command[-1])], ROOT
        elif command[0] == "python":
            command = [sys.executable, *command[1:]]
        elif command[0] == "mqme-bench":
            command = [str(bin_dir / "mqme-bench"), *command[1:]]
        done = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=900, check=False)
        assert done.returncode == 0, f"{shlex.join(command)}\n{done.stdout}\n{done.stderr}"
        outputs.append(done.stdout)

    first = read_result(repo / "runs" / "my_method__mediumstick__smoke__seed0" / "result.json")
    assert first.config["name"] == SMOKE.name and [p.step for p in first.curve] == [0, 50, 100]
    assert first.method == "my_method" and first.method_args["iterations"] == 3 and first.labels[0].count == 50
    shown = "valid: my_method, held-out mediumstick, smoke config, seeds 0, 1, 2, 3, 4"
    assert shown in outputs[-1] and shown in GUIDE.read_text()
