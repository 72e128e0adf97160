"""The leaderboard's web page, ``index.html``: the README's tables, sortable by any column, the plots embedded.

One self-contained file (no network needed): the plots as PNG data URIs, a few lines of
JavaScript that sort a table by the column header clicked. The cells are the README's
(``mqme_bench.leaderboard.tables``), HTML-escaped; a group's table leaves out the columns its
heading names (``PAGE_DROPS``) and adds the command, which wraps only between its arguments
(``command_html``).
"""

from __future__ import annotations

import base64
import html
import re
from collections.abc import Sequence
from typing import Final

from mqme_bench.leaderboard import overall
from mqme_bench.leaderboard.plots import plot_kinds
from mqme_bench.leaderboard.rows import Group
from mqme_bench.leaderboard.submission import SEEDS
from mqme_bench.leaderboard.tables import (
    CLAIMS,
    LABEL_FIGURES,
    LABEL_STUDIES,
    OVERALL,
    REFERENCES,
    TEXT_COLUMNS,
    claim_cells,
    reference_cells,
    so_far,
    table_cells,
)

PAGE_DROPS: Final = ("held-out", "config")
"""Columns the page leaves out of a group's table (its heading names them), to give the commands room."""


_SORT_JS: Final = """\
document.querySelectorAll("table.board").forEach(function (table) {
  table.querySelectorAll("th").forEach(function (th, col) {
    th.addEventListener("click", function () {
      var body = table.tBodies[0], rows = Array.from(body.rows);
      var dir = th.dataset.dir === "desc" ? 1 : -1;
      th.dataset.dir = dir === 1 ? "asc" : "desc";
      rows.sort(function (a, b) {
        var x = a.cells[col].dataset.v, y = b.cells[col].dataset.v;
        var nx = parseFloat(x), ny = parseFloat(y);
        if (!isNaN(nx) && !isNaN(ny)) return dir * (nx - ny);
        return dir * x.localeCompare(y);
      });
      rows.forEach(function (r) { body.appendChild(r); });
    });
  });
});
"""


def _sort_value(text: str) -> str:
    head = text.split(" ")[0].replace(",", "")
    try:
        return str(float(head))
    except ValueError:
        return text


def command_html(command: str) -> str:
    """A command as HTML code that wraps only between its arguments, never inside a flag or between it and its value.

    The command is split before each `` --``; each piece is a ``<span>`` the page keeps on one line.
    """
    pieces = re.split(r" (?=--)", command)
    return "<code>" + " ".join(f"<span>{html.escape(p)}</span>" for p in pieces) + "</code>"


UNBROKEN: Final = {"datasets": ", ", "IQM [95 % CI]": " ["}
"""Cells the page wraps only at this separator: a dataset id, or an interval, is never broken."""


def _unbroken(text: str, header: str) -> str:
    """A cell as HTML that wraps only at its column's ``UNBROKEN`` separator (each piece a ``<span>`` kept whole)."""
    sep = UNBROKEN[header]
    return html.escape(sep).join(f"<span>{html.escape(piece)}</span>" for piece in text.split(sep))


def _html_table(table_id: str, cells: Sequence[dict[str, str]]) -> list[str]:
    esc = html.escape
    headers = list(cells[0])
    parts = [f'<div class="wide"><table class="board" id="{esc(table_id)}"><thead><tr>']
    parts += [f"<th>{esc(h)}</th>" for h in headers]
    parts.append("</tr></thead><tbody>")
    for c in cells:
        tds = [f'<td{"" if h in TEXT_COLUMNS else " class=num"} data-v="{esc(_sort_value(c[h]))}">{esc(c[h])}</td>'
               for h in headers]  # fmt: skip
        parts.append("<tr>" + "".join(tds) + "</tr>")
    parts.append("</tbody></table></div>")
    return parts


def _overall_html(ov: overall.Overall, plots: dict[str, bytes]) -> list[str]:
    esc = html.escape
    parts = [f"<h2>All held-out embodiments, <code>{esc(ov.config)}</code> config</h2>",
             f"<p>{esc(OVERALL).replace('`', '').replace('*its own*', '<em>its own</em>')}</p>"]  # fmt: skip
    if ov.ranked:
        parts += _html_table(ov.key, overall.cells(ov))
        words = overall.reading(ov)
        if words:
            parts.append("<p>What the intervals say, from the top:</p><ul>")
            parts += [f"<li>{esc(line).replace('`', '')}</li>" for line in words]
            parts.append("</ul>")
        parts.append(f"<p><b>On each held-out embodiment</b> ({esc(overall.BY_EMBODIMENT_NOTE)}):</p>")
        parts += _html_table(f"{ov.key}__by_embodiment", overall.by_embodiment(ov))
        for kind in overall.PLOTS:
            if f"{ov.key}__{kind}" in plots:
                data = base64.b64encode(plots[f"{ov.key}__{kind}"]).decode()
                parts.append(f'<img alt="{esc(kind)} plot" src="data:image/png;base64,{data}">')
    missing = overall.so_far(ov)
    if missing:
        parts.append(f"<p><b>Runs so far</b> ({esc(overall.SO_FAR_NOTE)}):</p>")
        parts += _html_table(f"{ov.key}__so_far", missing)
    single = overall.one_embodiment(ov)
    if single:
        parts.append(f"<p><b>On one held-out embodiment only</b> ({esc(overall.ONE_EMBODIMENT_NOTE)}):</p>")
        parts += _html_table(f"{ov.key}__one_embodiment", single)
    return parts + _claims_html(ov)


