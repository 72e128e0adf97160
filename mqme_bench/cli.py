"""The ``mqme-bench`` command line: environments, rollout videos, datasets, reward artefacts."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import cast

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

import mqme_bench
from mqme_bench.envs.sweep import LAYOUTS, SweepEnv
from mqme_bench.results import current_umask

POLICIES = ("expert", "random", "forward")


def make_policy(name: str, embodiment: str, seed: int) -> Callable[[dict], np.ndarray]:
    """A rollout policy from the step's ``info``: the scripted expert, uniform random, or full speed ahead."""
    dim = mqme_bench.get_embodiment(embodiment).action_dim
    if name == "expert":
        from mqme_bench.experts import make_expert

        expert = make_expert(embodiment)
        expert.reset()
        return lambda info: expert.act(info["world_state"])
    if name == "forward":  # pushes whatever lies straight ahead into the goal
        ahead = np.array([1.0] + [0.0] * (dim - 1), np.float32)
        return lambda info: ahead
    rng = np.random.default_rng(seed)
    return lambda info: rng.uniform(-1.0, 1.0, dim).astype(np.float32)


def render_rollout(args: argparse.Namespace) -> int:
    """Play one episode, write its frames as a video, print the return."""
    out = Path(args.out)
    if out.suffix.lower() not in (".mp4", ".gif"):
        raise SystemExit(f"--out must end in .mp4 or .gif, got {out.name!r}")
    _check_output(out)
    _check_video_writer(out)
    env = gym.make(args.env_id, render_size=args.size, layout=args.layout, view=args.view)
    policy = make_policy(args.policy, cast(SweepEnv, env.unwrapped).embodiment.name, args.seed)
    _, info = env.reset(seed=args.seed)
    frames = [cast(NDArray[np.uint8], env.render())]  # a SweepEnv renders rgb_array frames
    episode_return, truncated, terminated = 0.0, False, False
    assert env.spec is not None  # gymnasium.make sets it
    with tqdm(total=env.spec.max_episode_steps, desc=f"{args.env_id} ({args.policy})", unit="step") as bar:
        while not (terminated or truncated):
            _, reward, terminated, truncated, info = env.step(policy(info))
            episode_return += float(reward)
            frames.append(cast(NDArray[np.uint8], env.render()))
            bar.update()
            bar.set_postfix(blocks_in_goal=info["blocks_in_goal"])
    out.parent.mkdir(parents=True, exist_ok=True)
    # Write beside the target, then rename: an interrupted run never leaves a half-written video.
    fd, tmp = tempfile.mkstemp(suffix=out.suffix, dir=out.parent)
    os.close(fd)
    try:
        fps = env.metadata["render_fps"]
        if out.suffix.lower() == ".gif":
            iio.imwrite(tmp, np.stack(frames), duration=1000 / fps, loop=0)
        else:
            iio.imwrite(tmp, np.stack(frames), fps=fps, codec="libx264", macro_block_size=1)
        os.chmod(tmp, 0o666 & ~current_umask())  # mkstemp makes 0600; a video is shared like any output
        os.replace(tmp, out)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    print(
        f"return {episode_return:.3f} over {len(frames) - 1} steps; blocks in goal at the end: "
        f"{info['blocks_in_goal']}/3; video: {out}"
    )
    return 0


def _check_video_writer(out: Path) -> None:
    """Fail before any work if ``out`` is an .mp4 and no ffmpeg writer is installed (the ``video`` extra)."""
    if out.suffix.lower() != ".mp4":
        return
    for module in ("imageio_ffmpeg", "av"):  # imageio writes .mp4 through either
        try:
            __import__(module)
            return
        except ImportError:
            continue
    raise SystemExit(f'--out {out.name}: an .mp4 needs ffmpeg: pip install "mqme-bench[video]" (or write a .gif)')


def _check_output(out: Path) -> None:
    """Fail before any work if ``out`` cannot be written (a folder, an unwritable place, a name too long)."""
    folder = out.parent if str(out.parent) else Path(".")
    try:
        if out.is_dir():
            raise SystemExit(f"--out {out} is a folder; give a file name such as {out / 'rollout.gif'}")
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=f".{out.stem[:50]}.", suffix=out.suffix):
            pass
        if len(out.name.encode()) > os.pathconf(folder, "PC_NAME_MAX"):
            raise OSError(f"file name longer than {os.pathconf(folder, 'PC_NAME_MAX')} bytes")
    except OSError as err:
        raise SystemExit(f"--out {out} cannot be written: {err.strerror or err}") from err


