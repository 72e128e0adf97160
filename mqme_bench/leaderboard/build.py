"""The published leaderboard: every valid submission aggregated over seeds into a README, a web page, a CSV and plots.

``build(submissions, out)`` validates every folder under ``submissions`` (a folder with fewer
than ``SEEDS`` seeds is work in progress: listed with its seeds so far, never ranked; any other
problem stops the build with the validation's message), groups the submissions by protocol
config and held-out embodiment, and writes into ``out``:

* ``README.md``: how to submit, then per group a table (final ``eval_score`` mean +- standard
  error over seeds, IQM with its 95 % stratified-bootstrap interval, the normalised score
  ``100 (R - R_random) / (R_gt - R_random)`` against the group's own random and ground-truth
  rows, Kendall's tau and pairwise accuracy of the reward on the held-out test demos, labels
  consumed, reward-learning and RL minutes, the command), the plots, and the seeds-so-far list;
* ``index.html``: the same tables, sortable by any column, the plots embedded (no network needed);
* first, per config, the aggregate over all held-out embodiments (``overall``): each run normalised
  against its own embodiment's reference rows, IQM with a stratified-bootstrap interval, mean,
  median, optimality gap, sample efficiency, mean tau, labels; methods missing runs listed, not
  ranked; a plain-words reading of the intervals; probability of improvement and performance
  profiles (``plots/<config>__all__{improvement,profile}.png``);
* ``scores.csv``: the raw matrix, one row per (method, config, embodiment, seed), with each run's
  normalised final score and sample efficiency;
* ``plots/<config>__<embodiment>__{curves,final,improvement,tau}.png``: learning curves (mean
  +- standard error), final scores with intervals, probability of improvement between every
  pair of methods, and reward tau against final score (groups with a learned reward only);
  ``mqme_bench.leaderboard.plots`` draws them, one colour-blind-safe style per method.

Submissions are data from people we do not know: every text they bring is validated
(``manifest``, ``results``) and escaped again where the README or the page shows it. ``out``
and ``out/plots`` must be real folders, never links; a build holds a lock on ``out`` (one
build at a time) and first removes the temporary files a killed build left there.

Everything is sorted and seeded (``stats.BOOTSTRAP_SEED``) and no timestamp is written, so
building twice from the same submissions gives byte-identical files (the plots with the
matplotlib version ``constraints.txt`` pins).
"""

from __future__ import annotations

import base64
import contextlib
import csv
import fcntl
import html
import io
import os
import re
import tempfile
import unicodedata
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Final

import numpy as np

from mqme_bench.leaderboard import overall, stats
from mqme_bench.leaderboard.plots import method_styles, plot_group, plot_kinds
from mqme_bench.leaderboard.submission import (
    REFERENCE_METHOD_FILES,
    SEED_DIR,
    SEEDS,
    SUBMISSIONS_DIR,
    Submission,
    discover,
    validate,
)
from mqme_bench.metrics import normalized_score
from mqme_bench.results import Result, write_atomic

OUT_DIR: Final = Path("leaderboard")
REFERENCE_METHODS: Final = tuple(sorted(REFERENCE_METHOD_FILES))
FIRST_HELD_OUT: Final = "mediumstick"
"""The paper's held-out embodiment (the method files' default ``--embodiment``): its group leads each config."""
TEXT_COLUMNS: Final = ("method", "held-out", "config", "labels", "datasets", "seeds", "command")
PAGE_DROPS: Final = ("held-out", "config")
"""Columns the page leaves out of a group's table (its heading names them), to give the commands room."""


