"""Export episodes to other tools' formats: the XIRL / MQME frame folders and Minari datasets.

XIRL layout (``export_xirl``), as XIRL's ``VideoDataset`` and the MQME paper's loaders read it::

    <out_dir>/{train,valid}/<embodiment>/<episode_id>/<frame_idx>.png   # T + 1 frames, 0.png = reset state
    <out_dir>/{train,valid}/<embodiment>/<episode_id>/rewards.json      # one line: the T per-step rewards

Our split ``"test"`` is XIRL's ``"valid"``. ``rewards.json`` holds the ground-truth rewards (fraction
of blocks in the goal, in {0, 1/3, 2/3, 1}) as one JSON list on one line; its sum is the episode's
return and its mean the quality score ``Episode.mean_reward``.

Minari mapping (``export_minari``): Minari datasets are single-environment, so a dataset ``<name>-v<N>``
becomes one Minari dataset per (embodiment, split) present, with id ``<name>/<embodiment>/<split>-v<N>``
(``minari_dataset_id``), e.g. ``mqme-sweep-v0`` -> ``mqme-sweep/mediumstick/train-v0`` and
``mqme-sweep/mediumstick/test-v0``; the namespaces ``mqme-sweep`` and ``mqme-sweep/<embodiment>`` carry
descriptions. Each Minari episode holds:

| field | shape | content |
|---|---|---|
| ``observations`` | ``(T + 1, 16)`` float32 (17 for the gripper) | the env's ``obs_type="state"`` observation |
| ``actions`` | ``(T, action_dim)`` float32 | actions taken |
| ``rewards`` | ``(T,)`` float64 | ground-truth rewards |
| ``terminations`` | ``(T,)`` bool | all False (the task never terminates) |
| ``truncations`` | ``(T,)`` bool | True at the last step only (the ``TimeLimit``) |
| ``infos["world_state"]`` | ``(T + 1, 20)`` float64 | the world states (render frames from them) |

and as per-episode metadata (``dataset.storage.get_episode_metadata``): ``seed`` (Minari's own field:
the ``reset(seed=...)``), ``episode_id`` (ours, not Minari's index), ``mqme_dataset_id``, ``embodiment``,
``split``, ``final_blocks``, ``noise``, ``policy`` and ``rewards_sum/mean/std/min/max``.

Dataset metadata: the card's description (plus the embodiment, the split and ``SCORE_NOTE``),
``ref_min_score``/``ref_max_score`` (mean returns of the uniform-random policy and of the scripted
expert) with ``num_episodes_average_score`` the number of episodes they are means over,
``code_permalink`` the project's ``PROJECT_URL``, and the generating policies as ``algorithm_name``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import shutil
import tempfile
import warnings
from collections import Counter
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import imageio.v3 as iio
import numpy as np
from numpy.typing import NDArray
from tqdm import tqdm

from mqme_bench import PROJECT_URL, __version__
from mqme_bench.data.cards import SPLITS, get_card, is_dataset_id
from mqme_bench.data.dataset import Episode
from mqme_bench.envs.embodiments import get_embodiment
from mqme_bench.envs.world import state_observation
from mqme_bench.experts import reference_returns

XIRL_SPLITS = {"train": "train", "test": "valid"}
REWARDS_FILE = "rewards.json"
MINARI_INSTALL_HINT = 'pip install "mqme-bench[minari]"'
_TMP_PREFIX = ".mqme-export-tmp-"
SCORE_NOTE = (
    "Minari's normalised score (minari.get_normalized_score) runs from the uniform-random policy (0) to the "
    "scripted expert (1), over episode returns; it is not the leaderboard's normalised score, which runs from "
    "the random policy (0) to ground-truth SAC (100), over the final eval_score."
)
"""What every exported dataset's description says about the two normalisations."""


# ----------------------------------------------------------------------------------------------
# XIRL


def xirl_episode_dir(out_dir: Path, episode: Episode) -> Path:
    """Where ``export_xirl`` puts an episode: ``out_dir/{train,valid}/<embodiment>/<episode_id>``."""
    return Path(out_dir) / _xirl_split(episode.split) / episode.embodiment / str(episode.episode_id)