def _non_negative(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def list_envs(_: argparse.Namespace) -> int:
    for emb in mqme_bench.EMBODIMENTS.values():
        print(f"{emb.env_id:28s} action dim {emb.action_dim}  state dim {emb.state_dim}  {emb.max_episode_steps} steps")
    return 0


def _dataset_build(args: argparse.Namespace) -> int:
    from mqme_bench.data.build import build, record_manifest

    folder = build(args.dataset_id, force=args.force, check=not args.record_manifest)
    if args.record_manifest:
        print(f"recorded the manifest in {record_manifest(args.dataset_id, folder)}")
    print(f"{args.dataset_id} is built at {folder}")
    return 0


def _dataset_verify(args: argparse.Namespace) -> int:
    from mqme_bench.data import verify

    card = verify(args.dataset_id)
    print(f"{args.dataset_id}: all {len(card.manifest)} files match the manifest, and it was built from this card")
    return 0


def _dataset_info(args: argparse.Namespace) -> int:
    from mqme_bench.data import get_card, load_or_build

    card = get_card(args.dataset_id)
    counts = load_or_build(card.id, split=None).counts()
    levels = sorted({lv for lv_counts in card.per_level.values() for lv in lv_counts})
    print(f"{card.id}: {card.description}\n")
    header = "| embodiment | split | " + " | ".join(f"{lv} blocks" for lv in levels) + " | total |"
    print(header)
    print("|---|---|" + "---:|" * (len(levels) + 1))
    for emb in card.embodiments:
        for split in ("train", "test"):
            row = [counts.get((emb, split, lv), 0) for lv in levels]
            print(f"| {emb} | {split} | " + " | ".join(str(n) for n in row) + f" | {sum(row)} |")
    return 0


def _dataset_card(args: argparse.Namespace) -> int:
    from mqme_bench.data import get_card

    print(get_card(args.dataset_id).to_markdown(), end="")
    return 0


def _dataset_export(args: argparse.Namespace) -> int:
    from mqme_bench.data import get_card, load_or_build
    from mqme_bench.data.export import export_minari, export_xirl

    card = get_card(args.dataset_id)
    split = None if args.split == "both" else args.split
    episodes = load_or_build(card.id, split=split, embodiments=args.embodiments)
    if args.format == "xirl":
        out = export_xirl(episodes, args.out, size=args.size, overwrite=args.overwrite)
    else:
        out = export_minari(episodes, card.id, args.out, overwrite=args.overwrite, env_kwargs=card.env_kwargs)
    print(f"exported {len(episodes)} episodes of {card.id} as {args.format} to {out}")
    return 0


def _experts(args: argparse.Namespace) -> int:
    from mqme_bench.experts import success_rate

    print(f"| embodiment | all 3 blocks in at the end ({args.episodes} episodes, seeds {args.seed}..) |")
    print("|---|---:|")
    for name in mqme_bench.EMBODIMENTS:
        rate = success_rate(name, args.episodes, seed=args.seed, progress=True)
        print(f"| {name} | {100 * rate:.1f} % |")
    return 0


def _reward_metrics(args: argparse.Namespace) -> int:
    """Score a reward artefact on an embodiment's test demos (no method code needed) and print the metrics."""
    import json
    from dataclasses import asdict

    from mqme_bench.data.splits import test_demos
    from mqme_bench.metrics import ground_truth_metrics, reward_metrics
    from mqme_bench.rewards import load_reward

    reward = load_reward(args.path)
    demos = test_demos(args.embodiment, dataset=args.dataset, progress=not args.no_progress)
    metrics, truth = reward_metrics(reward, demos), ground_truth_metrics(demos)
    if args.json:
        print(json.dumps({"artefact_sha256": reward.sha256, "dataset": args.dataset, **asdict(metrics)}, indent=2))
        return 0

    def fmt(v: float | None) -> str:
        return "n/a" if v is None else f"{v:.4f}"

    print(f"{args.path} ({reward.method}, {reward.kind}, {reward.frame_size} px, sha256 {reward.sha256[:12]})")
    print(f"on {metrics.n_episodes} {args.embodiment} test demos of {args.dataset}:")
    print(f"                       {'this reward':>11}  {'ground truth':>12}")
    for label, name in (("Kendall's tau", "kendall_tau"), ("pairwise accuracy", "pairwise_accuracy"),
                        ("progress correlation", "progress_correlation")):  # fmt: skip
        print(f"  {label:<20} {fmt(getattr(metrics, name)):>11}  {fmt(getattr(truth, name)):>12}")
    print(f"  ({metrics.n_pairs} pairs with different returns; progress over {metrics.n_progress_episodes} episodes)")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from mqme_bench import grid

    cells = grid.cells(grid.parse_methods(args.methods, args.repo), grid.parse_holdout(args.holdout),
                       grid.parse_seeds(args.seeds), args.config, args.method_args)  # fmt: skip
    if args.jobs is not None and args.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
    if args.dry_run:
        from mqme_bench.leaderboard.submission import seed_finished

        todo = []
        for c in cells:
            done = seed_finished(args.submissions, c.key)
            todo += [] if done else [c]
            print(f"{'filed' if done else 'to run':7s} {c.name}: {' '.join(c.command())}")
        grid.check_method_files(todo, Path(args.submissions), args.repo.resolve())
        return 0
    outcomes = grid.run(
        cells, submissions=args.submissions, runs=args.runs, repo=args.repo, backend=args.backend, jobs=args.jobs,
        address=args.address, reuse_rewards=args.reuse_rewards,
        on_filed=grid.after_filing(args.submissions, rebuild=args.rebuild, commit=args.commit),
    )  # fmt: skip
    counts = {s: sum(o.status == s for o in outcomes) for s in ("done", "skipped", "failed")}
    print(f"sweep of {len(cells)} runs: {counts['done']} ran, {counts['skipped']} skipped (filed, or in use), "
          f"{counts['failed']} failed; submissions in {args.submissions}")  # fmt: skip
    for o in outcomes:
        if o.status == "failed":
            print(f"  FAILED {o.cell.name}:\n    " + "\n    ".join(o.note.splitlines()[-8:]))
    return 1 if counts["failed"] else 0


def _leaderboard_validate(args: argparse.Namespace) -> int:
    from mqme_bench.leaderboard.submission import validate

    for folder in args.folders:
        sub = validate(folder, rescore=not args.no_rescore)
        first = sub.first
        print(f"{folder}: valid: {sub.method}, held-out {first.embodiment}, {first.config['name']} config, "
              f"seeds {', '.join(map(str, sorted(sub.results)))}")  # fmt: skip
    return 0


def _leaderboard_schema(args: argparse.Namespace) -> int:
    from mqme_bench.leaderboard.schema import schema_files, write_schemas

    if args.out is None:
        for name, text in schema_files().items():
            print(f"// {name}\n{text}")
        return 0
    for path in write_schemas(args.out):
        print(f"wrote {path}")
    return 0


def _leaderboard_submit(args: argparse.Namespace) -> int:
    from mqme_bench.leaderboard.submission import pack

    out = pack(args.folder, args.out)
    print(f"{args.folder.resolve()} is valid; packed as {out} ({out.stat().st_size / 1e6:.1f} MB): open a pull "
          f"request that adds the folder under leaderboard/submissions/")  # fmt: skip
    return 0


def _leaderboard_build(args: argparse.Namespace) -> int:
    from mqme_bench.leaderboard import build

    if args.check:
        differ = build.differences(args.submissions, args.out, rescore=args.rescore)
        if differ:
            print(f"{args.out} is not what build makes from {args.submissions}: " + ", ".join(differ))
            return 1
        print(f"{args.out} is exactly what build makes from {args.submissions}")
        return 0
    written = build.build(args.submissions, args.out, rescore=args.rescore)
    print(f"built {len(written)} files in {args.out} from {args.submissions}")
    return 0


class _Parser(argparse.ArgumentParser):
    """An argument parser whose ``--help`` shows every default; its subcommands' parsers are ``_Parser`` too."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", argparse.ArgumentDefaultsHelpFormatter)
        super().__init__(*args, **kwargs)


def build_parser() -> argparse.ArgumentParser:
    """The ``mqme-bench`` parser: each command sets ``func``, which ``main`` calls with the parsed arguments."""
    parser = _Parser(prog="mqme-bench", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)
    _add_env_commands(sub)
    _add_dataset_commands(sub)
    _add_reward_metrics_command(sub)
    _add_sweep_command(sub)
    _add_leaderboard_commands(sub)
    return parser


def _add_env_commands(sub: argparse._SubParsersAction) -> None:
    """``envs`` (the registered ids), ``render`` (one rollout as a video), ``experts`` (their success rates)."""
    sub.add_parser("envs", help="list the registered environments").set_defaults(func=list_envs)
    render = sub.add_parser("render", help="record one rollout to an .mp4 or .gif and print its return")
    render.add_argument("env_id", choices=mqme_bench.ENV_IDS)
    render.add_argument("--out", default="rollout.gif", help="video path (.mp4 or .gif)")
    render.add_argument(
        "--policy", choices=POLICIES, default="expert", help="scripted expert, random, or full speed ahead"
    )
    render.add_argument("--seed", type=_non_negative, default=0, help="reset seed (the layout, a random policy)")
    render.add_argument("--size", type=int, default=384, help="frame size in pixels")
    render.add_argument("--layout", choices=LAYOUTS, default="random", help="block layout")
    render.add_argument("--view", choices=("allo", "ego"), default="allo", help="allocentric or egocentric camera")
    render.set_defaults(func=render_rollout)

    experts = sub.add_parser("experts", help="success rates of the scripted experts on the default layouts")
    experts.add_argument("--episodes", type=_positive, default=200, help="episodes per embodiment")
    experts.add_argument("--seed", type=_non_negative, default=0, help="seed of the first episode")
    experts.set_defaults(func=_experts)


def _add_dataset_commands(sub: argparse._SubParsersAction) -> None:
    """``dataset build | verify | info | card | export``: a versioned dataset, from its card in ``datasets/``."""
    dataset = sub.add_parser("dataset", help="build, verify, describe or export a versioned dataset")
    ds = dataset.add_subparsers(dest="dataset_command", required=True)
    b = ds.add_parser("build", help="generate a dataset deterministically (checked against its manifest)")
    b.add_argument("dataset_id")
    b.add_argument("--force", action="store_true", help="rebuild even if already built")
    b.add_argument(
        "--record-manifest", action="store_true", help="(maintainers) write the built files' sha256 into the card"
    )
    b.set_defaults(func=_dataset_build)
    v = ds.add_parser("verify", help="check a built dataset's files against the card's sha256 manifest")
    v.add_argument("dataset_id")
    v.set_defaults(func=_dataset_verify)
    i = ds.add_parser("info", help="counts per embodiment x split x final blocks in goal (builds on first use)")
    i.add_argument("dataset_id")
    i.set_defaults(func=_dataset_info)
    c = ds.add_parser("card", help="print the dataset's card (Markdown), as kept in datasets/")
    c.add_argument("dataset_id")
    c.set_defaults(func=_dataset_card)
    x = ds.add_parser("export", help="write a dataset for other tools: Minari, or XIRL frame folders")
    x.add_argument("dataset_id")
    x.add_argument("--format", choices=("minari", "xirl"), required=True)
    x.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output folder (Minari: the datasets root; read it back with MINARI_DATASETS_PATH=<out> and "
        "minari.load_dataset(<id>))",
    )
    x.add_argument("--split", choices=("train", "test", "both"), default="both", help="which split to export")
    x.add_argument("--embodiments", nargs="+", default=None, help="default: all")
    x.add_argument("--size", type=int, default=112, help="frame size for --format xirl")
    x.add_argument("--overwrite", action="store_true")
    x.set_defaults(func=_dataset_export)


def _add_reward_metrics_command(sub: argparse._SubParsersAction) -> None:
    """``reward-metrics``: a reward artefact scored on a held-out embodiment's test demos."""
    rm = sub.add_parser("reward-metrics", help="score a reward artefact (.onnx) on the held-out test demos")
    rm.add_argument("path", type=Path, help="a reward artefact, e.g. runs/xrlhf__mediumstick__quick__seed0/reward.onnx")
    rm.add_argument("--embodiment", choices=tuple(mqme_bench.EMBODIMENTS), default="mediumstick",
                    help="the held-out embodiment whose test demos score the reward")  # fmt: skip
    rm.add_argument("--dataset", default="mqme-sweep-v0", help="whose test split to score on")
    rm.add_argument("--json", action="store_true", help="print the metrics as JSON")
    rm.add_argument("--no-progress", action="store_true", help="no progress bar while the demos load")
    rm.set_defaults(func=_reward_metrics)


def _add_sweep_command(sub: argparse._SubParsersAction) -> None:
    """``sweep``: methods x held-out embodiments x seeds, each finished run filed as a submission."""
    from mqme_bench.leaderboard.submission import SUBMISSIONS_DIR

    sw = sub.add_parser("sweep", help="run methods x held-out embodiments x seeds; file each run as a submission")
    sw.add_argument(
        "--methods",
        default="gt_sac",
        help="method names, comma-separated, or all; a name not shipped runs algorithms/<name>.py",
    )
    sw.add_argument("--seeds", default="0-4", help="e.g. 0-4, 0,3 or 0-2,7")
    sw.add_argument("--holdout", default="mediumstick", help="held-out embodiment(s), comma-separated, or all")
    sw.add_argument("--config", choices=("quick", "paper", "smoke"), default="quick", help="protocol config")
    sw.add_argument("--backend", choices=("local", "ray"), default="local", help="worker processes here, or Ray")
    sw.add_argument("--address", default=None, help="Ray cluster address (--backend ray; default: a local Ray)")
    sw.add_argument("--jobs", type=int, default=None, help="runs at once on the local backend (default: one per core)")
    sw.add_argument("--submissions", type=Path, default=SUBMISSIONS_DIR, help="where finished runs are filed")
    sw.add_argument("--runs", type=Path, default=Path("runs"), help="run folders (checkpoints; resumed on rerun)")
    sw.add_argument("--repo", type=Path, default=Path("."), help="the checkout holding algorithms/")
    sw.add_argument(
        "--reuse-rewards",
        type=Path,
        default=None,
        help="start learned cells from rewards in DIR/<method>/<embodiment>/<config>/seed<k>/",
    )
    sw.add_argument("--method-args", nargs=argparse.REMAINDER, default=[],
                    help="everything after it goes to every method file, "
                         "e.g. --method-args --protocol.total-steps 2000")  # fmt: skip
    sw.add_argument("--dry-run", action="store_true", help="list the grid's runs and commands, run nothing")
    sw.add_argument(
        "--rebuild",
        type=Path,
        default=None,
        help="rebuild the leaderboard into this folder after each filed run (e.g. leaderboard)",
    )
    sw.add_argument("--commit", action="store_true", help="(maintainers) git-commit each filed run on its own")
    sw.set_defaults(func=_sweep)


def _add_leaderboard_commands(sub: argparse._SubParsersAction) -> None:
    """``leaderboard validate | schema | submit | build``: submissions checked, packed and aggregated."""
    from mqme_bench.leaderboard.submission import SUBMISSIONS_DIR

    board = sub.add_parser("leaderboard", help="validate, pack and aggregate submissions; the JSON Schemas")
    lb = board.add_subparsers(dest="leaderboard_command", required=True)
    v = lb.add_parser("validate", help="check submission folders (schema, seeds, leakage, curves, rescored metrics)")
    v.add_argument("folders", type=Path, nargs="+")
    v.add_argument("--no-rescore", action="store_true", help="skip recomputing reward metrics from the artefacts")
    v.set_defaults(func=_leaderboard_validate)
    s = lb.add_parser("schema", help="print (or write) the JSON Schemas of results files and manifests")
    s.add_argument("--out", type=Path, default=None, help="folder to write the .schema.json files into")
    s.set_defaults(func=_leaderboard_schema)
    p = lb.add_parser("submit", help="validate a submission folder and pack it as <folder>.tar.gz")
    p.add_argument("folder", type=Path)
    p.add_argument("--out", type=Path, default=None, help="the archive (default: beside the folder)")
    p.set_defaults(func=_leaderboard_submit)
    b = lb.add_parser("build", help="write leaderboard/README.md, index.html, scores.csv and plots/")
    b.add_argument("--submissions", type=Path, default=SUBMISSIONS_DIR, help="the submission folders")
    b.add_argument("--out", type=Path, default=Path("leaderboard"), help="where the leaderboard files go")
    b.add_argument("--rescore", action="store_true", help="also recompute every artefact's reward metrics")
    b.add_argument("--check", action="store_true", help="exit 1 if the files on disk differ from what build makes")
    b.set_defaults(func=_leaderboard_build)


def main(argv: list[str] | None = None) -> int:
    from mqme_bench.data.dataset import DatasetError

    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except (DatasetError, ValueError, RuntimeError) as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    except OSError as err:  # one line for the data root (e.g. read-only); anything else keeps its traceback
        from mqme_bench.data.dataset import DATA_DIR_ENV, data_root

        root = data_root().absolute()
        path = Path(err.filename).absolute() if isinstance(err.filename, str) else None
        if path is None or not (path == root or root in path.parents):
            raise
        print(f"error: cannot use {path} ({err.strerror or err}) in the data root {root}; "
              f"set ${DATA_DIR_ENV} to another folder", file=sys.stderr)  # fmt: skip
        return 2


if __name__ == "__main__":
    sys.exit(main())