@dataclass(frozen=True)
class Row:
    """One submission aggregated over its seeds."""

    submission: Submission
    complete: bool

    @property
    def method(self) -> str:
        return self.submission.method

    @property
    def results(self) -> list[Result]:
        return [self.submission.results[s] for s in sorted(self.submission.results)]

    @property
    def seeds(self) -> list[int]:
        return sorted(self.submission.results)

    @property
    def config(self) -> str:
        return str(self.submission.first.config["name"])

    @property
    def embodiment(self) -> str:
        return self.submission.first.embodiment

    @property
    def finals(self) -> np.ndarray:
        return np.array([r.final.eval_score for r in self.results if r.final is not None])

    def metric(self, name: str) -> np.ndarray | None:
        values = [getattr(r.reward_metrics, name) for r in self.results if r.reward_metrics is not None]
        values = [v for v in values if v is not None]
        return np.array(values) if values else None

    @property
    def labels(self) -> str:
        first = self.submission.first
        kinds = [f"{lab.count:,} {lab.type.replace('_', ' ')}" for lab in first.labels if lab.count > 0]
        return " + ".join(kinds) if kinds else "none"

    @property
    def reward_minutes(self) -> float | None:
        values = [r.reward.learning_wall_time_s for r in self.results if r.reward.learning_wall_time_s is not None]
        return float(np.mean(values)) / 60 if values else None

    @property
    def rl_minutes(self) -> float:
        return float(np.mean([r.wall_time_s for r in self.results])) / 60


@dataclass(frozen=True)
class Group:
    """The rows of one protocol config and held-out embodiment, ranked, with their reference scores."""

    config: str
    embodiment: str
    rows: list[Row]
    random: float | None
    oracle: float | None

    @property
    def key(self) -> str:
        return f"{self.config}__{self.embodiment}"

    @property
    def ranked(self) -> list[Row]:
        return [r for r in self.rows if r.complete]

    @property
    def in_progress(self) -> list[Row]:
        return [r for r in self.rows if not r.complete]

    def normalized(self, row: Row) -> float | None:
        """The row's mean final score on the normalised scale; None without both (distinct) references."""
        if self.random is None or self.oracle is None or self.random == self.oracle:
            return None
        return normalized_score(float(np.mean(row.finals)), self.random, self.oracle)


def load_rows(root: str | os.PathLike = SUBMISSIONS_DIR, rescore: bool = False) -> list[Row]:
    """Every submission under ``root`` as a row; ``SubmissionError`` for any invalid one (incomplete ones pass)."""
    rows = []
    for folder in discover(root):
        n = sum(1 for p in folder.iterdir() if p.is_dir() and SEED_DIR.match(p.name))
        complete = not 0 < n < SEEDS  # 1 to 4 seed folders: work in progress, validated as far as it goes
        rows.append(Row(validate(folder, rescore=rescore, seeds=SEEDS if complete else n), complete=complete))
    return rows


def group_rows(rows: Sequence[Row]) -> list[Group]:
    """Rows by (config, held-out embodiment), each group ranked by mean final score (best first).

    Groups are in config order, ``FIRST_HELD_OUT`` first within a config, then by embodiment name.
    """
    keys = sorted({(r.config, r.embodiment) for r in rows}, key=lambda k: (k[0], k[1] != FIRST_HELD_OUT, k[1]))
    groups = []
    for config, emb in keys:
        members = [r for r in rows if (r.config, r.embodiment) == (config, emb)]
        members.sort(key=lambda r: (-float(np.mean(r.finals)), r.method))
        ref = {r.method: float(np.mean(r.finals)) for r in members if r.complete and r.method in REFERENCE_METHODS}
        groups.append(Group(config, emb, members, ref.get("random"), ref.get("gt_sac")))
    return groups


# ---------------------------------------------------------------------------------------------
# Tables


def _num(value: float | None, digits: int = 3) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _pm(values: np.ndarray | None, digits: int = 3) -> str:
    if values is None or len(values) == 0:
        return "–"
    m, se = stats.mean_se(values)
    return f"{m:.{digits}f} ± {se:.{digits}f}"


