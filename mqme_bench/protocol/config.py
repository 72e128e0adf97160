"""The protocol's configurations (``paper``, ``quick``, ``smoke``) and its seed constants.

``ProtocolConfig`` holds SAC's and the evaluation's settings; ``config_for`` and ``named_config``
give a named config for an embodiment and keep a changed one's recorded name honest
(``<name>-custom``). The presets:

| name | SAC | evaluation | what for |
|---|---|---|---|
| ``paper`` | XIRL's: 1024-unit MLPs, batch 1024, ``PAPER_STEPS`` | 50 episodes / 5,000 steps | the paper (GPU) |
| ``quick`` | 256-unit MLPs, batch 256, 50,000 steps | 50 episodes / 5,000 steps | the leaderboard (CPU) |
| ``smoke`` | 16-unit MLPs, batch 16, 100 steps | 2 episodes / 50 steps | does my method run? |

``smoke`` (``SMOKE``) checks the plumbing in about a minute; its scores mean nothing, and its
results carry the name ``smoke``, so they are never taken for ``quick`` or ``paper`` ones.

Training layouts are seeded below ``EVAL_SEED_BASE``, in blocks of ``SEED_BLOCK`` per run seed
(``0 <= seed < MAX_SEED``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Annotated, Any, Final

from tyro.conf import Suppress

from mqme_bench import results
from mqme_bench.envs.embodiments import get_embodiment

EVAL_SEED_BASE: Final = 1_000_000_000
SEED_BLOCK: Final = 1_000_000
MAX_SEED: Final = EVAL_SEED_BASE // SEED_BLOCK
PAPER_STEPS: Final = {"gripper": 500_000, "shortstick": 500_000, "mediumstick": 250_000, "longstick": 75_000}


@dataclass(frozen=True)
class ProtocolConfig:
    """SAC and evaluation settings of a named protocol configuration; recorded in every result.

    Steps are environment steps summed over the sub-envs (one step of 4 sub-envs is 4 steps).

    Attributes:
        name: the config's name (``paper``, ``quick``, ``smoke``; ``<name>-custom`` once overridden).
        total_steps: training env steps.
        learning_starts: steps of uniform random actions that fill the replay buffer before the
            first update.
        buffer_size: replay capacity in transitions (allocated as ``min(buffer_size,
            total_steps)``, which behaves identically: the buffer never wraps).
        batch_size: transitions per SAC update.
        hidden_sizes: hidden layers of the actor MLP and of each of the twin critics (ReLU).
        learning_rate: Adam learning rate of the actor, the critics and the temperature.
        init_temperature: initial entropy coefficient alpha; learned, target entropy ``-|A|``.
        tau: Polyak coefficient of the target critics.
        target_update_interval: the target critics move every this many gradient steps.
        gamma: discount.
        frame_stack: observations stack the last this many state vectors (the reset state
            repeated at the start), shape ``(frame_stack, state_dim)``.
        n_envs: training sub-envs stepped together (one process); their post-step frames are
            rendered and rewarded in one batch.
        gradient_steps: SAC updates after each vector step; ``gradient_steps == n_envs`` keeps
            XIRL's one update per env step.
        eval_every: env steps between evaluations (plus one at step 0).
        eval_episodes: deterministic evaluation episodes (seeds ``EVAL_SEED_BASE + 0 .. E - 1``).
        checkpoint_every: env steps between checkpoints, a multiple of ``eval_every`` and of
            ``n_envs`` x the episode length.
    """

    name: Annotated[str, Suppress]  # a CLI never sets it: named_config derives it
    total_steps: int
    learning_starts: int
    buffer_size: int
    batch_size: int
    hidden_sizes: tuple[int, ...]
    learning_rate: float
    init_temperature: float
    tau: float
    target_update_interval: int
    gamma: float
    frame_stack: int
    n_envs: int
    gradient_steps: int
    eval_every: int
    eval_episodes: int
    checkpoint_every: int

    def __post_init__(self) -> None:
        if not results.NAME_PATTERN.match(self.name):
            raise ValueError(f"config name {self.name!r} must be letters, digits and _ . + -")
        positive: tuple[str, ...]
        positive = ("total_steps", "buffer_size", "batch_size", "target_update_interval", "frame_stack", "n_envs")
        positive += ("gradient_steps", "eval_every", "eval_episodes", "checkpoint_every")
        for name in positive:
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name} must be an int >= 1, got {value!r}{self._fix(name)}")
        if not isinstance(self.learning_starts, int) or self.learning_starts < 0:
            raise ValueError(f"learning_starts must be an int >= 0, got {self.learning_starts!r}"
                             f"{self._fix('learning_starts')}")  # fmt: skip
        if self.learning_starts >= self.total_steps:
            raise ValueError(
                f"learning_starts ({self.learning_starts}) must be below total_steps ({self.total_steps}): "
                f"SAC would never make a gradient update{self._fix('learning_starts', 'total_steps')}"
            )
        if not self.hidden_sizes or any(not isinstance(h, int) or h < 1 for h in self.hidden_sizes):
            raise ValueError(f"hidden_sizes must be a non-empty tuple of ints >= 1, got {self.hidden_sizes!r}"
                             f"{self._fix('hidden_sizes')}")  # fmt: skip
        for name, lo, hi in (("learning_rate", 0, 1), ("tau", 0, 1), ("gamma", 0, 1), ("init_temperature", 0, 1e6)):
            value = getattr(self, name)
            if not lo < value <= hi:
                raise ValueError(f"{name} must lie in ({lo}, {hi}], got {value!r}{self._fix(name)}")
        for big, small in (("eval_every", "n_envs"), ("total_steps", "eval_every"), ("checkpoint_every", "eval_every")):
            if getattr(self, big) % getattr(self, small):
                raise ValueError(f"{big} ({getattr(self, big)}) must be a multiple of {small} "
                                 f"({getattr(self, small)}){self._fix(big, small)}")  # fmt: skip
        if self.batch_size > min(self.buffer_size, self.total_steps):
            what = "total_steps" if self.total_steps < self.buffer_size else "buffer_size"
            raise ValueError(
                f"batch_size ({self.batch_size}) exceeds {what} ({min(self.buffer_size, self.total_steps)}): "
                f"the replay buffer never holds that many transitions{self._fix('batch_size', what)}"
            )

    def _fix(self, *names: str) -> str:
        """The flags to change, and where values not given come from (appended to a refusal)."""
        flags = " or ".join(f"--protocol.{n.replace('_', '-')}" for n in names)
        return f"; change {flags} (a value not given is the {self.name.removesuffix('-custom')!r} preset's)"

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ProtocolConfig:
        """From ``to_dict()`` or a results file's ``config``; ``ValueError`` naming missing or unknown fields."""
        names = {f.name for f in fields(cls)}
        if set(data) != names:
            raise ValueError(
                f"config fields differ: missing {sorted(names - set(data))}, unknown {sorted(set(data) - names)}"
            )
        return cls(**{**data, "hidden_sizes": tuple(data["hidden_sizes"])})


