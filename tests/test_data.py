"""Datasets: deterministic builds, balanced splits, integrity checks, offline loading."""

from __future__ import annotations

import errno
import hmac
import json
import multiprocessing
import os
import shutil
import socket
import stat
import threading
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from filelock import FileLock

import mqme_bench
from mqme_bench import cli
from mqme_bench.data import DatasetCard, DatasetError, frame_cache, get_card, load, verify
from mqme_bench.data import build as build_module
from mqme_bench.data import cards as cards_module
from mqme_bench.data.build import build, generate_embodiment, record_manifest
from mqme_bench.data.cards import SPLITS
from mqme_bench.data.dataset import FILES, GENERATION_FILE, manifest_of, sha256_file, write_split
from mqme_bench.data.splits import load_or_build
from mqme_bench.envs.render import SceneStyle

ROOT = Path(__file__).resolve().parent.parent
TINY = DatasetCard(
    id="tiny-sweep-v0",
    description="two embodiments, a handful of episodes: for tests",
    embodiments=("longstick", "gripper"),
    per_level={"train": {0: 2, 3: 2}, "test": {0: 1, 3: 1}},
    noise_levels=(0.0, 1.0),
    seed=123,
)


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[DatasetCard, object]:
    """The tiny dataset, built once, with its manifest recorded in its card."""
    root = tmp_path_factory.mktemp("data")
    folder = build(TINY, root=root, check=False, progress=False, workers=1)
    card = DatasetCard(**{**TINY.__dict__, "manifest": manifest_of(folder, TINY)})
    return card, root


def test_shipped_cards_describe_the_papers_splits():
    mixed = get_card("mqme-sweep-v0")
    assert mixed.per_level == {"train": {0: 50, 1: 50, 2: 50, 3: 50}, "test": {0: 100, 1: 100, 2: 100, 3: 100}}
    assert mixed.embodiments == tuple(mqme_bench.EMBODIMENTS)
    expert = get_card("mqme-sweep-expert-v0")
    assert expert.per_level == {"train": {3: 900}, "test": {3: 100}}


@pytest.mark.slow
def test_two_builds_give_the_same_manifest(tiny, tmp_path):
    card, _ = tiny
    again = build(TINY, root=tmp_path, check=False, progress=False, workers=2)  # workers do not change bytes
    assert manifest_of(again, TINY) == card.manifest


def test_each_split_is_balanced_across_final_blocks(tiny):
    card, root = tiny
    counts = load(card, split=None, root=root).counts()
    for emb in card.embodiments:
        for split, levels in card.per_level.items():
            for level, n in levels.items():
                assert counts[(emb, split, level)] == n


def test_no_two_episodes_are_identical(tiny):
    card, root = tiny
    episodes = load(card, split=None, root=root)
    assert len({e.states.tobytes() for e in episodes}) == len(episodes)


def test_an_episode_replays_bit_for_bit_from_its_seed_and_actions(tiny):
    card, root = tiny
    episode = load(card, split="train", embodiments=["gripper"], root=root)[0]
    env = gym.make(mqme_bench.get_embodiment("gripper").env_id)
    _, info = env.reset(seed=episode.seed)
    states = [info["world_state"]]
    for a in episode.actions:
        info = env.step(a)[4]
        states.append(info["world_state"])
    np.testing.assert_array_equal(np.array(states), episode.states)
    assert episode.final_blocks == info["blocks_in_goal"]


def test_frames_are_the_environments_frames(tiny, tmp_path):
    card, root = tiny
    episode = load(card, split="test", embodiments=["longstick"], root=root)[0]
    frames = episode.frames(112)
    assert frames.shape == (episode.length + 1, 112, 112, 3)
    np.testing.assert_array_equal(frames[-1], mqme_bench.render_states(episode.states[-1], "longstick")[0])
    cached = episode.frames(112, cache_dir=tmp_path)
    np.testing.assert_array_equal(cached, frames)
    np.testing.assert_array_equal(episode.frames(112, cache_dir=tmp_path), frames)  # read back from the cache


