"""The evaluation protocol: configs, seeds, the post-step frame reward, tiny end-to-end runs, resume after a crash."""

from __future__ import annotations

import shutil
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import pytest
import torch
from conftest import TINY_PROTOCOL

from mqme_bench import protocol
from mqme_bench.data.dataset import Episode
from mqme_bench.envs.render import get_renderer
from mqme_bench.metrics import reward_metrics
from mqme_bench.protocol import PAPER, ProtocolConfig, config_for
from mqme_bench.results import DatasetUsed, LabelsUsed, RewardInfo, read_result

TINY = replace(TINY_PROTOCOL, total_steps=200)  # three evaluations: 0, 100, 200
SIZE = 16


@pytest.fixture(autouse=True, scope="module")
def one_torch_thread():
    """Tiny networks run fastest on one thread, and a second one stalls on a busy CPU."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


class Crash(RuntimeError):
    """Stands in for a kill."""


def crash_at(step: int):
    def on_step(n: int) -> None:
        if n >= step:
            raise Crash(f"killed at step {n}")

    return on_step


def brightness(frames: np.ndarray) -> np.ndarray:
    """A toy learned reward: mean pixel value of each frame, (N, H, W, 3) uint8 -> (N,)."""
    return frames.reshape(len(frames), -1).mean(axis=1) / 255.0


def test_the_paper_config_is_xirls_sac():
    assert (PAPER.learning_starts, PAPER.buffer_size, PAPER.batch_size) == (5_000, 1_000_000, 1024)
    assert PAPER.hidden_sizes == (1024, 1024) and PAPER.learning_rate == 1e-4 and PAPER.init_temperature == 0.1
    assert (PAPER.tau, PAPER.target_update_interval, PAPER.gamma, PAPER.frame_stack) == (0.005, 2, 0.99, 3)
    assert (PAPER.eval_every, PAPER.eval_episodes) == (5_000, 50)
    steps = {e: config_for("paper", e).total_steps for e in ("mediumstick", "longstick", "shortstick", "gripper")}
    assert steps == {"mediumstick": 250_000, "longstick": 75_000, "shortstick": 500_000, "gripper": 500_000}


def test_the_quick_config_is_the_cpu_sized_sac_of_the_leaderboard():
    quick = protocol.QUICK
    assert (quick.total_steps, quick.learning_starts, quick.buffer_size, quick.batch_size) == (50_000, 2000, 10**6, 256)
    assert quick.hidden_sizes == (256, 256) and quick.learning_rate == 3e-4 and quick.init_temperature == 0.1
    assert (quick.tau, quick.target_update_interval, quick.gamma, quick.frame_stack) == (0.005, 2, 0.99, 3)
    assert (quick.n_envs, quick.gradient_steps, quick.eval_every, quick.eval_episodes) == (1, 1, 5_000, 50)
    assert quick.checkpoint_every == 10_000


def test_the_smoke_config_is_quick_cut_to_a_plumbing_check_on_every_embodiment():
    smoke = protocol.SMOKE
    changed = {f.name for f in fields(ProtocolConfig) if getattr(smoke, f.name) != getattr(protocol.QUICK, f.name)}
    assert changed == {"name", "total_steps", "learning_starts", "buffer_size", "batch_size", "hidden_sizes",
                       "eval_every", "eval_episodes", "checkpoint_every"}  # fmt: skip
    assert (smoke.total_steps, smoke.eval_every, smoke.eval_episodes, smoke.hidden_sizes) == (100, 50, 2, (16, 16))
    for embodiment in ("gripper", "shortstick", "mediumstick", "longstick"):
        assert config_for("smoke", embodiment) is smoke
        assert protocol.named_config(replace(smoke, name="x"), "smoke", embodiment).name == "smoke"
        # run() takes checkpoints at episode boundaries: every embodiment's episode divides checkpoint_every
        assert smoke.checkpoint_every % protocol.make_env(embodiment).spec.max_episode_steps == 0
    assert config_for("smoke", total_steps=200).name == "smoke-custom"


def test_overriding_a_config_renames_it():
    assert config_for("quick", total_steps=None) is protocol.QUICK
    custom = config_for("quick", total_steps=5000, eval_every=500, checkpoint_every=500)
    assert custom.name == "quick-custom" and custom.total_steps == 5000
    with pytest.raises(ValueError, match=r"unknown config field\(s\) \['steps'\]"):
        config_for("quick", steps=10)
    with pytest.raises(ValueError, match="unknown config 'fast'"):
        config_for("fast")


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"total_steps": 0}, "total_steps must be an int >= 1"),
        ({"learning_starts": -1}, "learning_starts must be an int >= 0"),
        ({"hidden_sizes": ()}, "hidden_sizes must be a non-empty tuple"),
        ({"gamma": 1.5}, r"gamma must lie in \(0, 1\]"),
        ({"total_steps": 250}, r"total_steps \(250\) must be a multiple of eval_every \(100\)"),
        ({"checkpoint_every": 150}, "checkpoint_every .* must be a multiple of eval_every"),
        ({"n_envs": 3}, r"eval_every \(100\) must be a multiple of n_envs \(3\)"),
        ({"learning_starts": 200}, r"learning_starts \(200\) must be below total_steps \(200\): SAC would never"),
        ({"batch_size": 300}, r"batch_size \(300\) exceeds total_steps \(200\): the replay buffer never holds"),
        ({"batch_size": 300, "buffer_size": 100}, r"batch_size \(300\) exceeds buffer_size \(100\)"),
        ({"name": "my config"}, "config name 'my config'"),
    ],
)
def test_bad_configs_are_rejected_by_name(changes, message):
    with pytest.raises(ValueError, match=message):
        replace(TINY, **changes)


def test_a_refusal_names_the_flags_to_change_and_where_the_other_value_came_from():
    with pytest.raises(ValueError) as info:
        replace(protocol.QUICK, eval_every=6250)  # 50,000 steps divide; the preset's checkpoint_every does not
    assert str(info.value) == (
        "checkpoint_every (10000) must be a multiple of eval_every (6250); change --protocol.checkpoint-every "
        "or --protocol.eval-every (a value not given is the 'quick' preset's)"
    )


def test_a_config_survives_its_dict_form():
    assert ProtocolConfig.from_dict(TINY.to_dict()) == TINY
    with pytest.raises(ValueError, match=r"missing \['tau'\]"):
        ProtocolConfig.from_dict({k: v for k, v in TINY.to_dict().items() if k != "tau"})


def test_training_layouts_never_share_a_seed_with_evaluation_layouts():
    last = protocol.training_seed(protocol.MAX_SEED - 1, 3, protocol.SEED_BLOCK // 4 - 1, 4)
    assert last < protocol.EVAL_SEED_BASE
    assert protocol.training_seed(1, 0, 0, 4) == protocol.training_seed(0, 3, protocol.SEED_BLOCK // 4 - 1, 4) + 1


def test_evaluation_is_deterministic_and_the_random_policy_scores_near_zero():
    a = protocol.random_policy_reference("longstick", episodes=3, seed=0)
    assert a == protocol.random_policy_reference("longstick", episodes=3, seed=0)
    assert a.step == 0 and 0.0 <= a.eval_score <= 1 / 3


def test_the_learned_reward_is_the_reward_of_each_post_step_frame_batched_across_envs():
    config = replace(TINY, n_envs=2, gradient_steps=2)
    calls = []

    def reward(frames):
        calls.append(frames.shape)
        return brightness(frames)

    venv = protocol.make_training_env("longstick", config, seed=0, reward=reward, frame_size=SIZE)
    rng = np.random.default_rng(0)
    venv.reset()
    calls.clear()
    styles = venv.get_attr("style")
    for _ in range(60):  # crosses the 50-step episode boundary: the reward must use the pre-reset state
        _, rewards, _, infos = venv.step(rng.uniform(-1, 1, (2, 2)).astype(np.float32))
        frames = np.stack([get_renderer(s, SIZE).render(i["world_state"]) for s, i in zip(styles, infos)])
        np.testing.assert_allclose(rewards, brightness(frames), rtol=1e-6)
    assert calls == [(2, SIZE, SIZE, 3)] * 60
    venv.close()


def test_training_episodes_follow_the_seed_schedule():
    config = replace(TINY, n_envs=2, gradient_steps=2)
    venv = protocol.make_training_env("longstick", config, seed=5)
    first = venv.reset()
    for _ in range(50):
        obs, *_ = venv.step(np.zeros((2, 2), np.float32))
    assert venv.get_attr("next_episode") == [2, 2]
    env = protocol.make_env("longstick")
    for i in range(2):
        np.testing.assert_array_equal(first[i], env.reset(seed=protocol.training_seed(5, i, 0, 2))[0])
        np.testing.assert_array_equal(obs[i], env.reset(seed=protocol.training_seed(5, i, 1, 2))[0])
    venv.close()


def _run(out: Path, reward=None, **kwargs):
    kwargs.setdefault("config", TINY)
    return protocol.run("test", reward, out_dir=out, embodiment="longstick", device="cpu", progress=False, **kwargs)


def test_a_tiny_ground_truth_run_writes_a_valid_result_and_tensorboard_logs(tmp_path):
    result = _run(tmp_path)
    on_disk = read_result(tmp_path / "result.json")
    assert on_disk == result
    assert result.status == "finished" and result.reward == RewardInfo("ground_truth") and result.stage == "rl"
    assert [p.step for p in result.curve] == [0, 100, 200]
    assert ProtocolConfig.from_dict(result.config) == TINY
    assert result.embodiment == "longstick" and result.resumed_at == ()
    assert (tmp_path / "model.zip").is_file() and not (tmp_path / "checkpoints").exists()
    accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    events = accumulator.EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"charts/eval_score", "charts/eval_return", "charts/episodic_return", "charts/SPS"} <= tags
    assert {"losses/actor_loss", "losses/qf_loss", "losses/alpha", "losses/alpha_loss"} <= tags


def test_a_finished_result_is_not_overwritten_by_a_second_run(tmp_path):
    _run(tmp_path, config=replace(TINY, total_steps=100))
    with pytest.raises(FileExistsError, match="finished result"):
        _run(tmp_path)


def test_outputs_replace_links_instead_of_writing_through_them(tmp_path):
    target = tmp_path / "precious.zip"
    target.write_bytes(b"not to be overwritten")
    out = tmp_path / "run"
    out.mkdir()
    (out / "model.zip").symlink_to(target)
    (out / "result.json").symlink_to(tmp_path / "elsewhere.json")
    _run(out, config=replace(TINY, total_steps=100))
    assert target.read_bytes() == b"not to be overwritten" and not (tmp_path / "elsewhere.json").exists()
    assert not (out / "model.zip").is_symlink() and not (out / "result.json").is_symlink()


def test_a_run_removes_the_temporary_files_interrupted_writes_left(tmp_path, capsys):
    stale = [tmp_path / ".result.json.k3j2.tmp", tmp_path / ".model.77.tmp.zip", tmp_path / "videos" / ".e.tmp.mp4"]
    for path in stale:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(b"half")
    (tmp_path / "checkpoints" / "step-0000000100.tmp").mkdir(parents=True)
    _run(tmp_path, config=replace(TINY, total_steps=100))
    assert not any(p.exists() for p in stale) and not (tmp_path / "checkpoints").exists()
    assert "removed 4 temporary file(s)" in capsys.readouterr().err
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []  # the lock is gone too


@pytest.mark.slow
def test_a_killed_run_resumes_from_its_checkpoint_and_matches_an_uninterrupted_run(tmp_path):
    whole = _run(tmp_path / "whole")
    with pytest.raises(Crash):
        _run(tmp_path / "killed", on_step=crash_at(150))
    partial = read_result(tmp_path / "killed" / "result.json")
    assert partial.status == "running" and [p.step for p in partial.curve] == [0, 100]
    assert sorted(p.name for p in (tmp_path / "killed" / "checkpoints").iterdir()) == ["step-0000000100"]
    resumed = _run(tmp_path / "killed")
    assert resumed.resumed_at == (100,)
    assert resumed.curve == whole.curve  # same evaluations, to the last bit


@pytest.fixture(scope="module")
def crashed(tmp_path_factory) -> Path:
    """The folder of a TINY run killed at step 150, after its checkpoint at step 100."""
    out = tmp_path_factory.mktemp("crashed")
    with pytest.raises(Crash):
        _run(out, on_step=crash_at(150))
    return out


@pytest.mark.parametrize("damaged", ["state.json", "tensors.pt", "replay.npz"])
def test_an_unreadable_checkpoint_is_set_aside_and_the_run_restarts_cleanly(tmp_path, crashed, damaged):
    shutil.copytree(crashed, tmp_path, dirs_exist_ok=True)
    (tmp_path / "checkpoints" / "step-0000000100" / damaged).write_bytes(b"garbage")
    with pytest.warns(UserWarning, match="setting aside the unreadable checkpoint"):
        result = _run(tmp_path)
    assert result.resumed_at == () and [p.step for p in result.curve] == [0, 100, 200]
    assert (tmp_path / "checkpoints" / "step-0000000100.unreadable" / damaged).read_bytes() == b"garbage"


def test_checkpoints_hold_no_pickles_and_a_planted_one_is_never_loaded(tmp_path, crashed):
    import pickle

    shutil.copytree(crashed, tmp_path, dirs_exist_ok=True)
    step = tmp_path / "checkpoints" / "step-0000000100"
    assert sorted(p.name for p in step.iterdir()) == ["replay.npz", "state.json", "tensors.pt"]

    class Boom:
        def __reduce__(self):
            return (open, (str(tmp_path / "pwned"), "w"))

    (step / "state.pkl").write_bytes(pickle.dumps(Boom()))
    (step / "replay.pkl").write_bytes(pickle.dumps(Boom()))
    result = _run(tmp_path)
    assert result.resumed_at == (100,) and not (tmp_path / "pwned").exists()


def test_a_disk_error_stops_the_run_and_touches_nothing(tmp_path, crashed, monkeypatch):
    import errno
    from pathlib import Path as _Path

    shutil.copytree(crashed, tmp_path, dirs_exist_ok=True)
    before = sorted(p.name for p in (tmp_path / "checkpoints").iterdir())
    real = _Path.read_text

    def failing(self, *args, **kwargs):
        if self.name == "state.json":
            raise OSError(errno.EIO, "Input/output error")
        return real(self, *args, **kwargs)

    monkeypatch.setattr(_Path, "read_text", failing)
    with pytest.raises(protocol.CheckpointError, match="Input/output error; nothing was changed"):
        _run(tmp_path)
    assert sorted(p.name for p in (tmp_path / "checkpoints").iterdir()) == before


def test_a_checkpoint_of_another_config_is_refused(tmp_path, crashed):
    shutil.copytree(crashed, tmp_path, dirs_exist_ok=True)
    with pytest.raises(ValueError, match="checkpoint of a different run"):
        _run(tmp_path, config=replace(TINY, learning_rate=5e-4))


def toy_test_demos(n: int) -> list[Episode]:
    """``n`` LongStick episodes driving up with a little random steering, as test demos of a toy dataset."""
    rng = np.random.default_rng(0)
    env = protocol.make_env("longstick").unwrapped
    episodes = []
    for k in range(n):
        _, info = env.reset(seed=k)
        states, rewards = [info["world_state"]], []
        for _ in range(50):
            _, r, _, _, info = env.step(np.array([1.0, rng.uniform(-0.2, 0.2)], np.float32))
            states.append(info["world_state"])
            rewards.append(r)
        episodes.append(
            Episode(
                dataset_id="toy-v0",
                embodiment="longstick",
                split="test",
                episode_id=k,
                states=np.array(states),
                actions=np.zeros((50, 2), np.float32),
                rewards=np.array(rewards),
                final_blocks=info["blocks_in_goal"],
                noise=0.0,
                seed=k,
                policy="forward",
            )
        )
    return episodes


PROVENANCE = {
    "reward_info": RewardInfo("learned", SIZE),
    "datasets": [DatasetUsed("toy-v0", "train")],
    "labels": [LabelsUsed("preferences", 10, {"labeler": "toy"})],
}


def test_a_learned_reward_run_records_its_reward_metrics_and_provenance(tmp_path):
    episodes = toy_test_demos(3)
    config = replace(TINY, n_envs=2, gradient_steps=2)
    provenance = PROVENANCE
    with pytest.raises(ValueError, match="must all be of the held-out embodiment"):
        _run(tmp_path, brightness, config=config, test_demos=[replace(e, embodiment="gripper") for e in episodes],
             **provenance)  # fmt: skip
    result = _run(tmp_path, brightness, config=config, test_demos=episodes, **provenance)
    assert result.reward == RewardInfo("learned", SIZE)
    assert result.dataset("train") == "toy-v0" and result.dataset("test_demos") == "toy-v0"
    assert result.reward_metrics is not None and result.reward_metrics.n_episodes == 3
    assert result.reward_metrics.frame_size == SIZE
    assert read_result(tmp_path / "result.json") == result


def test_metrics_already_computed_are_recorded_instead_of_scoring_the_reward_again(tmp_path, monkeypatch):
    episodes = toy_test_demos(2)
    scored = reward_metrics(brightness, episodes, size=SIZE)
    with pytest.raises(ValueError, match="reward_metrics scored 2 episodes at 16 px, not these 3 test demos"):
        _run(tmp_path, brightness, test_demos=toy_test_demos(3), reward_metrics=scored, **PROVENANCE)
    monkeypatch.setattr("mqme_bench.protocol.runs.score_reward", None)  # scoring again would fail
    result = _run(tmp_path, brightness, test_demos=episodes, reward_metrics=scored, **PROVENANCE)
    assert result.reward_metrics == scored and result.dataset("test_demos") == "toy-v0"


def test_a_learned_reward_cannot_run_without_provenance_or_a_frame_size(tmp_path):
    train = [DatasetUsed("toy-v0", "train")]
    labels = [LabelsUsed("preferences", 10, {})]
    with pytest.raises(ValueError, match="no frame_size attribute"):
        _run(tmp_path, brightness, datasets=train, labels=labels)
    with pytest.raises(ValueError, match="what it was learned from"):
        _run(tmp_path, brightness, reward_info=RewardInfo("learned", SIZE), labels=labels)
    with pytest.raises(ValueError, match="the labels it consumed"):
        _run(tmp_path, brightness, reward_info=RewardInfo("learned", SIZE), datasets=train)
    assert not tmp_path.joinpath("result.json").exists()


def test_run_checks_its_arguments_before_training(tmp_path):
    with pytest.raises(ValueError, match=r"multiple of n_envs x the longstick episode length \(100\)"):
        _run(tmp_path, config=replace(TINY, n_envs=2, gradient_steps=2, eval_every=50, checkpoint_every=50))
    with pytest.raises(ValueError, match=r"seed must be an int in \[0, 1000\)"):
        _run(tmp_path, seed=1000)
    with pytest.raises(ValueError, match="the ground-truth reward takes no"):
        _run(tmp_path, test_demos=[])
    assert not tmp_path.joinpath("result.json").exists()


@pytest.mark.slow
def test_capture_video_writes_one_evaluation_rollout_per_evaluation(tmp_path):
    import imageio.v3 as iio

    _run(tmp_path, capture_video=True)
    videos = sorted((tmp_path / "videos").glob("*.mp4"))
    assert [v.name for v in videos] == ["eval_step00000000.mp4", "eval_step00000100.mp4", "eval_step00000200.mp4"]
    assert len(iio.imread(videos[-1])) == 51  # reset frame + 50 LongStick steps


def test_tensorboard_holds_cleanrls_scalars_and_the_hyperparameters(tmp_path):
    _run(tmp_path)
    accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    events = accumulator.EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    tags = set(events.Tags()["scalars"])
    assert {"charts/episodic_length", "losses/qf1_values", "losses/qf2_values"} <= tags
    assert {"losses/qf1_loss", "losses/qf2_loss", "losses/qf_loss"} <= tags and "losses/critic_loss" not in tags
    assert [e.value for e in events.Scalars("charts/episodic_length")] == [50.0] * 4  # LongStick episodes
    assert "hyperparameters/text_summary" in events.Tags()["tensors"]
    qf1, qf2, qf = ([e.value for e in events.Scalars(f"losses/{k}")] for k in ("qf1_loss", "qf2_loss", "qf_loss"))
    np.testing.assert_allclose(qf, 0.5 * (np.array(qf1) + qf2), rtol=1e-5)  # SB3's critic loss, their mean
    assert qf1 != qf2


@pytest.mark.slow
def test_tracking_mirrors_the_run_to_weights_and_biases_offline_with_its_code_and_videos(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    monkeypatch.setenv("WANDB_SILENT", "true")
    # The code W&B saves is the program that started the process: a method file when run from the command
    # line; under pytest-xdist a worker has none, so name this file as the program.
    monkeypatch.setenv("WANDB_PROGRAM", __file__)
    tracking = protocol.Tracking(project="test")
    result = _run(tmp_path, config=replace(TINY, total_steps=100), tracking=tracking, capture_video=True)
    runs = list((tmp_path / "wandb").glob("offline-run-*"))
    assert len(runs) == 1 and list(runs[0].glob("*.wandb"))
    assert result.status == "finished"
    assert len(list(runs[0].glob("files/media/videos/videos/eval_*.mp4"))) == 2  # the evaluations at 0 and 100
    assert [p for p in runs[0].glob("files/code/**/*") if p.is_file()]  # the running script (save_code)


def test_a_run_draws_no_progress_bar_into_a_log_unless_asked(tmp_path, capsys, monkeypatch):
    def run(out: Path) -> str:
        protocol.run("test", None, config=replace(TINY, total_steps=100), out_dir=out, embodiment="longstick",
                     device="cpu")  # fmt: skip
        return capsys.readouterr().err

    assert "test longstick seed 0" not in run(tmp_path / "log")  # stderr is not a terminal here
    monkeypatch.setenv("MQME_PROGRESS", "1")
    assert "test longstick seed 0" in run(tmp_path / "asked")


def test_a_second_run_in_the_same_folder_fails_at_once_naming_the_first(tmp_path):
    import os

    with protocol.run_lock(tmp_path):
        with pytest.raises(RuntimeError, match=f"is in use by process {os.getpid()}"):
            _run(tmp_path)
    assert not (tmp_path / "result.json").exists()
    _run(tmp_path, config=replace(TINY, total_steps=100))  # free again once the holder is done


@pytest.mark.slow
def test_tensorboard_holds_each_evaluation_once_after_kills_and_resumes(tmp_path):
    import time

    accumulator = pytest.importorskip("tensorboard.backend.event_processing.event_accumulator")
    # TensorBoard orders a folder's event files by name, which starts with the writer's start
    # time in seconds: segments a second apart, as restarted processes are.
    with pytest.raises(Crash):
        _run(tmp_path, on_step=crash_at(150))
    time.sleep(1.1)
    with pytest.raises(Crash):
        _run(tmp_path, on_step=crash_at(180))  # killed again after resuming at 100
    time.sleep(1.1)
    result = _run(tmp_path)
    events = accumulator.EventAccumulator(str(tmp_path / "tb"))
    events.Reload()
    steps = [e.step for e in events.Scalars("charts/eval_score")]
    assert steps == [p.step for p in result.curve] == [0, 100, 200]
    episodes = [e.step for e in events.Scalars("charts/episodic_return")]
    assert episodes == sorted(set(episodes))  # no training episode logged twice