def _claims_html(ov: overall.Overall) -> list[str]:
    esc = html.escape
    cells = claim_cells(ov.claims)
    parts = [f"<h3>The paper's conclusions on every held-out embodiment, <code>{esc(ov.config)}</code> config</h3>",
             f"<p>{esc(CLAIMS).replace('`', '')}</p>", f'<table id="{esc(ov.key)}__claims"><thead><tr>']  # fmt: skip
    parts += [f"<th>{esc(h)}</th>" for h in cells[0]]
    parts.append("</tr></thead><tbody>")
    parts += ["<tr>" + "".join(f"<td>{esc(v)}</td>" for v in c.values()) + "</tr>" for c in cells]
    parts.append("</tbody></table>")
    return parts


def index_html(
    groups: Sequence[Group],
    overalls: Sequence[overall.Overall],
    plots: dict[str, bytes],
    figures: dict[str, bytes] | None = None,
) -> str:
    """The page; ``figures``: the label studies' PNGs by ``LABEL_FIGURES`` name (embedded, as the plots are)."""
    figures = figures or {}
    esc = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>mqme-bench leaderboard</title>',
        "<style>body{font-family:sans-serif;max-width:1500px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:13px;margin:1em 0}th,td{border:1px solid #ccc;padding:4px}"
        "div.wide{overflow-x:auto}td span{white-space:nowrap}td.cmd{min-width:46em}td.cmd code{font-size:12px}"
        "th{background:#eee}table.board th{cursor:pointer;user-select:none}td.num{text-align:right}"
        "img{max-width:100%;border:1px solid #ddd;margin:.5em 0;vertical-align:top}code{background:#f4f4f4}"
        "@media (max-width:1400px){td.cmd{min-width:26em}table{font-size:12px}}"  # a laptop: commands on 3 lines
        "@media (max-width:1200px){td.cmd{min-width:13em}td.cmd code{font-size:11px}table{font-size:11px}"
        "th,td{padding:3px}}"  # a small laptop (1024 px): commands on up to 6 lines, no table scrolls
        "</style></head><body>",
        "<h1>mqme-bench leaderboard</h1>",
        "<p>Final <code>eval_score</code> of SAC trained on the held-out embodiment with each method's reward, "
        f"over {SEEDS} seeds. IQM with a 95&nbsp;% stratified-bootstrap interval; normalised: 0 is the random "
        "policy, 100 ground-truth SAC. Click a column header to sort. Generated by "
        "<code>mqme-bench leaderboard build</code>.</p>",
    ]
    for ov in overalls:
        parts += _overall_html(ov, plots)
    for group in groups:
        parts.append(f"<h2>Held-out {esc(group.embodiment)}, <code>{esc(group.config)}</code> config</h2>")
        if group.ranked:
            cells = [table_cells(group, r) for r in group.ranked]
            headers = [h for h in cells[0] if h not in PAGE_DROPS] + ["command"]
            parts.append(f'<div class="wide"><table class="board" id="{esc(group.key)}"><thead><tr>')
            parts += [f"<th>{esc(h)}</th>" for h in headers]
            parts.append("</tr></thead><tbody>")
            for row, c in zip(group.ranked, cells):
                c = {**c, "command": row.submission.manifest.command}
                tds = []
                for h in headers:
                    cls = ' class="cmd"' if h == "command" else "" if h in TEXT_COLUMNS else ' class="num"'
                    value = command_html(c[h]) if h == "command" else _unbroken(c[h], h) if h in UNBROKEN else esc(c[h])
                    tds.append(f'<td{cls} data-v="{esc(_sort_value(c[h]))}">{value}</td>')
                parts.append("<tr>" + "".join(tds) + "</tr>")
            parts.append("</tbody></table></div>")
            for kind in plot_kinds(group):
                data = base64.b64encode(plots[f"{group.key}__{kind}"]).decode()
                parts.append(f'<img alt="{esc(kind)} plot" src="data:image/png;base64,{data}">')
        if group.in_progress:
            parts.append("<p><b>Seeds so far</b> (not ranked until 5 seeds are in):</p><ul>")
            parts += [f"<li><code>{esc(r.method)}</code>: {esc(so_far(r))}</li>" for r in group.in_progress]
            parts.append("</ul>")
    if figures:
        parts += ["<h2>Label budget and teacher noise</h2>", f"<p>{esc(LABEL_STUDIES).replace('`', '')}</p>"]
        for name, png in figures.items():
            alt, b64 = esc(LABEL_FIGURES[name]), base64.b64encode(png).decode()
            parts.append(f'<img alt="{alt}" src="data:image/png;base64,{b64}">')
    references = reference_cells(groups)
    if references:
        parts += ["<h2>Reference scores</h2>", f"<p>{esc(REFERENCES).replace('`', '')}</p>", '<table id="references">']
        parts.append("<thead><tr>" + "".join(f"<th>{esc(h)}</th>" for h in references[0]) + "</tr></thead><tbody>")
        for c in references:
            tds = [f"<td>{esc(v)}</td>" if h in TEXT_COLUMNS else f'<td class="num">{esc(v)}</td>'
                   for h, v in c.items()]  # fmt: skip
            parts.append("<tr>" + "".join(tds) + "</tr>")
        parts.append("</tbody></table>")
    if not groups:
        parts.append("<p>No submissions yet.</p>")
    parts += [f"<script>{_SORT_JS}</script>", "</body></html>", ""]
    return "\n".join(parts)