def test_a_flipped_byte_fails_loudly_naming_the_file(tiny, tmp_path):
    card, _root = tiny
    folder = build(TINY, root=tmp_path, check=False, progress=False)
    path = folder / "gripper" / "train" / "rewards.npy"
    data = bytearray(path.read_bytes())
    data[-1] ^= 0x01
    path.write_bytes(bytes(data))
    with pytest.raises(DatasetError, match=r"gripper/train/rewards\.npy"):
        load(card, root=tmp_path)
    with pytest.raises(DatasetError, match="rebuild"):
        verify(card, root=tmp_path)
    load(card, embodiments=["longstick"], root=tmp_path)  # untouched parts still load


def test_missing_data_names_the_path_and_the_build_command(tmp_path, tiny):
    card, _ = tiny
    with pytest.raises(DatasetError, match=f"{tmp_path}.*mqme-bench dataset build {card.id}"):
        load(card, root=tmp_path)


def test_data_root_comes_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("MQME_DATA_DIR", str(tmp_path))
    assert mqme_bench.data.data_root() == tmp_path


def test_unknown_dataset_split_or_embodiment_is_a_clear_error(tiny):
    card, root = tiny
    with pytest.raises(ValueError, match="known datasets"):
        get_card("mqme-sweep-v9")
    with pytest.raises(ValueError, match="split"):
        load(card, split="valid", root=root)
    with pytest.raises(ValueError, match="no embodiments"):
        load(card, embodiments=["mediumstick"], root=root)


def test_building_and_loading_touch_no_network(monkeypatch, tmp_path, tiny):
    card, root = tiny

    def refuse(*args, **kwargs):
        raise AssertionError("network access attempted")

    monkeypatch.setattr(socket, "socket", refuse)
    load(card, split=None, root=root)


def test_bad_cards_are_rejected():
    with pytest.raises(ValueError, match="name-v0"):
        DatasetCard(**{**TINY.__dict__, "id": "Tiny"})
    with pytest.raises(ValueError, match="embodiments"):
        DatasetCard(**{**TINY.__dict__, "embodiments": ("disk",)})
    with pytest.raises(ValueError, match="noise"):
        DatasetCard(**{**TINY.__dict__, "noise_levels": (1.5,)})


@pytest.mark.slow
def test_the_shipped_mixed_dataset_reproduces_its_manifest(tmp_path):
    # One embodiment of the real card, regenerated here: the same bytes as the recorded build.
    card = get_card("mqme-sweep-v0")
    for split, episodes in generate_embodiment(card, "gripper").items():
        write_split(tmp_path / "gripper" / split, episodes)
    for split in SPLITS:
        for name in FILES:
            assert sha256_file(tmp_path / "gripper" / split / name) == card.manifest[f"gripper/{split}/{name}"]


@pytest.mark.parametrize("dataset_id", ["mqme-sweep-v0", "mqme-sweep-expert-v0", "mqme-sweep-nearmiss-v0"])
def test_the_markdown_cards_in_datasets_match_the_shipped_cards(dataset_id):
    path = Path(__file__).parents[1] / "datasets" / f"{dataset_id}.md"
    assert path.read_text() == get_card(dataset_id).to_markdown(), (
        f"regenerate {path.name} with `mqme-bench dataset card`"
    )


NEAR = DatasetCard(
    id="tiny-nearmiss-v0",
    description="near misses of two embodiments: for tests",
    embodiments=("longstick", "mediumstick"),
    per_level={"train": {}, "test": {0: 1, 1: 1, 2: 1}},
    noise_levels=(0.0,),
    seed=30000000,
    generator="near_miss",
)


@pytest.mark.slow
def test_a_near_miss_set_holds_blocks_across_the_goals_edge_and_builds_the_same_twice(tmp_path, monkeypatch):
    from mqme_bench.data import build as build_module
    from mqme_bench.envs.geometry import blocks_across_goal_edge, blocks_in_goal

    monkeypatch.setattr(build_module, "CHUNK", 4)  # candidates per round: a few suffice here

    folder = build(NEAR, root=tmp_path, check=False, progress=False, workers=1)
    card = DatasetCard(**{**NEAR.__dict__, "manifest": manifest_of(folder, NEAR)})
    again = build(NEAR, root=tmp_path / "again", check=False, progress=False, workers=2)
    assert manifest_of(again, NEAR) == card.manifest
    test = load(card, split="test", root=tmp_path)
    assert sorted(e.final_blocks for e in test.where(["longstick"])) == [0, 1, 2]
    for e in test:
        shapes = ("square",) * 3
        assert blocks_in_goal(e.states, shapes).max() == e.final_blocks  # never more in than allowed
        assert blocks_across_goal_edge(e.states[-1], shapes)[0] >= 1
        assert e.policy.startswith("expert-held-short")
    assert len(load(card, split="train", root=tmp_path)) == 0