def so_far(row: Row) -> str:
    """An unranked row's line: its seeds, how many of the ``SEEDS`` it needs, and its mean final score.

    One seed has no standard error, and the line says so rather than print ``± 0.000``.
    """
    n = len(row.seeds)
    score = _pm(row.finals) if n > 1 else f"{float(row.finals[0]):.3f} (one seed: no standard error yet)"
    return f"seed{'s' * (n > 1)} {', '.join(map(str, row.seeds))} ({n} of {SEEDS}); final eval_score {score} so far"


def table_cells(group: Group, row: Row) -> dict[str, str]:
    """A ranked row's cells, by column header (the README and the page show the same)."""
    lo, hi = stats.bootstrap_ci(row.finals)
    acc = row.metric("pairwise_accuracy")
    first = row.submission.first
    learned_from = sorted({d.id for d in first.datasets if d.role != "test_demos"})
    return {
        "method": row.method,
        "held-out": row.embodiment,
        "config": row.config,
        "final eval_score (mean ± SE)": _pm(row.finals),
        "IQM [95 % CI]": f"{stats.iqm(row.finals):.3f} [{lo:.3f}, {hi:.3f}]",
        "normalised": _num(group.normalized(row), 1),
        "Kendall's tau": _pm(row.metric("kendall_tau")),
        "pairwise acc.": _num(None if acc is None else float(acc.mean())),
        "labels": row.labels,
        "datasets": ", ".join(learned_from) or "–",
        "reward min": _num(row.reward_minutes, 1),
        "RL min": _num(row.rl_minutes, 1),
        "seeds": ",".join(map(str, row.seeds)),
    }


def reference_cells(groups: Sequence[Group]) -> list[dict[str, str]]:
    """The 0 and 100 of each group's normalised score: its complete random and ``gt_sac`` rows' final scores.

    One row per group that has either, by column header; a missing reference is ``"–"``.
    """
    out = []
    for group in groups:
        refs = {r.method: r for r in group.ranked if r.method in REFERENCE_METHODS}
        if refs:
            out.append({
                "config": group.config,
                "held-out": group.embodiment,
                "random policy (mean ± SE)": _pm(refs["random"].finals) if "random" in refs else "–",
                "ground-truth SAC (mean ± SE)": _pm(refs["gt_sac"].finals) if "gt_sac" in refs else "–",
            })  # fmt: skip
    return out


REFERENCES: Final = (
    "The 0 and 100 of the normalised score, per protocol config and held-out embodiment: the final "
    f"`eval_score` of the random policy and of SAC on the ground-truth reward, over {SEEDS} seeds (their rows "
    "above give the commands). A final score R normalises as `100 (R - R_random) / (R_gt - R_random)` with "
    "these means, which `mqme_bench.references.reference_scores(embodiment, config).normalize(R)` holds to the "
    "last digit (a test keeps them equal); 100 is ground-truth SAC, not a ceiling."
)


SUBMITTING: Final = """\
## Submitting a result

1. **Run your method on the `quick` (or `paper`) protocol config over 5 seeds, 0-4**, holding out the embodiment
   of the row you compete on (MediumStick by default). A method is one file, `algorithms/<name>.py` (see
   `docs/adding-a-method.md`); the sweep runs a shipped method or a file of your own by its name and files each
   finished seed as a submission:

       mqme-bench sweep --methods <name> --seeds 0-4 --holdout mediumstick --config quick

   A method run some other way files its run folders' files into the layout below by hand.
2. **A submission is a folder** `leaderboard/submissions/<method>__<embodiment>__<config>/` holding
   `manifest.json` and, per seed, `seed<k>/result.json` (the results file the protocol writes, schema
   `mqme-bench leaderboard schema`) and `seed<k>/reward.onnx` (the reward artefact it trained on; learned rewards
   only). The manifest names the method, describes it in one paragraph, links the code (`code_url`), and
   identifies the file that produced every seed by its sha256 (`method_file`) and the command (`{seed}` for the
   seed). Each results file records the commit of the mqme-bench checkout it ran from and whether it was clean.
3. **Validate and pack it**: `mqme-bench leaderboard submit leaderboard/submissions/<folder>` checks everything
   `validate` checks (the current results schema, the seeds 0-4, one config named as its fields say, one dataset
   version, reward kind and held-out embodiment, the folder named after them, no label from the held-out
   embodiment, complete curves, one-line text, and each artefact's reward metrics recomputed from the file) and
   writes `<folder>.tar.gz` of exactly the files it checked. The `gt_sac` and `random` rows are the 0 and 100 of
   the normalised scores: they come only from the shipped `algorithms/gt_sac.py` and `algorithms/random_policy.py`.
   Then run `mqme-bench leaderboard build` and open a pull request that adds the folder and the rebuilt
   `leaderboard/` files (or attach the archive to an issue); CI rebuilds this page from the submissions and fails
   if that changes any committed file.

Only results count: the rank is the final `eval_score` of SAC on the held-out embodiment, trained on your
reward. Rows with fewer than 5 seeds are listed under "seeds so far" and not ranked.
"""


