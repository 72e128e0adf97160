"""The leaderboard page in a real browser: headless Chromium renders its table and its embedded plots."""

from __future__ import annotations

import html
import json
import re
import shutil
import subprocess
from pathlib import Path
from typing import Final

import imageio.v3 as iio
import numpy as np
import pytest
from conftest import HELD_OUT, set_scores

from mqme_bench.leaderboard import build, plots

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="needs Chromium (apt-get install chromium; .ci/run does)")
HEADER_GREY = (238, 238, 238)  # the table header's background, #eee
PLOT_BLUE = (0, 114, 178)  # Okabe-Ito blue, ground-truth SAC's colour (plots.method_styles)


def _chromium(*args: str) -> subprocess.CompletedProcess:
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--virtual-time-budget=3000"]
    return subprocess.run([CHROMIUM, *flags, *args], capture_output=True, text=True, timeout=120)


def test_the_page_shows_the_table_and_the_plots_without_a_network(tiny_board, tmp_path):
    board = tmp_path / "submissions"
    shutil.copytree(tiny_board, board)
    set_scores(board / f"gt_sac__{HELD_OUT}__quick-custom", [0.4, 0.5, 0.6, 0.5, 0.5])
    build.build(board, tmp_path / "out")
    page = (tmp_path / "out" / "index.html").resolve()
    assert "http://" not in page.read_text() and "https://" not in page.read_text()  # nothing to fetch

    dom = _chromium("--dump-dom", page.as_uri())
    assert dom.returncode == 0, dom.stderr
    # the held-out embodiment's table, and the aggregate's rows on one held-out embodiment (the tiny board's only)
    assert dom.stdout.count('<table class="board"') == 2 and dom.stdout.count("<tr>") >= 4
    assert dom.stdout.count('<table class="board" id="quick-custom__all__one_embodiment">') == 1
    assert dom.stdout.count('src="data:image/png;base64,') == len(plots.PLOT_KINDS)
    assert dom.stdout.count('<table id="references">') == 1  # the random and ground-truth scores

    shot = tmp_path / "page.png"
    done = _chromium(f"--screenshot={shot}", "--window-size=1280,4000", page.as_uri())
    assert done.returncode == 0 and shot.is_file(), done.stderr
    pixels = iio.imread(shot)[..., :3]
    header = np.flatnonzero(np.all(pixels == HEADER_GREY, axis=-1).sum(axis=1) > 500)  # rows crossing a header
    assert len(header) > 10, "the table header is not on the screenshot"
    gaps = np.flatnonzero(np.diff(header) > 1)
    board_header_end = header[gaps[0]] if len(gaps) else header[-1]  # the first band (the reference table's is last)
    below = pixels[board_header_end:].astype(int)
    colourful = (below.max(axis=-1) - below.min(axis=-1)) > 60  # the table is black on white and grey
    assert colourful.sum() > 5_000, "no plot colours below the table: the embedded plots did not render"
    blue = np.all(np.abs(below - PLOT_BLUE) <= 8, axis=-1)
    assert blue.sum() > 200, "ground-truth SAC's curve colour is not on the page"


_MEASURE_COMMANDS: Final = """
<script>
var cells = [];
document.querySelectorAll("td.cmd").forEach(function (td) {
  var pieces = Array.from(td.querySelectorAll("code span"));
  var tops = new Set(), broken = 0;
  pieces.forEach(function (p) {
    var rects = p.getClientRects();
    if (rects.length > 1) broken++;
    Array.from(rects).forEach(function (r) { tops.add(Math.round(r.top)); });
  });
  cells.push({broken: broken, lines: tops.size, pieces: pieces.length});
});
var overflow = Array.from(document.querySelectorAll("div.wide")).map(function (d) {
  return d.scrollWidth - d.clientWidth;
});
document.body.setAttribute("data-commands", JSON.stringify(cells));
document.body.setAttribute("data-overflow", JSON.stringify(overflow));
</script>
"""


def _command_layout(page: Path, tmp_path: Path, width: int) -> tuple[list[dict], list[int]]:
    """How the page lays out at ``width`` px: per command cell, flags broken across lines and lines; per wide
    table, how many px it is wider than the page (0 when it fits)."""
    probe = tmp_path / f"probe-{page.parent.name}.html"
    probe.write_text(page.read_text().replace("</body>", _MEASURE_COMMANDS + "</body>"))
    dom = _chromium("--dump-dom", f"--window-size={width},2000", probe.resolve().as_uri())
    assert dom.returncode == 0, dom.stderr
    found = re.search(r'data-commands="([^"]*)"', dom.stdout)
    overflow = re.search(r'data-overflow="([^"]*)"', dom.stdout)
    assert found and overflow, "the measuring script did not run"
    return json.loads(html.unescape(found.group(1))), json.loads(html.unescape(overflow.group(1)))


def test_commands_wrap_between_arguments_never_inside_a_flag(tiny_board, tmp_path):
    build.build(tiny_board, tmp_path / "out")  # its commands carry a dozen --protocol flags each
    for width in (800, 1280):
        cells, _ = _command_layout(tmp_path / "out" / "index.html", tmp_path, width)
        assert cells and all(c["pieces"] > 10 for c in cells)
        assert all(c["broken"] == 0 for c in cells), cells  # "--protocol.total-steps 100" stays on one line


def test_the_committed_pages_tables_fit_a_wide_screen_a_laptop_and_a_small_one_with_commands_on_two_three_six_lines(
    tmp_path,
):
    committed = Path(__file__).resolve().parent.parent / "leaderboard" / "index.html"
    for width, most in ((1600, 2), (1280, 3), (1024, 6)):
        cells, overflow = _command_layout(committed, tmp_path, width)
        assert len(cells) >= 15
        assert all(c["broken"] == 0 and c["lines"] <= most for c in cells), (width, cells)
        assert overflow and max(overflow) <= 0, (width, overflow)  # no table scrolls sideways
