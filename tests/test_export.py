"""Exports: XIRL / MQME frame folders with rewards.json, and Minari datasets that load back offline."""

from __future__ import annotations

import dataclasses
import json
import re
import subprocess
import sys
import warnings
from pathlib import Path
from typing import Any

import imageio.v3 as iio
import numpy as np
import pytest
from conftest import TINY_ID, play_up

import mqme_bench
from mqme_bench.data.dataset import EpisodeSet
from mqme_bench.data.export import export_minari, export_xirl, minari_dataset_id, xirl_episode_dir
from mqme_bench.envs.world import state_observation


@pytest.fixture(scope="module")
def episodes() -> EpisodeSet:
    """Two LongStick train, one LongStick test and one Gripper train episode (50 or 100 steps)."""
    return EpisodeSet(
        [
            play_up("longstick", 0, 0, "train"),
            play_up("longstick", 1, 1, "train"),
            play_up("longstick", 2, 0, "test"),
            play_up("gripper", 1, 0, "train"),
        ]
    )


def test_fixture_has_varied_nonzero_returns(episodes: EpisodeSet) -> None:
    returns = [e.ground_truth_return for e in episodes]
    assert len(set(returns)) > 1 and max(returns) > 0


# ---------------------------------------------------------------------------------------------- XIRL