_MARKUP: Final = re.compile(r"([\\`*\[\]<>|~])")
"""Characters that start Markdown or HTML markup inline: emphasis, links and images, raw HTML, code, table cells."""


def _one_line(text: str) -> str:
    """``text`` with every control or format character (line breaks, bidi overrides) made a space."""
    return "".join(" " if unicodedata.category(ch) in ("Cc", "Cf") else ch for ch in text)


def markdown_text(text: str) -> str:
    """``text`` as inline Markdown that shows as itself, even in a table cell: one line, markup backslash-escaped."""
    return _MARKUP.sub(r"\\\1", _one_line(text))


def markdown_code(text: str) -> str:
    """``text`` as one Markdown code span that shows as itself: one line, fenced by more backticks than it holds."""
    flat = _one_line(text)
    fence = "`" * (max((len(run) for run in re.findall("`+", flat)), default=0) + 1)
    pad = " " if flat.startswith("`") or flat.endswith("`") else ""
    return f"{fence}{pad}{flat}{pad}{fence}"


def _markdown_table(cells: Sequence[dict[str, str]]) -> list[str]:
    """Rows of cells by column header as Markdown lines; ``TEXT_COLUMNS`` left-aligned and escaped, the rest right."""
    headers = list(cells[0])
    return [
        "| " + " | ".join(headers) + " |",
        "|" + "|".join("---" if h in TEXT_COLUMNS else "---:" for h in headers) + "|",
        *("| " + " | ".join(markdown_text(c[h]) if h in TEXT_COLUMNS else c[h] for h in headers) + " |"
          for c in cells),
    ]  # fmt: skip


OVERALL: Final = (
    "Every method over all four held-out embodiments (leave one embodiment out) x 5 seeds: each run's final "
    "`eval_score` normalised against *its own* embodiment's random and ground-truth SAC rows (0 and 100), then "
    "the interquartile mean over all runs with a 95 % stratified-bootstrap interval (seeds resampled within each "
    f"held-out embodiment, {stats.BOOTSTRAP_REPS:,} resamples), the mean and median of the per-embodiment means, "
    "the optimality gap `100 - mean(min(x, 100))`, and the same IQM on sample efficiency (each run's mean "
    "evaluation score over its curve, normalised against the reference rows' curve means). Kendall's tau: the "
    "mean over held-out embodiments of the reward's tau on their test demos. Ranked by IQM; a method without "
    "every run is listed below, not ranked."
)


def _overall_markdown(ov: overall.Overall) -> list[str]:
    lines = [f"## All held-out embodiments, {markdown_code(ov.config)} config", "", OVERALL, ""]
    if ov.ranked:
        lines += [*_markdown_table(overall.cells(ov)), ""]
        words = overall.reading(ov)
        if words:
            lines += ["What the intervals say, from the top:", ""]
            lines += [f"- {line}" for line in words]
            lines.append("")
        for kind in overall.PLOTS if len(ov.ranked) > 1 else ():
            lines += [f"![{kind}](plots/{ov.key}__{kind}.png)", ""]
    missing = overall.so_far(ov)
    if missing:
        lines += ["**Runs so far** (not ranked until all 20 are in):", ""]
        lines += [f"- {markdown_code(method)}: {markdown_text(line)}" for method, line in missing]
        lines.append("")
    return lines