def export_xirl(
    episodes: Sequence[Episode],
    out_dir: Path | str,
    size: int | tuple[int, int] = 112,
    progress: bool = True,
    *,
    overwrite: bool = False,
    cache_dir: Path | None = None,
) -> Path:
    """Write episodes as XIRL / MQME frame folders: one PNG per frame and a ``rewards.json``.

    Args:
        episodes: the episodes (any embodiments, splits ``"train"`` and ``"test"``); their
            (embodiment, split, episode_id) must be unique.
        out_dir: root of the layout (see the module docstring).
        size: frame size in pixels, ``int`` for square or ``(height, width)``.
        progress: show a tqdm bar (one tick per episode).
        overwrite: if ``out_dir`` is not empty, delete its ``train/`` and ``valid/`` folders (and
            leftovers of an interrupted export) first; anything else in it is kept.
        cache_dir: passed to ``Episode.frames`` to reuse rendered frames.

    Returns:
        ``out_dir``.

    Each episode folder appears atomically: it is written under a temporary folder in ``out_dir``
    and renamed into place, so an interrupted export never leaves a partial episode in the tree.

    Raises:
        FileExistsError: ``out_dir`` is not empty and ``overwrite`` is False.
        ValueError: an unknown split, or two episodes with the same folder.
    """
    out_dir = Path(out_dir)
    episodes = list(episodes)
    folders = [xirl_episode_dir(out_dir, e) for e in episodes]
    dupes = sorted(str(f.relative_to(out_dir)) for f, n in Counter(folders).items() if n > 1)
    if dupes:
        raise ValueError(f"episodes map to the same XIRL folder (mixing datasets?): {dupes[:4]}")
    if out_dir.exists() and any(out_dir.iterdir()):
        if not overwrite:
            raise FileExistsError(
                f"{out_dir} is not empty; pass overwrite=True to replace its train/ and valid/ folders, "
                "or choose an empty folder"
            )
        for name in XIRL_SPLITS.values():
            shutil.rmtree(out_dir / name, ignore_errors=True)
        for stale in out_dir.glob(_TMP_PREFIX + "*"):
            shutil.rmtree(stale, ignore_errors=True)
    out_dir.mkdir(parents=True, exist_ok=True)

    with tempfile.TemporaryDirectory(prefix=_TMP_PREFIX, dir=out_dir) as tmp_root:
        for episode, folder in zip(tqdm(episodes, desc="export xirl", unit="episode", disable=not progress), folders):
            tmp = Path(tmp_root) / "episode"
            tmp.mkdir()
            try:
                _write_xirl_episode(tmp, episode, size, cache_dir)
                folder.parent.mkdir(parents=True, exist_ok=True)
                os.replace(tmp, folder)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
    return out_dir


def _xirl_split(split: str) -> str:
    if split not in XIRL_SPLITS:
        raise ValueError(f"unknown split {split!r}; episodes must be in {list(XIRL_SPLITS)}")
    return XIRL_SPLITS[split]


def _write_xirl_episode(folder: Path, episode: Episode, size: int | tuple[int, int], cache_dir: Path | None) -> None:
    for i, frame in enumerate(episode.frames(size, cache_dir=cache_dir)):
        iio.imwrite(folder / f"{i}.png", frame)
    # One line, as the MQME loaders read it (``eval(f.readlines()[0])``); json keeps floats exact.
    (folder / REWARDS_FILE).write_text(json.dumps([float(r) for r in episode.rewards]) + "\n")


# ----------------------------------------------------------------------------------------------
# Minari


def minari_dataset_id(dataset_id: str, embodiment: str, split: str) -> str:
    """The Minari id of one embodiment and split of a dataset: ``<name>/<embodiment>/<split>-v<N>``.

    >>> minari_dataset_id("mqme-sweep-v0", "mediumstick", "train")
    'mqme-sweep/mediumstick/train-v0'
    """
    if not is_dataset_id(dataset_id):
        raise ValueError(f"dataset id {dataset_id[:60]!r} must look like 'name-v0'")
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; choose one of {list(SPLITS)}")
    name, version = dataset_id.rsplit("-v", 1)
    return f"{name}/{get_embodiment(embodiment).name}/{split}-v{version}"