def test_the_shipped_near_miss_card_is_a_test_only_stress_set():
    card = get_card("mqme-sweep-nearmiss-v0")
    assert card.generator == "near_miss" and card.per_level["train"] == {}
    assert card.per_level["test"] == {0: 40, 1: 40, 2: 40}


@pytest.fixture
def shipped(tiny, tmp_path, monkeypatch) -> tuple[DatasetCard, Path]:
    """The tiny card as if shipped (a cards folder of its own) and ``$MQME_DATA_DIR`` at ``tmp_path/data``."""
    card, _ = tiny
    cards = tmp_path / "cards"
    cards.mkdir()
    (cards / f"{card.id}.json").write_text(card.to_json())
    monkeypatch.setattr(cards_module, "CARDS_DIR", cards)
    monkeypatch.setattr(build_module, "CARDS_DIR", cards)
    monkeypatch.setenv("MQME_DATA_DIR", str(tmp_path / "data"))
    return card, tmp_path / "data"


def _copy(tiny, root: Path) -> Path:
    """A copy of the tiny build under ``root``, to damage."""
    card, built = tiny
    return Path(shutil.copytree(built / card.id, root / card.id))


@pytest.mark.parametrize(
    "damage, named",
    [
        ("truncated", "gripper/test/states.npy: sha256"),
        ("flipped", "gripper/test/states.npy: sha256"),
        ("file deleted", "gripper/test/states.npy: missing"),
        ("embodiment deleted", "gripper/test/: missing"),
        ("emptied", "gripper/test/: missing"),
    ],
)
def test_building_over_a_damaged_folder_fails_naming_the_problem_and_the_force_rebuild(tiny, tmp_path, damage, named):
    card, _ = tiny
    folder = _copy(tiny, tmp_path)
    path = folder / "gripper" / "test" / "states.npy"
    if damage == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    elif damage == "flipped":
        data = bytearray(path.read_bytes())
        data[-1] ^= 0x01
        path.write_bytes(bytes(data))
    elif damage == "file deleted":
        path.unlink()
    elif damage == "embodiment deleted":
        shutil.rmtree(folder / "gripper")
    else:
        shutil.rmtree(folder)
        folder.mkdir()
    with pytest.raises(DatasetError) as raised:
        build(card, root=tmp_path, progress=False, workers=1)
    message = str(raised.value)
    assert str(folder) in message and named in message
    assert f"mqme-bench dataset build {card.id} --force" in message
    assert folder.is_dir()  # kept as it was, for the user to look at


def test_the_build_command_reuses_a_valid_folder_and_rebuilds_a_damaged_one_only_with_force(tiny, shipped, capsys):
    card, data = shipped
    folder = _copy(tiny, data)
    assert cli.main(["dataset", "build", card.id]) == 0
    assert f"{card.id} is built at {folder}" in capsys.readouterr().out
    (folder / "longstick" / "train" / "actions.npy").unlink()
    assert cli.main(["dataset", "build", card.id]) == 2
    err = capsys.readouterr().err
    assert "longstick/train/actions.npy: missing" in err and "--force" in err
    assert cli.main(["dataset", "build", card.id, "--force"]) == 0
    assert cli.main(["dataset", "verify", card.id]) == 0
    assert [p.name for p in data.iterdir() if p.suffix != ".lock"] == [card.id]  # no .partial or .old left