def _readme(groups: Sequence[Group], overalls: Sequence[overall.Overall]) -> str:
    lines = [
        "# mqme-bench leaderboard",
        "",
        "Generated by `mqme-bench leaderboard build` from the folders in `submissions/` (do not edit by hand;",
        "`scores.csv` holds every seed's numbers, `index.html` the same tables, sortable, with the plots).",
        "Score: final `eval_score` (the fraction of the 3 blocks in the goal at the end of an evaluation",
        "episode, mean over the config's evaluation episodes) of SAC trained on the held-out embodiment with",
        "the method's reward. IQM: interquartile mean over seeds with a 95 % stratified-bootstrap interval",
        f"({stats.BOOTSTRAP_REPS:,} resamples, seed {stats.BOOTSTRAP_SEED}). Normalised: `100 (R - R_random) /",
        "(R_gt - R_random)` against this group's random-policy and ground-truth SAC rows (means over seeds).",
        "Kendall's tau and pairwise accuracy: the reward's ranking of the held-out embodiment's 400 test",
        "demos (mean ± SE over seeds). Minutes are per seed, on the hardware each results file records.",
        "",
    ]
    for ov in overalls:
        lines += _overall_markdown(ov)
    lines.append(SUBMITTING)
    for group in groups:
        lines += [f"## Held-out {markdown_text(group.embodiment)}, {markdown_code(group.config)} config", ""]
        first = group.rows[0].submission.first
        datasets = sorted({f"{d.id} ({d.role})" for r in group.rows for d in r.submission.first.datasets})
        steps, every, episodes = (markdown_text(str(first.config.get(k, "–"))) for k in
                                  ("total_steps", "eval_every", "eval_episodes"))  # fmt: skip
        lines.append(
            f"Protocol: {steps} SAC steps, evaluation every {every} steps on {episodes} episodes; "
            f"datasets: {markdown_text(', '.join(datasets)) or 'none'}."
        )
        lines.append("")
        if group.ranked:
            lines += [*_markdown_table([table_cells(group, r) for r in group.ranked]), ""]
            if group.random is None or group.oracle is None:
                lines += ["Normalised scores need complete `random` and `gt_sac` rows of this group.", ""]
            lines.append("Commands (one per seed, `{seed}` from the seeds column):")
            lines.append("")
            lines += [f"- {markdown_code(r.method)}: {markdown_code(r.submission.manifest.command)}"
                      for r in group.ranked]  # fmt: skip
            lines.append("")
            for kind in plot_kinds(group):
                lines += [f"![{kind}](plots/{group.key}__{kind}.png)", ""]
        if group.in_progress:
            lines += ["**Seeds so far** (not ranked until 5 seeds are in):", ""]
            lines += [f"- {markdown_code(r.method)}: {markdown_text(so_far(r))}" for r in group.in_progress]
            lines.append("")
    references = reference_cells(groups)
    if references:
        lines += ["## Reference scores", "", REFERENCES, "", *_markdown_table(references), ""]
    if not groups:
        lines += ["No submissions yet.", ""]
    return "\n".join(lines)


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
        for kind in overall.PLOTS:
            if f"{ov.key}__{kind}" in plots:
                data = base64.b64encode(plots[f"{ov.key}__{kind}"]).decode()
                parts.append(f'<img alt="{esc(kind)} plot" src="data:image/png;base64,{data}">')
    missing = overall.so_far(ov)
    if missing:
        parts.append("<p><b>Runs so far</b> (not ranked until all 20 are in):</p><ul>")
        parts += [f"<li><code>{esc(method)}</code>: {esc(line)}</li>" for method, line in missing]
        parts.append("</ul>")
    return parts


