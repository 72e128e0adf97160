"""Dataset cards: what a dataset version contains and how it is generated, plus its sha256 manifest.

A card is a JSON file shipped with the package (``mqme_bench/data/cards/<id>.json``), loaded
into a frozen ``DatasetCard``. Its ``manifest`` maps every data file (relative to the dataset's
folder) to its sha256; a build must reproduce it exactly and every load checks it.
"""

from __future__ import annotations

import json
import re
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from mqme_bench.envs.embodiments import EMBODIMENTS
from mqme_bench.envs.render import RENDERER_VERSION

CARDS_DIR = Path(__file__).parent / "cards"
SPLITS = ("train", "test")
ID_PATTERN = re.compile(r"^[a-z0-9]+(-[a-z0-9]+)*-v\d{1,6}$")
"""A dataset id: lowercase words joined by ``-``, then ``-v`` and a version of at most 6 digits."""
MAX_ID_LENGTH = 100
"""Longest dataset id (a card's file name is the id)."""
GENERATORS = ("noisy_expert", "near_miss")


@dataclass(frozen=True)
class DatasetCard:
    """A versioned dataset's definition.

    Attributes:
        id: ``name-vN``, e.g. ``mqme-sweep-v0``.
        description: one paragraph for humans.
        embodiments: lowercase embodiment names, in build order.
        per_level: episodes per final blocks-in-goal level (0..3) and split; a level absent from
            a split's mapping is not collected.
        noise_levels: the epsilon values (probability of a uniform random action at a step)
            cycled through episode by episode.
        seed: base seed; episode k of embodiment e resets with ``seed + 1_000_000 * e + k``.
        env_kwargs: keyword arguments of ``gymnasium.make`` for every episode.
        renderer_version: the renderer the frames are drawn with.
        manifest: relative file path -> sha256 of the built files.
        generator: ``"noisy_expert"`` (epsilon-random actions) or ``"near_miss"`` (the expert
            held short of the goal; ``mqme_bench.data.build``).
    """

    id: str
    description: str
    embodiments: tuple[str, ...]
    per_level: dict[str, dict[int, int]]
    noise_levels: tuple[float, ...]
    seed: int
    env_kwargs: dict[str, Any] = field(default_factory=dict)
    renderer_version: int = RENDERER_VERSION
    manifest: dict[str, str] = field(default_factory=dict)
    generator: str = "noisy_expert"

    def __post_init__(self) -> None:
        if self.generator not in GENERATORS:
            raise ValueError(f"card {self.id}: unknown generator {self.generator!r}; choose from {list(GENERATORS)}")
        if not is_dataset_id(self.id):
            raise ValueError(
                f"dataset id {_shown(self.id)} must look like 'name-v0' (a version of at most 6 digits, "
                f"at most {MAX_ID_LENGTH} characters)"
            )
        unknown = [e for e in self.embodiments if e not in EMBODIMENTS]
        if unknown:
            raise ValueError(f"card {self.id}: unknown embodiments {unknown}; choose from {sorted(EMBODIMENTS)}")
        if set(self.per_level) != set(SPLITS):
            raise ValueError(f"card {self.id}: per_level must give exactly the splits {list(SPLITS)}")
        for split, levels in self.per_level.items():
            if any(level not in (0, 1, 2, 3) or n < 0 for level, n in levels.items()):
                raise ValueError(f"card {self.id}: split {split} needs levels in 0..3 with counts >= 0")
        if not any(self.per_level.values()):
            raise ValueError(f"card {self.id}: per_level holds no episodes")
        if not self.noise_levels or any(not 0.0 <= e <= 1.0 for e in self.noise_levels):
            raise ValueError(f"card {self.id}: noise levels must lie in [0, 1]")

    @property
    def name(self) -> str:
        return self.id.rsplit("-v", 1)[0]

    @property
    def version(self) -> int:
        return int(self.id.rsplit("-v", 1)[1])

    def episodes_per_split(self, split: str) -> int:
        return sum(self.per_level[split].values())

    def to_json(self) -> str:
        data = asdict(self)
        data["per_level"] = {s: {str(k): v for k, v in lv.items()} for s, lv in self.per_level.items()}
        return json.dumps(data, indent=2, sort_keys=False) + "\n"

    def to_markdown(self) -> str:
        """The human-readable card kept in the repository's ``datasets/`` folder."""
        levels = sorted({lv for split in self.per_level.values() for lv in split})
        lines = [
            f"# {self.id}",
            "",
            self.description,
            "",
            f"* name `{self.name}`, version {self.version}; renderer version {self.renderer_version}",
            f"* embodiments: {', '.join(self.embodiments)}",
            f"* environment: `MQME-Sweep-<Embodiment>-v0` with `{self.env_kwargs or 'default'}` arguments",
            f"* generator: `{self.generator}`",
            f"* action noise (epsilon, cycled episode by episode): {', '.join(str(e) for e in self.noise_levels)}",
            f"* seeds: episode k of embodiment number e resets with `{self.seed} + 1000000 * e + k`",
            f"* build: `mqme-bench dataset build {self.id}`; check: `mqme-bench dataset verify {self.id}`",
            "",
            "## Episodes per embodiment, by final blocks in the goal",
            "",
            "| split | " + " | ".join(f"{lv} blocks" for lv in levels) + " | total |",
            "|---|" + "---:|" * (len(levels) + 1),
        ]
        for split in SPLITS:
            counts = [self.per_level[split].get(lv, 0) for lv in levels]
            lines.append(f"| {split} | " + " | ".join(str(n) for n in counts) + f" | {sum(counts)} |")
        lines += ["", "## Manifest (sha256)", "", "| file | sha256 |", "|---|---|"]
        lines += [f"| `{path}` | `{digest}` |" for path, digest in sorted(self.manifest.items())]
        return "\n".join(lines) + "\n"

    @classmethod
    def from_json(cls, text: str) -> DatasetCard:
        data = json.loads(text)
        data["embodiments"] = tuple(data["embodiments"])
        data["noise_levels"] = tuple(data["noise_levels"])
        data["per_level"] = {s: {int(k): int(v) for k, v in lv.items()} for s, lv in data["per_level"].items()}
        return cls(**data)


def is_dataset_id(text: object) -> bool:
    """Whether ``text`` is a well-formed dataset id (``ID_PATTERN``, at most ``MAX_ID_LENGTH`` characters)."""
    return isinstance(text, str) and len(text) <= MAX_ID_LENGTH and bool(ID_PATTERN.match(text))


def _shown(text: str) -> str:
    """``text`` quoted for an error message, cut to 60 characters."""
    return repr(text) if len(text) <= 60 else f"{text[:60]!r}... ({len(text)} characters)"


def dataset_ids() -> list[str]:
    """Ids of the dataset versions this package ships cards for."""
    return sorted(p.stem for p in CARDS_DIR.glob("*.json"))


def get_card(dataset_id: str) -> DatasetCard:
    """The shipped card of ``dataset_id``; ``ValueError`` naming the known ids otherwise."""
    path = CARDS_DIR / f"{dataset_id}.json" if is_dataset_id(dataset_id) else None
    if path is None or not path.is_file():
        shown = _shown(dataset_id) if isinstance(dataset_id, str) else repr(dataset_id)
        raise ValueError(f"unknown dataset {shown}; known datasets: {dataset_ids()}")
    return DatasetCard.from_json(path.read_text())


def resolve_card(dataset: str | DatasetCard) -> DatasetCard:
    """A card from an id (a shipped card) or a card itself (e.g. a small one built for a test)."""
    return dataset if isinstance(dataset, DatasetCard) else get_card(dataset)