PAPER: Final = ProtocolConfig(
    name="paper",
    total_steps=PAPER_STEPS["mediumstick"],
    learning_starts=5_000,
    buffer_size=1_000_000,
    batch_size=1024,
    hidden_sizes=(1024, 1024),
    learning_rate=1e-4,
    init_temperature=0.1,
    tau=0.005,
    target_update_interval=2,
    gamma=0.99,
    frame_stack=3,
    n_envs=1,
    gradient_steps=1,
    eval_every=5_000,
    eval_episodes=50,
    checkpoint_every=50_000,
)
"""XIRL's and the MQME paper's SAC (``xirl/base_configs/rl.py``); steps per embodiment from ``PAPER_STEPS``.

SB3's SAC differs from XIRL's in two details the protocol keeps: PyTorch's default layer init
(XIRL: orthogonal, zero bias) and log-std clipped to [-20, 2] (XIRL: tanh-squashed into [-5, 2]).
"""

QUICK: Final = ProtocolConfig(
    name="quick",
    total_steps=50_000,
    learning_starts=2_000,
    buffer_size=1_000_000,
    batch_size=256,
    hidden_sizes=(256, 256),
    learning_rate=3e-4,
    init_temperature=0.1,
    tau=0.005,
    target_update_interval=2,
    gamma=0.99,
    frame_stack=3,
    n_envs=1,
    gradient_steps=1,
    eval_every=5_000,
    eval_episodes=50,
    checkpoint_every=10_000,
)
"""CPU-sized: 256-unit MLPs, batch 256, lr 3e-4, 50k steps. One ground-truth seed on MediumStick took
17.5 min on a 2-core CPU with one torch thread (two runs at once), eval_score 0.0 -> 0.43
(docs/protocol.md has the curve)."""

SMOKE: Final = replace(
    QUICK,
    name="smoke",
    total_steps=100,
    learning_starts=50,
    buffer_size=1_000,
    batch_size=16,
    hidden_sizes=(16, 16),
    eval_every=50,
    eval_episodes=2,
    checkpoint_every=100,
)
"""A plumbing check, not a measurement: ``quick`` cut to 100 steps (50 random), 16-unit MLPs, batch 16 and
2 evaluation episodes at steps 0, 50 and 100, for every embodiment. With a method's reward learning cut
too (``mqme_bench.method.SMOKE_METHOD_ARGS``), one seed of reward and RL stage takes about a minute on a
2-core CPU, most of it imports, the ONNX export and scoring the reward on the 400 held-out test demos."""

CONFIGS: Final = {"paper": PAPER, "quick": QUICK, "smoke": SMOKE}


def config_for(name: str, embodiment: str = "mediumstick", **overrides: Any) -> ProtocolConfig:
    """The named config for ``embodiment`` (``paper`` takes its step budget from ``PAPER_STEPS``).

    ``overrides`` replace fields (``None`` values are ignored, for CLIs); a config that differs
    from the named one is renamed ``<name>-custom``, so results never pass it off as the original.
    """
    if name not in CONFIGS:
        raise ValueError(f"unknown config {name!r}; choose one of {sorted(CONFIGS)}")
    base = CONFIGS[name]
    if name == "paper":
        base = replace(base, total_steps=PAPER_STEPS[get_embodiment(embodiment).name])
    known = {f.name for f in fields(ProtocolConfig)} - {"name"}
    unknown = sorted(set(overrides) - known)
    if unknown:
        raise ValueError(f"unknown config field(s) {unknown}; valid: {sorted(known)}")
    changes = {k: v for k, v in overrides.items() if v is not None and v != getattr(base, k)}
    return replace(base, name=f"{name}-custom", **changes) if changes else base


def named_config(config: ProtocolConfig, name: str, embodiment: str = "mediumstick") -> ProtocolConfig:
    """``config`` named ``name`` if it equals ``config_for(name, embodiment)`` field for field, else ``<name>-custom``.

    Command lines start from a named config and may override any field; this keeps the
    recorded name honest whatever the fields say.
    """
    base = config_for(name, embodiment)
    return replace(config, name=name if replace(config, name=base.name) == base else f"{name}-custom")
