"""THE evaluation protocol: SAC on the held-out embodiment with a method's reward, scored by the ground truth.

Every method is scored by the same run; only the reward differs. ``run`` trains
stable-baselines3 SAC on the held-out embodiment (MediumStick by default) from state
observations, the last ``frame_stack`` (3) state vectors stacked, as XIRL did. The reward is
either the environment's ground truth (``reward=None``) or a method's batched callable
``frames (N, H, W, 3) uint8 -> rewards (N,)`` applied to the rendered frame of each *post-step*
state ``r(s_{t+1})``: after every vector step the post-step world states of all sub-envs are
rendered and rewarded in one call. The policy is evaluated with
the ground-truth reward at step 0 and every ``eval_every`` steps on ``eval_episodes``
deterministic episodes (the mean action), whose layouts come from ``reset(seed=EVAL_SEED_BASE + j)``.

Seeds: training episode ``k`` of sub-env ``i`` resets with ``training_seed(seed, i, k, n_envs)``
``= seed * SEED_BLOCK + k * n_envs + i``, below ``EVAL_SEED_BASE`` for every allowed run seed
(``0 <= seed < MAX_SEED``), so training and evaluation layouts never share a seed. SB3 itself
draws replay minibatches from NumPy's global generator and policy noise from torch's; it seeds
them from the run seed (SB3's ``seed=``) and checkpoints save and restore their states.

Output, in ``out_dir``: ``result.json`` (``mqme_bench.results``; a running version is written at
each checkpoint), ``model.zip`` (the final policy), ``tb/`` (TensorBoard: ``charts/eval_score``,
``charts/eval_return``, ``charts/episodic_return`` (the reward being optimised),
``charts/episodic_length``, ``charts/episodic_final_blocks``, ``charts/SPS``,
``losses/actor_loss``, ``losses/qf1_loss``, ``losses/qf2_loss``, ``losses/qf_loss`` (SB3's
critic loss, their mean: CleanRL's is their sum), ``losses/qf1_values``, ``losses/qf2_values``,
``losses/alpha``, ``losses/alpha_loss``, and the run's hyperparameters as text; mirrored to
Weights & Biases with ``tracking``, which also saves the script's code and uploads the
evaluation videos of ``capture_video``) and, while running, ``checkpoints/``. A run never writes
through a link: a symbolic link at ``.lock``, ``checkpoints/``, ``tb/``, ``videos/`` or
``wandb/`` is refused with ``ValueError`` naming it, and ``.lock`` is removed when the run ends.
Checkpoints are taken after an evaluation at episode boundaries and hold no pickles:
``state.json`` (run state, SB3 counters, generator states), ``tensors.pt`` (state dicts, read
with ``weights_only=True``) and ``replay.npz`` (read with ``allow_pickle=False``); the identity
in ``state.json`` is checked before any tensor is read, so a run folder from elsewhere never
executes code. Run the same call again after a crash and it resumes from the newest checkpoint,
reproducing the uninterrupted run exactly on the same CPU machine (CUDA kernels need not repeat
bit for bit). A checkpoint that cannot be parsed is set aside as ``*.unreadable`` (never
deleted) and the one before it is used, else the run restarts; a disk or permission error stops
the run with ``CheckpointError`` and changes nothing, as one reading ``result.json`` does with
``OSError`` naming the file. A finished result is never overwritten unless ``overwrite=True``.
Progress bars are drawn only on a terminal unless asked (``progress=True`` or
``MQME_PROGRESS=1``). The reward callable must be deterministic and stateless across calls.
"""

from __future__ import annotations

try:  # the protocol's dependencies: a missing one is named with the extra that installs them all
    import stable_baselines3  # noqa: F401
    import torch  # noqa: F401
    import tyro.conf  # noqa: F401
except ImportError as err:  # pragma: no cover - depends on the install
    raise ImportError(
        "mqme_bench.protocol needs torch, stable-baselines3 and tyro: pip install 'mqme-bench[rl]'"
    ) from err

from mqme_bench.protocol.checkpoints import CHECKPOINT_FORMAT as CHECKPOINT_FORMAT
from mqme_bench.protocol.checkpoints import CHECKPOINTS as CHECKPOINTS
from mqme_bench.protocol.checkpoints import CheckpointError
from mqme_bench.protocol.checkpoints import check_writable as check_writable
from mqme_bench.protocol.checkpoints import run_lock as run_lock
from mqme_bench.protocol.config import (
    CONFIGS,
    EVAL_SEED_BASE,
    MAX_SEED,
    PAPER,
    PAPER_STEPS,
    QUICK,
    SMOKE,
    ProtocolConfig,
    config_for,
    named_config,
)
from mqme_bench.protocol.config import SEED_BLOCK as SEED_BLOCK
from mqme_bench.protocol.envs import make_env, make_training_env, training_seed
from mqme_bench.protocol.evaluation import random_policy_reference
from mqme_bench.protocol.runs import RESULT_FILE as RESULT_FILE
from mqme_bench.protocol.runs import run, run_random_policy
from mqme_bench.protocol.sac import resolve_device as resolve_device
from mqme_bench.protocol.tracking import Tracking
from mqme_bench.protocol.tracking import show_progress as show_progress

# ``X as X``: also reachable as ``protocol.X``, but not in ``__all__`` (method.py locks and checks run folders
# and resolves the device and progress bars as ``run`` does).
__all__ = [
    "CONFIGS",
    "EVAL_SEED_BASE",
    "MAX_SEED",
    "PAPER",
    "PAPER_STEPS",
    "QUICK",
    "SMOKE",
    "CheckpointError",
    "ProtocolConfig",
    "Tracking",
    "config_for",
    "make_env",
    "make_training_env",
    "named_config",
    "random_policy_reference",
    "run",
    "run_random_policy",
    "training_seed",
]