def export_minari(
    episodes: Sequence[Episode],
    dataset_id: str | None = None,
    out_dir: Path | str | None = None,
    *,
    overwrite: bool = False,
    env_kwargs: dict[str, Any] | None = None,
    eval_env: str | None = None,
    data_format: str = "hdf5",
    author: str | None = "mqme-bench",
    author_email: str | None = None,
    code_permalink: str | None = PROJECT_URL,
    description: str | None = None,
    reference_episodes: int = 50,
) -> Path:
    """Write episodes as Minari datasets, one per (embodiment, split); see the module docstring.

    Load them back, offline, with ``MINARI_DATASETS_PATH=<returned root>`` and
    ``minari.load_dataset(minari_dataset_id(dataset_id, embodiment, split))``.

    Args:
        episodes: the episodes to export (any embodiments and splits).
        dataset_id: ``name-vN`` the Minari ids derive from; default the episodes' own
            ``dataset_id`` (which must then be the same for all).
        out_dir: Minari datasets root to write into; default ``$MINARI_DATASETS_PATH``, else
            ``~/.minari/datasets``.
        overwrite: replace Minari datasets of the same ids (Minari itself refuses to).
        env_kwargs: ``gymnasium.make`` keyword arguments recorded in the ``env_spec``; default the
            dataset card's ``env_kwargs`` when ``dataset_id`` has a shipped card, else none.
            ``obs_type`` must stay ``"state"``: the observations are state observations.
        eval_env: env id stored as ``eval_env_spec`` (e.g. a held-out embodiment's); default the
            collecting env.
        data_format: Minari backend, ``"hdf5"`` (default; needs h5py) or ``"arrow"`` / ``"parquet"``
            (need pyarrow).
        author, author_email, code_permalink, description: Minari provenance metadata; the
            description defaults to the card's, whatever ``env_kwargs`` is (followed by the
            embodiment, the split and ``SCORE_NOTE``), ``code_permalink`` to ``PROJECT_URL``.
        reference_episodes: episodes of the uniform-random policy and of the scripted expert
            whose mean returns become ``ref_min_score`` and ``ref_max_score`` (so
            ``minari.get_normalized_score`` works), per embodiment
            (``experts.reference_returns``); recorded as ``num_episodes_average_score``.

    Returns:
        The Minari datasets root written into.

    Each dataset is written under a temporary root beside the final one and moved into place, so
    an interrupted export leaves no partial dataset under its id. The ``MINARI_DATASETS_PATH``
    environment variable is changed while writing (restored after): do not export from two
    threads at once.

    Raises:
        ImportError: minari (or its backend) is not installed.
        FileExistsError: a Minari dataset of the same id exists and ``overwrite`` is False.
    """
    minari = _import_minari(data_format)
    from minari.namespace import create_namespace, list_local_namespaces

    episodes = list(episodes)
    if not episodes:
        raise ValueError("no episodes to export")
    if dataset_id is None:
        ids = sorted({e.dataset_id for e in episodes})
        if len(ids) != 1:
            raise ValueError(f"episodes come from several datasets {ids}; pass dataset_id")
        dataset_id = ids[0]
    try:
        card = get_card(dataset_id)
    except ValueError:
        card = None
    if env_kwargs is None:
        env_kwargs = dict(card.env_kwargs) if card is not None else {}
    card_description = card.description if card is not None else None
    if env_kwargs.get("obs_type", "state") != "state":
        raise ValueError(f"env_kwargs obs_type={env_kwargs['obs_type']!r}: the exported observations are 'state'")

    groups: dict[tuple[str, str], list[Episode]] = {}
    for e in episodes:
        groups.setdefault((e.embodiment, e.split), []).append(e)
    mids = {key: minari_dataset_id(dataset_id, *key) for key in groups}

    with _datasets_path(out_dir) as root:
        for mid in mids.values():
            final = root / mid
            if final.exists() and not overwrite:
                raise FileExistsError(f"Minari dataset {mid} already exists at {final}; pass overwrite=True")
        name = dataset_id.rsplit("-v", 1)[0]
        namespaces = {name: f"MQME benchmark datasets ({name}), one Minari dataset per embodiment and split."}
        for emb, _ in groups:
            namespaces[f"{name}/{emb}"] = f"{name}: the {emb} embodiment's episodes, per split."
        existing = set(list_local_namespaces())
        for ns, text in namespaces.items():
            if ns not in existing:
                create_namespace(ns, description=text)

        references = {emb: reference_returns(emb, reference_episodes) for emb in sorted({e for e, _ in groups})}
        for (emb, split), group in groups.items():
            spec = gym.spec(get_embodiment(emb).env_id)
            spec = dataclasses.replace(spec, kwargs={**spec.kwargs, **env_kwargs})
            buffers = [_episode_buffer(minari, e) for e in group]
            policies = sorted({e.policy for e in group})
            text = description or card_description or f"MQME dataset {dataset_id}."
            final = root / mids[(emb, split)]
            with tempfile.TemporaryDirectory(prefix=_TMP_PREFIX, dir=root) as tmp_root:
                with _datasets_path(Path(tmp_root)), warnings.catch_warnings():
                    warnings.filterwarnings("ignore", message=r"`\w+` is set to None", category=UserWarning)
                    ds = minari.create_dataset_from_buffers(
                        dataset_id=mids[(emb, split)],
                        buffer=buffers,
                        env=spec,
                        eval_env=eval_env or spec,
                        algorithm_name=f"mqme-bench generating policies: {', '.join(policies)}",
                        author=author,
                        author_email=author_email,
                        code_permalink=code_permalink,
                        description=f"{text} Embodiment {emb}, split {split}. {SCORE_NOTE}",
                        data_format=data_format,
                        requirements=[f"mqme-bench>={__version__}"],
                        ref_min_score=references[emb][0],
                        ref_max_score=references[emb][1],
                        num_episodes_average_score=reference_episodes,
                        jpeg_encoding=False,
                    )
                    ds.storage.update_episode_metadata([_episode_metadata(e) for e in group])
                if final.exists():
                    shutil.rmtree(final)
                final.parent.mkdir(parents=True, exist_ok=True)
                os.replace(Path(tmp_root) / mids[(emb, split)], final)
        return root