def test_a_build_holds_the_datasets_lock_and_keeps_what_an_earlier_build_finished(tiny, tmp_path, monkeypatch):
    card, built = tiny
    generated, outcome = [], {}
    real = build_module.generate_embodiment

    def spy(*args, **kwargs):
        generated.append(args[1])
        return real(*args, **kwargs)

    def run() -> None:
        try:
            outcome["folder"] = build(card, root=tmp_path, progress=False, workers=1)
        except Exception as err:  # reported below
            outcome["error"] = err

    monkeypatch.setattr(build_module, "generate_embodiment", spy)
    with FileLock(str(tmp_path / f"{card.id}.lock")):  # another build (or load_or_build) holds it
        thread = threading.Thread(target=run)
        thread.start()
        thread.join(timeout=1.0)
        assert thread.is_alive() and not generated and not (tmp_path / f"{card.id}.partial").exists()
        finished = Path(shutil.copytree(built / card.id, tmp_path / card.id))  # the other build finishes
        inode = finished.stat().st_ino
    thread.join(timeout=60)
    assert "error" not in outcome, outcome
    assert outcome["folder"] == finished and finished.stat().st_ino == inode and not generated
    verify(card, root=tmp_path)


def _build_in_child(dataset_id: str, root: Path, via_load_or_build: bool) -> None:
    if via_load_or_build:
        load_or_build(dataset_id, split=None, root=root, progress=False)
    else:
        build(dataset_id, root=root, progress=False, workers=1)


def test_concurrent_builds_both_succeed_and_leave_one_verified_dataset(shipped):
    card, data = shipped
    stale = data / f"{card.id}.partial" / "gripper" / "train"
    stale.mkdir(parents=True)
    (stale / "states.npy").write_bytes(b"left by a build that died")
    context = multiprocessing.get_context("fork")
    children = [context.Process(target=_build_in_child, args=(card.id, data, i == 1)) for i in range(2)]
    for child in children:
        child.start()
    for child in children:
        child.join(timeout=120)
    assert [child.exitcode for child in children] == [0, 0]
    verify(card, root=data)
    assert [p.name for p in data.iterdir() if p.suffix != ".lock"] == [card.id]


@pytest.mark.parametrize(
    "field, value",
    [
        ("seed", 124),
        ("noise_levels", (0.0, 0.5)),
        ("env_kwargs", {"layout": "demo"}),
        ("per_level", {"train": {0: 2, 3: 2}, "test": {0: 2}}),
        ("generator", "near_miss"),
        ("embodiments", ("longstick",)),
    ],
)
def test_a_card_edited_in_a_generating_field_no_longer_matches_the_data(tiny, field, value):
    card, root = tiny
    edited = DatasetCard(**{**card.__dict__, field: value})  # the same manifest
    with pytest.raises(DatasetError, match=f"(?s){GENERATION_FILE}: built with {field} .*--force"):
        load(edited, split="train", embodiments=["longstick"], root=root)
    with pytest.raises(DatasetError, match=f"built with {field} "):
        verify(edited, root=root)
    with pytest.raises(DatasetError, match=f"built with {field} "):
        build(edited, root=root, progress=False)


def test_the_build_records_the_generating_fields_outside_the_manifest(tiny):
    card, root = tiny
    recorded = json.loads((root / card.id / GENERATION_FILE).read_text())
    assert recorded == {
        "embodiments": ["longstick", "gripper"],
        "per_level": {"train": {"0": 2, "3": 2}, "test": {"0": 1, "3": 1}},
        "noise_levels": [0.0, 1.0],
        "seed": 123,
        "env_kwargs": {},
        "generator": "noisy_expert",
    }
    assert GENERATION_FILE not in card.manifest  # the shipped manifests and their bytes stay as they are


def test_a_dataset_built_before_generation_records_still_loads_and_records_the_cards_fields(tiny, tmp_path):
    card, _ = tiny
    folder = _copy(tiny, tmp_path)
    (folder / GENERATION_FILE).unlink()
    assert len(load(card, split=None, root=tmp_path)) == 12  # matched the manifest: the card is accepted
    assert json.loads((folder / GENERATION_FILE).read_text())["seed"] == card.seed
    with pytest.raises(DatasetError, match="built with seed 123, the card has 124"):
        verify(DatasetCard(**{**card.__dict__, "seed": 124}), root=tmp_path)


def test_record_manifest_writes_a_card_that_loads_its_build(shipped):
    card, data = shipped
    bare = DatasetCard(**{**card.__dict__, "manifest": {}})
    (cards_module.CARDS_DIR / f"{card.id}.json").write_text(bare.to_json())
    folder = build(card.id, root=data, check=False, progress=False, workers=1)
    record_manifest(card.id, folder)
    assert get_card(card.id).manifest == card.manifest
    verify(card.id, root=data)


