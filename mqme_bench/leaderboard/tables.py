"""The leaderboard's tables as text: ``README.md`` (Markdown), ``scores.csv``, and the cells the page shares.

* ``table_cells``, ``reference_cells``, ``so_far``: a group's ranked rows, its reference scores
  and an unranked row's line, as strings by column header, the same in the README and on the
  page (``mqme_bench.leaderboard.page``);
* ``readme``: how to submit, then per config the aggregate over held-out embodiments
  (``overall``) and per group its protocol, table, commands, plots and seeds so far, then the
  label studies' figures (``LABEL_FIGURES``) and the reference scores;
* ``scores_csv``: the raw matrix, one row per (method, config, embodiment, seed), with each
  run's normalised final score and sample efficiency (``CSV_COLUMNS``).

Submissions are data from people we do not know: every text they bring is shown on one line
and escaped (``markdown_text``, ``markdown_code``), in ``TEXT_COLUMNS`` and everywhere else.
"""

from __future__ import annotations

import csv
import io
import re
import unicodedata
from collections.abc import Sequence
from typing import Final

import numpy as np

from mqme_bench.leaderboard import overall, stats
from mqme_bench.leaderboard.plots import plot_kinds
from mqme_bench.leaderboard.rows import REFERENCE_METHODS, Group, Row
from mqme_bench.leaderboard.submission import SEEDS

TEXT_COLUMNS: Final = ("method", "held-out", "config", "labels", "datasets", "seeds", "command")
"""Columns of text (left-aligned, escaped); the others hold numbers."""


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

    One row per group that has either, by column header; a missing reference is ``"–"``. The last column is the
    normalised score of an ``eval_score`` of 1 (every block in at the end of every evaluation episode): the most
    any policy can score there.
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
                "every block in, normalised": _num(group.normalized_value(1.0), 1),
            })  # fmt: skip
    return out


REFERENCES: Final = (
    "The 0 and 100 of the normalised score, per protocol config and held-out embodiment: the final "
    f"`eval_score` of the random policy and of SAC on the ground-truth reward, over {SEEDS} seeds (their rows "
    "above give the commands). A final score R normalises as `100 (R - R_random) / (R_gt - R_random)` with "
    "these means, which `mqme_bench.references.reference_scores(embodiment, config).normalize(R)` holds to the "
    "last digit (a test keeps them equal); 100 is ground-truth SAC, not a ceiling. The ceiling is the last column: "
    "the normalised score of a policy with every block in at the end of every evaluation episode. Where ground-truth "
    "SAC ends close to it, the final score leaves a better reward little room above 100, and the sample efficiency "
    "(the curve's mean) separates rewards better."
)


LABEL_FIGURES: Final = {
    "budget": "Kendall's tau against the number of preference pairs",
    "teacher": "Kendall's tau of X-RLHF under each teacher",
}
"""The label studies' figures (``label-study/<name>.png`` beside ``submissions/``), by name: their alt text."""

