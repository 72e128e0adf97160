"""The leaderboard page in a real browser: headless Chromium renders its table and its embedded plots."""

from __future__ import annotations

import shutil
import subprocess

import imageio.v3 as iio
import numpy as np
import pytest
from conftest import HELD_OUT, set_scores

from mqme_bench.leaderboard import build

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(CHROMIUM is None, reason="needs Chromium (apt-get install chromium; .ci/run does)")
HEADER_GREY = (238, 238, 238)  # the table header's background, #eee
PLOT_BLUE = (31, 119, 180)  # matplotlib's tab10 blue, ground-truth SAC's colour (build.method_colors)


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
    assert dom.stdout.count('<table class="board"') == 1 and dom.stdout.count("<tr>") >= 4
    assert dom.stdout.count('src="data:image/png;base64,') == len(build.PLOT_KINDS)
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