def test_an_embodiment_asked_for_twice_or_unknown_is_refused(tiny):
    card, root = tiny
    for twice in (["gripper", "gripper"], ["gripper", "Gripper", "longstick"]):
        with pytest.raises(ValueError, match=r"\['gripper'\] are asked for more than once"):
            load(card, embodiments=twice, root=root)
    with pytest.raises(ValueError, match="unknown embodiment 'disk'"):
        load(card, embodiments=["disk"], root=root)


@pytest.fixture(autouse=True)
def frame_key(tmp_path_factory, monkeypatch) -> Path:
    """The frame cache's key file in a folder of this test's own (made afresh on first use)."""
    path = tmp_path_factory.mktemp("home") / "frame-cache.key"
    monkeypatch.setattr(frame_cache, "key_file", lambda: path)
    frame_cache._key.cache_clear()
    yield path
    frame_cache._key.cache_clear()


def cache_entry(episode, cache_dir: Path, size: int = 32) -> tuple[Path, Path, bytes]:
    """An episode's cached file, its record, and its content key."""
    path = frame_cache.entry_path(cache_dir, episode.dataset_id, episode.embodiment, episode.split,
                                  episode.episode_id, (size, size))  # fmt: skip
    key = frame_cache.content_key(episode.states, SceneStyle(embodiment=episode.embodiment), (size, size))
    return path, frame_cache.record_path(path), key


def test_a_tampered_or_misshapen_frame_cache_is_rendered_again_never_returned(tiny, tmp_path):
    card, root = tiny
    episode = load(card, split="test", embodiments=["longstick"], root=root)[0]
    frames = episode.frames(32, cache_dir=tmp_path)
    path, record, key = cache_entry(episode, tmp_path)
    assert sorted(json.loads(record.read_text())) == ["dtype", "hmac", "shape"]
    assert frame_cache.read(path, key, frames.shape) is not None

    def sha256_record() -> None:  # the old record: a sha256 anyone can recompute for an edited file
        np.save(path, np.zeros_like(frames))
        record.write_text(json.dumps({"sha256": sha256_file(path), "shape": list(frames.shape), "dtype": "uint8"}))

    def foreign_key_record() -> None:  # edited by someone without this user's key
        np.save(path, np.zeros_like(frames))
        mac = hmac.new(b"not the key", key + path.read_bytes(), "sha256").hexdigest()
        record.write_text(json.dumps({"hmac": mac, "shape": list(frames.shape), "dtype": "uint8"}))

    tampering = [
        lambda: np.save(path, np.zeros_like(frames)),  # all black
        lambda: path.write_bytes(path.read_bytes()[:-100]),  # truncated
        sha256_record,
        foreign_key_record,
        lambda: frame_cache.write(path, key, frames[:2]),  # a record that agrees: only the shape can tell
        lambda: frame_cache.write(path, key, frames.astype(np.float32)),  # ... or the dtype
        lambda: record.unlink(),  # no record
    ]
    for tamper in tampering:
        tamper()
        np.testing.assert_array_equal(episode.frames(32, cache_dir=tmp_path), frames)
        np.testing.assert_array_equal(np.load(path), frames)  # rewritten
        assert frame_cache.read(path, key, frames.shape) is not None
    assert sorted(p.name for p in path.parent.iterdir()) == [record.name, path.name]  # no temporary files left
    assert stat.S_IMODE(frame_key_path().stat().st_mode) == 0o600


def frame_key_path() -> Path:
    return frame_cache.key_file()


def test_a_cache_entry_copied_from_another_episode_is_a_miss(tiny, tmp_path):
    card, root = tiny
    first, second = load(card, split="train", embodiments=["gripper"], root=root)[:2]
    want = second.frames(32)
    first.frames(32, cache_dir=tmp_path)
    source, source_record, _ = cache_entry(first, tmp_path)
    target, target_record, _ = cache_entry(second, tmp_path)
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copy(source, target)
    shutil.copy(source_record, target_record)
    np.testing.assert_array_equal(second.frames(32, cache_dir=tmp_path), want)