def _html(groups: Sequence[Group], overalls: Sequence[overall.Overall], plots: dict[str, bytes]) -> str:
    esc = html.escape
    parts = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8"><title>mqme-bench leaderboard</title>',
        "<style>body{font-family:sans-serif;max-width:1500px;margin:2em auto;padding:0 1em;color:#222}"
        "table{border-collapse:collapse;font-size:13px;margin:1em 0}th,td{border:1px solid #ccc;padding:4px 6px}"
        "div.wide{overflow-x:auto}td span{white-space:nowrap}td.cmd code{font-size:12px}"
        "th{background:#eee}table.board th{cursor:pointer;user-select:none}td.num{text-align:right}"
        "img{max-width:100%;border:1px solid #ddd;margin:.5em 0}code{background:#f4f4f4}</style></head><body>",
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


CSV_COLUMNS: Final = (
    "method", "config", "embodiment", "seed", "complete", "final_step", "final_eval_score", "final_eval_return",
    "kendall_tau", "pairwise_accuracy", "labels", "reward_learning_s", "rl_wall_time_s", "artefact_sha256",
    "git_commit", "normalised_final", "normalised_efficiency",
)  # fmt: skip
"""``normalised_*``: the run against its own embodiment's random and ground-truth rows (the aggregate's scores)."""


def _csv(rows: Sequence[Row], overalls: Sequence[overall.Overall]) -> str:
    normalised = {}
    for ov in overalls:
        for m in ov.methods:
            for i, seed in enumerate(overall.SEED_RANGE):
                for j, emb in enumerate(overall.HELD_OUT):
                    normalised[(ov.config, m.method, emb, seed)] = (m.matrix_final[i, j], m.matrix_efficiency[i, j])
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(CSV_COLUMNS)
    for row in sorted(rows, key=lambda r: (r.config, r.embodiment, r.method)):
        for r in row.results:
            m = r.reward_metrics
            writer.writerow([
                r.method, r.config["name"], r.embodiment, r.seed, int(row.complete), r.final.step,
                repr(r.final.eval_score), repr(r.final.eval_return),
                "" if m is None or m.kendall_tau is None else repr(m.kendall_tau),
                "" if m is None or m.pairwise_accuracy is None else repr(m.pairwise_accuracy),
                row.labels, "" if r.reward.learning_wall_time_s is None else f"{r.reward.learning_wall_time_s:.1f}",
                f"{r.wall_time_s:.1f}", r.reward.artefact_sha256 or "", r.git_commit or "",
                *("" if np.isnan(v) else f"{v:.4f}" for v in
                  normalised.get((r.config["name"], r.method, r.embodiment, r.seed), (np.nan, np.nan))),
            ])  # fmt: skip
    return buffer.getvalue()


def build(
    submissions: str | os.PathLike = SUBMISSIONS_DIR, out: str | os.PathLike = OUT_DIR, *, rescore: bool = False
) -> list[Path]:
    """Validate every submission and write the leaderboard files into ``out``; the paths written (sorted).

    ``rescore`` also recomputes each artefact's reward metrics (``validate``'s slow check).
    Plots of groups that no longer exist are removed, so ``out/plots`` holds exactly this build's;
    so are the temporary files of a build killed mid-write. ``ValueError`` if ``out`` or
    ``out/plots`` is a symbolic link (nothing is written or removed through one).
    """
    out = Path(out)
    rows = load_rows(submissions, rescore=rescore)
    groups = group_rows(rows)
    overalls = [ov for config in sorted({r.config for r in rows}) if (ov := overall.overall(rows, config))]
    styles = method_styles(
        [row.method for group in groups for row in group.ranked] + [m.method for ov in overalls for m in ov.ranked]
    )
    plots: dict[str, bytes] = {}
    for ov in overalls:
        plots.update({f"{ov.key}__{k}": v for k, v in overall.plots(ov, styles).items()})
    for group in groups:
        if group.ranked:
            plots.update({f"{group.key}__{k}": v for k, v in plot_group(group, styles, SEEDS).items()})
    files = {
        out / "README.md": _readme(groups, overalls).encode(),
        out / "index.html": _html(groups, overalls, plots).encode(),
        out / "scores.csv": _csv([r for g in groups for r in g.rows], overalls).encode(),
    }
    files.update({out / "plots" / f"{name}.png": data for name, data in plots.items()})
    with _held(out) as folders:
        for folder, fd in folders.items():
            for name in os.listdir(fd):
                stale_plot = folder.name == "plots" and name.endswith(".png") and folder / name not in files
                if stale_plot or _TEMP.fullmatch(name):
                    os.unlink(name, dir_fd=fd)
        for path, data in files.items():
            if not path.is_file() or path.read_bytes() != data:
                write_atomic(path, data)
    return sorted(files)