def _import_minari(data_format: str) -> Any:
    try:
        import minari
    except ImportError as err:
        raise ImportError(f"exporting to Minari needs the minari package: {MINARI_INSTALL_HINT}") from err
    backend = {"hdf5": "h5py", "arrow": "pyarrow", "parquet": "pyarrow"}.get(data_format)
    if backend is None:
        raise ValueError(f"unknown data_format {data_format!r}; choose 'hdf5', 'arrow' or 'parquet'")
    try:
        __import__(backend)
    except ImportError as err:
        extra = "hdf5" if backend == "h5py" else "arrow"
        hint = f'pip install "minari[{extra}]"'
        raise ImportError(f"Minari's {data_format} backend needs {backend}: {hint}") from err
    return minari


@contextlib.contextmanager
def _datasets_path(root: Path | str | None) -> Iterator[Path]:
    """Point ``MINARI_DATASETS_PATH`` at ``root`` (default: Minari's current root) while inside."""
    from minari.storage.datasets_root_dir import get_dataset_path

    old = os.environ.get("MINARI_DATASETS_PATH")
    if root is not None:
        os.environ["MINARI_DATASETS_PATH"] = str(Path(root).resolve())
    try:
        yield Path(get_dataset_path()).resolve()
    finally:
        if old is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = old


def state_observations(episode: Episode) -> NDArray[np.float32]:
    """The env's state observation of every world state: ``(T + 1, state_dim)`` float32."""
    embodiment = get_embodiment(episode.embodiment)
    return np.stack([state_observation(s, embodiment) for s in episode.states])


def _episode_buffer(minari: Any, episode: Episode) -> Any:
    t = episode.length
    truncations = np.zeros(t, bool)
    truncations[-1] = True
    return minari.data_collector.EpisodeBuffer(
        seed=int(episode.seed),
        observations=state_observations(episode),
        actions=np.asarray(episode.actions, np.float32),
        rewards=np.asarray(episode.rewards, np.float64),
        terminations=np.zeros(t, bool),
        truncations=truncations,
        infos={"world_state": np.asarray(episode.states, np.float64)},
    )


def _episode_metadata(episode: Episode) -> dict[str, Any]:
    r = np.asarray(episode.rewards, np.float64)
    return {
        "episode_id": int(episode.episode_id),
        "mqme_dataset_id": episode.dataset_id,
        "embodiment": episode.embodiment,
        "split": episode.split,
        "final_blocks": int(episode.final_blocks),
        "noise": float(episode.noise),
        "policy": episode.policy,
        "rewards_sum": float(r.sum()),
        "rewards_mean": float(r.mean()),
        "rewards_std": float(r.std()),
        "rewards_min": float(r.min()),
        "rewards_max": float(r.max()),
    }