@pytest.mark.parametrize("which", ["frames", "record"])
@pytest.mark.parametrize("what", ["fifo", "link to /dev/zero", "link to a copy"])
def test_a_cache_file_that_is_not_a_regular_file_neither_hangs_nor_is_read(tiny, tmp_path, which, what):
    card, root = tiny
    episode = load(card, split="test", embodiments=["longstick"], root=root)[0]
    want = episode.frames(32, cache_dir=tmp_path)
    path, record, _ = cache_entry(episode, tmp_path)
    victim = path if which == "frames" else record
    copy = Path(shutil.copy(victim, tmp_path / "copy"))
    victim.unlink()
    if what == "fifo":
        os.mkfifo(victim)
    else:  # a link is never followed, to a device or even to the right bytes (nor written through)
        victim.symlink_to("/dev/zero" if what == "link to /dev/zero" else copy)
    got = {}
    reader = threading.Thread(target=lambda: got.setdefault("frames", episode.frames(32, cache_dir=tmp_path)))
    reader.daemon = True
    reader.start()
    reader.join(timeout=20)
    assert not reader.is_alive(), "reading the cache hung"
    np.testing.assert_array_equal(got["frames"], want)
    assert victim.is_file() and not victim.is_symlink()  # replaced by a regular file
    assert copy.read_bytes() == victim.read_bytes()


def test_temporary_files_a_killed_writer_left_are_removed_by_the_next_write(tiny, tmp_path):
    card, root = tiny
    episode = load(card, split="test", embodiments=["longstick"], root=root)[0]
    path, record, _ = cache_entry(episode, tmp_path)
    path.parent.mkdir(parents=True)
    stale = [path.with_name(path.name + ".tmp4242.0badf00d"), record.with_name(record.name + ".tmp4242.0badf00d")]
    live = path.with_name(path.name + ".tmp99.12345678")  # another writer's, seconds old: kept
    for tmp in [*stale, live]:
        tmp.write_bytes(b"partial")
    for tmp in stale:
        os.utime(tmp, (time.time() - 3600, time.time() - 3600))
    episode.frames(32, cache_dir=tmp_path)
    assert sorted(p.name for p in path.parent.iterdir()) == sorted([path.name, record.name, live.name])


@pytest.fixture
def read_only(monkeypatch):
    """Makes a folder read-only: ``chmod 555`` and, since that does not stop root, refusing as the kernel would to
    create anything inside it through ``os.open`` and ``os.mkdir``."""
    folders: list[Path] = []

    def inside(path) -> bool:
        path = Path(os.path.abspath(os.fsdecode(path)))
        return any(folder in path.parents for folder in folders)

    def refuse(path) -> None:
        raise PermissionError(errno.EACCES, os.strerror(errno.EACCES), os.fsdecode(path))

    real_open, real_mkdir = os.open, os.mkdir

    def fake_open(path, flags, *args, **kwargs):
        if not kwargs.get("dir_fd") and flags & (os.O_WRONLY | os.O_RDWR | os.O_CREAT) and inside(path):
            refuse(path)
        return real_open(path, flags, *args, **kwargs)

    def fake_mkdir(path, *args, **kwargs):
        if not kwargs.get("dir_fd") and inside(path):
            refuse(path)
        return real_mkdir(path, *args, **kwargs)

    def make(folder: Path) -> Path:
        folder.mkdir(parents=True, exist_ok=True)
        folder.chmod(0o555)
        folders.append(folder.absolute())
        if os.geteuid() == 0:
            monkeypatch.setattr(os, "open", fake_open)
            monkeypatch.setattr(os, "mkdir", fake_mkdir)
        return folder

    yield make
    for folder in folders:
        folder.chmod(0o755)