_TEMP: Final = re.compile(r"\.(?:README\.md|index\.html|scores\.csv|[^/]+\.png)\.[a-z0-9_]{8}\.tmp")
"""A temporary file ``write_atomic`` makes beside a leaderboard file: left behind only by a build killed mid-write."""


@contextlib.contextmanager
def _held(out: Path) -> Iterator[dict[Path, int]]:
    """Lock ``out`` (made if absent) for one build; yield it and ``out/plots`` (if present) as open folders.

    The folders are opened without following links (``ValueError`` for a link), so what is
    removed through their descriptors is removed in them; the lock (``flock`` on ``out``
    itself, no lock file) makes a second build wait, so a temporary file found is a dead build's.
    """
    folders: dict[Path, int] = {}
    try:
        out.mkdir(parents=True, exist_ok=True)
        for folder in (out, out / "plots"):
            try:
                folders[folder] = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
            except FileNotFoundError:
                continue
            except OSError:
                if os.path.islink(folder):
                    raise ValueError(f"{folder} is a symbolic link: the leaderboard is written into real folders "
                                     "only") from None  # fmt: skip
                raise
        fcntl.flock(folders[out], fcntl.LOCK_EX)
        yield folders
    finally:
        for fd in folders.values():
            os.close(fd)


def stale_temps(out: str | os.PathLike = OUT_DIR) -> list[Path]:
    """The temporary files a killed build left in ``out`` and ``out/plots`` (the next build removes them)."""
    out = Path(out)
    return sorted(p for folder in (out, out / "plots") if folder.is_dir() and not folder.is_symlink()
                  for p in folder.iterdir() if _TEMP.fullmatch(p.name))  # fmt: skip


def summary(groups: Sequence[Group]) -> str:
    """One line per group: how many rows are ranked and in progress (what ``build`` prints)."""
    return "\n".join(
        f"{g.embodiment} ({g.config}): {len(g.ranked)} ranked, {len(g.in_progress)} in progress" for g in groups
    )


def differences(
    submissions: str | os.PathLike = SUBMISSIONS_DIR, out: str | os.PathLike = OUT_DIR, *, rescore: bool = False
) -> list[str]:
    """The files of ``out`` that ``build`` would write differently, add or remove (relative paths; [] if none).

    Stale plots and the temporary files of a killed build (``stale_temps``) are listed as such.
    """
    out = Path(out)
    with tempfile.TemporaryDirectory() as tmp:
        made = {p.relative_to(tmp): p.read_bytes() for p in build(submissions, tmp, rescore=rescore)}
    plots = {p.relative_to(out) for p in (out / "plots").glob("*.png")} if (out / "plots").is_dir() else set()
    differ = [str(rel) for rel, data in made.items() if not (out / rel).is_file() or (out / rel).read_bytes() != data]
    temps = [f"{p.relative_to(out)} (temporary file of a killed build)" for p in stale_temps(out)]
    return sorted(differ + [f"{rel} (stale)" for rel in plots - set(made)] + temps)