LABEL_STUDIES: Final = (
    "How a preference reward's quality depends on how many labels it gets and on who gives them: Kendall's tau "
    "on held-out MediumStick's 400 test demos (quick config, seeds 0-4, the reward stage alone) of X-RLHF and "
    "XPrefs at 250 to 5,000 preference pairs, and of X-RLHF at 5,000 pairs labelled by B-Pref's synthetic "
    "teachers (oracle; stochastic, beta 1 and 10; a 10 % mistake rate; myopic, gamma 0.9; ties below an equal "
    "margin of 0.05). Drawn by `python scripts/label_study.py --plot` from the cells in `label-study/`; the "
    'table: `docs/methods.md`, section "Label budget and teacher noise". What a fifth of the labels costs in '
    "policy score is the `xrlhf_1k` row of held-out MediumStick."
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


CLAIMS: Final = (
    "The paper concludes from held-out MediumStick alone; each conclusion below is a rule on this leaderboard's "
    "numbers (normalised final scores and Kendall's tau, means over the 5 seeds), judged on every held-out "
    'embodiment once the rows it compares are complete (until then, "not yet" and what the rule gives on the '
    "seeds in so far: an early read, not a verdict). P(a > b) is the probability of improvement over the "
    "seeds: the seeds support an order a > b when it is at least 0.75 (`claims.SUPPORTED`). "
    "The rules: `mqme_bench/leaderboard/claims.py`."
)


def claim_cells(claims: Sequence[overall.paper_claims.Claim]) -> list[dict[str, str]]:
    """One row per claim: its statement, then its verdict and numbers per held-out embodiment (README and page)."""
    return [
        {"the paper's conclusion": c.statement,
         **{f"held-out {e}": f"{v.label}: {v.text}" for e, v in c.verdicts.items()}}
        for c in claims
    ]  # fmt: skip


def _claims_markdown(ov: overall.Overall) -> list[str]:
    cells = claim_cells(ov.claims)
    headers = list(cells[0])
    lines = [f"### The paper's conclusions on every held-out embodiment, {markdown_code(ov.config)} config", "",
             CLAIMS, "", "| " + " | ".join(headers) + " |", "|" + "---|" * len(headers)]  # fmt: skip
    lines += ["| " + " | ".join(c[h] for h in headers) + " |" for c in cells]
    lines += ["", "In one line each:", ""]
    lines += [f"- {c.statement}: {c.summary()}." for c in ov.claims]
    lines.append("")
    return lines


def _overall_markdown(ov: overall.Overall) -> list[str]:
    lines = [f"## All held-out embodiments, {markdown_code(ov.config)} config", "", OVERALL, ""]
    if ov.ranked:
        lines += [*_markdown_table(overall.cells(ov)), ""]
        words = overall.reading(ov)
        if words:
            lines += ["What the intervals say, from the top:", ""]
            lines += [f"- {line}" for line in words]
            lines.append("")
        lines += [f"**On each held-out embodiment** ({overall.BY_EMBODIMENT_NOTE}):", "",
                  *_markdown_table(overall.by_embodiment(ov)), ""]  # fmt: skip
        for kind in overall.PLOTS if len(ov.ranked) > 1 else ():
            lines += [f"![{kind}](plots/{ov.key}__{kind}.png)", ""]
    missing = overall.so_far(ov)
    if missing:
        lines += [f"**Runs so far** ({overall.SO_FAR_NOTE}):", "", *_markdown_table(missing), ""]
    single = overall.one_embodiment(ov)
    if single:
        lines += [f"**On one held-out embodiment only** ({overall.ONE_EMBODIMENT_NOTE}):", "",
                  *_markdown_table(single), ""]  # fmt: skip
    return lines + _claims_markdown(ov)


def readme(groups: Sequence[Group], overalls: Sequence[overall.Overall], figures: Sequence[str] = ()) -> str:
    """The leaderboard's ``README.md``; ``figures``: the ``LABEL_FIGURES`` present in ``label-study/``."""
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
    if figures:
        lines += ["## Label budget and teacher noise", "", LABEL_STUDIES, ""]
        for name in figures:
            lines += [f"![{LABEL_FIGURES[name]}](label-study/{name}.png)", ""]
    references = reference_cells(groups)
    if references:
        lines += ["## Reference scores", "", REFERENCES, "", *_markdown_table(references), ""]
    if not groups:
        lines += ["No submissions yet.", ""]
    return "\n".join(lines)


CSV_COLUMNS: Final = (
    "method", "config", "embodiment", "seed", "complete", "final_step", "final_eval_score", "final_eval_return",
    "kendall_tau", "pairwise_accuracy", "labels", "reward_learning_s", "rl_wall_time_s", "artefact_sha256",
    "git_commit", "normalised_final", "normalised_efficiency",
)  # fmt: skip
"""``normalised_*``: the run against its own embodiment's random and ground-truth rows (the aggregate's scores)."""


def scores_csv(rows: Sequence[Row], overalls: Sequence[overall.Overall]) -> str:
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
            rm, final = r.reward_metrics, r.final
            assert final is not None  # a submitted run holds every evaluation of its config
            writer.writerow([
                r.method, r.config["name"], r.embodiment, r.seed, int(row.complete), final.step,
                repr(final.eval_score), repr(final.eval_return),
                "" if rm is None or rm.kendall_tau is None else repr(rm.kendall_tau),
                "" if rm is None or rm.pairwise_accuracy is None else repr(rm.pairwise_accuracy),
                row.labels, "" if r.reward.learning_wall_time_s is None else f"{r.reward.learning_wall_time_s:.1f}",
                f"{r.wall_time_s:.1f}", r.reward.artefact_sha256 or "", r.git_commit or "",
                *("" if np.isnan(v) else f"{v:.4f}" for v in
                  normalised.get((r.config["name"], r.method, r.embodiment, r.seed), (np.nan, np.nan))),
            ])  # fmt: skip
    return buffer.getvalue()