@pytest.fixture(scope="module")
def xirl_dir(episodes: EpisodeSet, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_xirl(episodes, tmp_path_factory.mktemp("xirl") / "out", size=64, progress=False)


def test_xirl_export_maps_test_split_to_valid_and_keeps_the_layout(xirl_dir: Path) -> None:
    assert sorted(p.name for p in xirl_dir.iterdir()) == ["train", "valid"]
    assert sorted(p.name for p in (xirl_dir / "train").iterdir()) == ["gripper", "longstick"]
    assert sorted(p.name for p in (xirl_dir / "train" / "longstick").iterdir()) == ["0", "1"]
    assert [p.name for p in (xirl_dir / "valid").iterdir()] == ["longstick"]
    assert [p.name for p in (xirl_dir / "valid" / "longstick").iterdir()] == ["0"]


def test_xirl_export_has_one_png_per_frame_and_rewards_json(episodes: EpisodeSet, xirl_dir: Path) -> None:
    for e in episodes:
        folder = xirl_episode_dir(xirl_dir, e)
        pngs = sorted(folder.glob("*.png"), key=lambda p: int(p.stem))
        assert [int(p.stem) for p in pngs] == list(range(e.length + 1))
        assert sorted(p.name for p in folder.iterdir() if p.suffix != ".png") == ["rewards.json"]


def test_xirl_png_round_trip_equals_episode_frames(episodes: EpisodeSet, xirl_dir: Path) -> None:
    for e in episodes:
        frames = e.frames(64)
        folder = xirl_episode_dir(xirl_dir, e)
        read = np.stack([iio.imread(folder / f"{i}.png") for i in range(len(frames))])
        assert read.dtype == np.uint8 and read.shape == frames.shape == (e.length + 1, 64, 64, 3)
        np.testing.assert_array_equal(read, frames)


def test_xirl_rewards_json_is_one_line_whose_sum_is_the_return(episodes: EpisodeSet, xirl_dir: Path) -> None:
    for e in episodes:
        text = (xirl_episode_dir(xirl_dir, e) / "rewards.json").read_text()
        assert text.count("\n") == 1 and text.endswith("\n")
        rewards = json.loads(text)
        assert rewards == e.rewards.tolist()  # exact floats, one per step
        assert eval(text.splitlines()[0]) == rewards  # how the MQME loaders read it
        assert sum(rewards) == pytest.approx(e.ground_truth_return, rel=1e-12, abs=1e-12)
        assert np.mean(rewards) == pytest.approx(e.mean_reward)


def test_xirl_export_refuses_a_non_empty_folder_unless_overwrite(episodes: EpisodeSet, tmp_path: Path) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("keep me")
    with pytest.raises(FileExistsError, match="overwrite=True"):
        export_xirl(episodes[:1], out, size=32, progress=False)
    stale = out / "train" / "longstick" / "7"
    stale.mkdir(parents=True)
    export_xirl(episodes[:1], out, size=32, progress=False, overwrite=True)
    assert not stale.exists()  # train/ and valid/ are replaced ...
    assert (out / "notes.txt").read_text() == "keep me"  # ... anything else is kept
    assert sorted(p.name for p in out.iterdir()) == ["notes.txt", "train"]  # no temporary folder left
    assert len(list((out / "train" / "longstick" / "0").glob("*.png"))) == episodes[0].length + 1


def test_xirl_export_rejects_duplicate_episode_folders(episodes: EpisodeSet, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="same XIRL folder"):
        export_xirl(EpisodeSet([episodes[0], episodes[0]]), tmp_path / "out", progress=False)


def test_xirl_export_leaves_no_partial_episode_when_writing_fails(
    episodes: EpisodeSet, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = {"n": 0}
    imwrite = iio.imwrite

    def failing_imwrite(path: Path, frame: np.ndarray) -> None:
        calls["n"] += 1
        if calls["n"] > episodes[0].length + 5:  # the first episode completes, the second fails midway
            raise OSError("disk full")
        imwrite(path, frame)

    monkeypatch.setattr("mqme_bench.data.export.iio.imwrite", failing_imwrite)
    out = tmp_path / "out"
    with pytest.raises(OSError, match="disk full"):
        export_xirl(episodes[:2], out, size=32, progress=False)
    assert xirl_episode_dir(out, episodes[0]).is_dir()
    assert not xirl_episode_dir(out, episodes[1]).exists()
    assert sorted(p.name for p in out.iterdir()) == ["train"]  # no temporary folder left


# ---------------------------------------------------------------------------------------------- Minari


@pytest.fixture(scope="module")
def minari() -> Any:
    return pytest.importorskip("minari")


@pytest.fixture(scope="module")
def minari_root(minari: Any, episodes: EpisodeSet, tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("minari")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no provenance nags, no space warnings
        assert export_minari(episodes, out_dir=root) == root.resolve()
    return root


@pytest.fixture
def minari_env(minari_root: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(minari_root))
    return minari_root


def test_minari_ids_are_one_dataset_per_embodiment_and_split(minari: Any, minari_env: Path) -> None:
    assert minari_dataset_id("mqme-sweep-v0", "MediumStick", "test") == "mqme-sweep/mediumstick/test-v0"
    assert sorted(minari.list_local_datasets()) == [
        "mqme-tiny/gripper/train-v0",
        "mqme-tiny/longstick/test-v0",
        "mqme-tiny/longstick/train-v0",
    ]


def test_minari_round_trip_via_load_dataset(minari: Any, episodes: EpisodeSet, minari_env: Path) -> None:
    for key in [("longstick", "train"), ("longstick", "test"), ("gripper", "train")]:
        mine = [e for e in episodes if (e.embodiment, e.split) == key]
        ds = minari.load_dataset(minari_dataset_id(TINY_ID, *key))
        emb = mqme_bench.get_embodiment(key[0])
        assert ds.total_episodes == len(mine) and ds.total_steps == sum(e.length for e in mine)
        assert ds.env_spec is not None and ds.env_spec.id == emb.env_id
        assert ds.observation_space.shape == (emb.state_dim,)
        metadata = list(ds.storage.get_episode_metadata(range(len(mine))))
        for e, got, meta in zip(mine, ds.iterate_episodes(), metadata):
            want_obs = np.stack([state_observation(s, emb) for s in e.states])
            assert got.observations.dtype == np.float32
            np.testing.assert_array_equal(got.observations, want_obs)
            np.testing.assert_array_equal(got.actions, e.actions)
            np.testing.assert_array_equal(got.rewards, e.rewards)
            assert not got.terminations.any()
            assert got.truncations[-1] and not got.truncations[:-1].any()
            np.testing.assert_array_equal(got.infos["world_state"], e.states)
            assert meta["seed"] == e.seed and meta["episode_id"] == e.episode_id
            assert meta["final_blocks"] == e.final_blocks and meta["noise"] == e.noise
            assert meta["policy"] == e.policy and meta["split"] == e.split and meta["embodiment"] == e.embodiment
            assert meta["mqme_dataset_id"] == TINY_ID
            assert meta["rewards_sum"] == pytest.approx(e.ground_truth_return)


def test_minari_normalised_scores_run_from_random_to_the_scripted_expert(minari: Any, minari_env: Path) -> None:
    from mqme_bench.experts import reference_returns

    ds = minari.load_dataset(minari_dataset_id(TINY_ID, "longstick", "train"))
    random_return, expert_return = reference_returns("longstick")
    assert expert_return > random_return + 10  # the expert pushes all three in most episodes
    scores = minari.get_normalized_score(ds, np.array([random_return, expert_return]))
    np.testing.assert_allclose(scores, [0.0, 1.0])


def test_minari_recovers_the_registered_env(minari: Any, minari_env: Path) -> None:
    ds = minari.load_dataset(minari_dataset_id(TINY_ID, "gripper", "train"))
    env = ds.recover_environment()
    assert env.spec is not None and env.spec.id == "MQME-Sweep-Gripper-v0"
    obs, _ = env.reset(seed=0)
    assert obs in ds.observation_space
    env.close()


def test_minari_export_refuses_existing_ids_unless_overwrite(minari: Any, episodes: EpisodeSet, tmp_path: Path) -> None:
    export_minari(episodes[:1], out_dir=tmp_path)
    with pytest.raises(FileExistsError, match="overwrite=True"):
        export_minari(episodes[:1], out_dir=tmp_path)
    export_minari(episodes[:2], out_dir=tmp_path, overwrite=True)
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]  # no temporary root left
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("MINARI_DATASETS_PATH", str(tmp_path))
        assert minari.load_dataset(minari_dataset_id(TINY_ID, "longstick", "train")).total_episodes == 2


def test_minari_export_needs_one_dataset_id(minari: Any, episodes: EpisodeSet, tmp_path: Path) -> None:
    other = dataclasses.replace(episodes[0], dataset_id="mqme-other-v0")
    with pytest.raises(ValueError, match="pass dataset_id"):
        export_minari(EpisodeSet([episodes[0], other]), out_dir=tmp_path)
    with pytest.raises(ValueError, match="obs_type"):
        export_minari(episodes[:1], out_dir=tmp_path, env_kwargs={"obs_type": "pixels"})


def test_minari_export_without_minari_gives_the_install_hint(
    episodes: EpisodeSet, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setitem(sys.modules, "minari", None)  # makes `import minari` raise ImportError
    with pytest.raises(ImportError, match=re.escape('pip install "mqme-bench[minari]"')):
        export_minari(episodes[:1], out_dir=tmp_path)


def test_export_module_imports_neither_torch_nor_minari() -> None:
    code = "import sys, mqme_bench.data.export; print('torch' in sys.modules, 'minari' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.split() == ["False", "False"]


def test_minari_metadata_says_what_its_scores_are_over_and_where_the_code_is(minari: Any, minari_env: Path) -> None:
    from mqme_bench.data.export import SCORE_NOTE

    metadata = minari.load_dataset(minari_dataset_id(TINY_ID, "longstick", "train")).storage.metadata
    assert metadata["num_episodes_average_score"] == 50  # the episodes ref_min/max_score are means over
    assert metadata["code_permalink"] == mqme_bench.PROJECT_URL == "https://github.com/mqme-bench/mqme-bench"
    assert metadata["description"].endswith(f"Embodiment longstick, split train. {SCORE_NOTE}")
    assert "not the leaderboard's normalised score" in SCORE_NOTE


def test_minari_export_keeps_the_cards_description_when_env_kwargs_are_given(
    minari: Any, episodes: EpisodeSet, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from mqme_bench.data import get_card

    export_minari(episodes[:1], "mqme-sweep-v0", tmp_path, env_kwargs={}, reference_episodes=2)
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    metadata = minari.load_dataset("mqme-sweep/longstick/train-v0").storage.metadata
    assert metadata["description"].startswith(get_card("mqme-sweep-v0").description + " Embodiment longstick")
    assert metadata["num_episodes_average_score"] == 2