@pytest.mark.parametrize("command", [["build", "--force"], ["info"]])
def test_a_read_only_data_root_is_a_one_line_error_naming_it(tiny, shipped, read_only, capsys, command):
    card, data = shipped
    if command[0] == "build":
        _copy(tiny, data)
    read_only(data)
    assert cli.main(["dataset", command[0], card.id, *command[1:]]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error: ") and "\n" not in err
    assert str(data) in err and "$MQME_DATA_DIR" in err


def test_a_load_parses_the_bytes_it_hashed_even_if_a_file_is_swapped_in_between(tiny, tmp_path, monkeypatch):
    card, _ = tiny
    folder = _copy(tiny, tmp_path)
    path = folder / "longstick" / "train" / "rewards.npy"
    real_load, swapped = np.load, []

    def swap_then_load(*args, **kwargs):  # another process replaces a file once every hash has been taken
        if not swapped:
            tampered = tmp_path / "tampered.npy"
            np.save(tampered, np.ones_like(real_load(path)))
            os.replace(tampered, path)
            swapped.append(path)
        return real_load(*args, **kwargs)

    monkeypatch.setattr(np, "load", swap_then_load)
    episodes = load(card, split="train", embodiments="longstick", root=tmp_path)
    assert swapped and not any(np.all(e.rewards == 1) for e in episodes)  # the verified bytes, not the swapped ones
    monkeypatch.setattr(np, "load", real_load)
    with pytest.raises(DatasetError, match=r"longstick/train/rewards\.npy: sha256"):
        load(card, split="train", embodiments="longstick", root=tmp_path)


@pytest.mark.slow
def test_loads_during_a_force_rebuild_get_the_old_or_the_new_dataset_whole(tiny, tmp_path, monkeypatch):
    card, _ = tiny
    _copy(tiny, tmp_path)
    real_rename = Path.rename

    def slow_rename(self, target):  # widen the moment between moving the old build aside and the new one in
        out = real_rename(self, target)
        if str(target).endswith(".old"):
            time.sleep(0.5)
        return out

    monkeypatch.setattr(Path, "rename", slow_rename)
    done, loads, errors = threading.Event(), [], []

    def reader() -> None:
        while not done.is_set():
            try:
                loads.append(len(load(card, split=None, root=tmp_path)))
            except Exception as err:  # any failure is the bug
                errors.append(err)

    thread = threading.Thread(target=reader)  # one: CPython 3.11's ast (numpy's header parser) is not thread-safe
    thread.start()
    try:
        build(card, root=tmp_path, force=True, progress=False, workers=1)
    finally:
        done.set()
        thread.join(timeout=60)
    assert not errors, errors[:2]
    assert loads and set(loads) == {12}
    verify(card, root=tmp_path)


def test_a_data_file_that_is_a_fifo_is_refused_without_hanging(tiny, tmp_path):
    card, _ = tiny
    folder = _copy(tiny, tmp_path)
    path = folder / "gripper" / "test" / "states.npy"
    path.unlink()
    os.mkfifo(path)
    with pytest.raises(DatasetError, match=r"gripper/test/states\.npy: unreadable \(.* not a regular file\)"):
        load(card, split="test", embodiments=["gripper"], root=tmp_path)


def test_no_embodiments_is_an_error_and_a_bare_name_is_one_embodiment(tiny):
    card, root = tiny
    with pytest.raises(ValueError, match=r"no embodiments asked for; name some of \['longstick', 'gripper'\]"):
        load(card, embodiments=[], root=root)
    one = load(card, embodiments="gripper", root=root)
    assert one.embodiments == ("gripper",) and len(one) == len(load(card, embodiments=["gripper"], root=root))
    both = load(card, split=None, root=root)
    assert list(both.where(embodiments="gripper")) == list(both.where(embodiments=["gripper"])) != []


def test_a_dataset_id_with_thousands_of_version_digits_is_a_clear_error_naming_it(tmp_path):
    from mqme_bench.data.export import minari_dataset_id
    from mqme_bench.results import ResultsError, read_result

    huge = "a-v" + "9" * 5000
    with pytest.raises(ValueError, match=r"dataset id 'a-v9999.*\.\.\. \(5003 characters\) must look like 'name-v0'"):
        DatasetCard(**{**TINY.__dict__, "id": huge})
    with pytest.raises(ValueError, match=r"unknown dataset 'a-v9999.*\(5003 characters\); known datasets"):
        get_card(huge)
    with pytest.raises(ValueError, match="must look like 'name-v0'"):
        minari_dataset_id(huge, "gripper", "train")
    with pytest.raises(ValueError, match="unknown dataset"):
        get_card("a" * 300 + "-v0")  # too long a name for a card's file: refused before any file is looked up
    result = ROOT / "leaderboard" / "submissions" / "goal_classifier__mediumstick__quick" / "seed0" / "result.json"
    data = json.loads(result.read_text())
    data["datasets"][0]["id"] = huge
    bad = tmp_path / "result.json"
    bad.write_text(json.dumps(data))
    with pytest.raises(ResultsError, match=r"(?s)result\.json.*datasets\[0\]\.id"):
        read_result(bad)
