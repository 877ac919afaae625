"""The policies the toolkit ships: a trained run exported by ``lima export`` into ``policies/<task>``.

A shipped policy is the folder :func:`lima.checkpoint.export_checkpoint` writes (fp16 weights, config,
normalization statistics) plus ``policy.json``, its card: the task, how it is rolled out (the chunk
execution it was measured with), and the data recipe, training command and measurement it came from, so
``lima demo`` and ``lima eval --policy policies/<task>`` run it as it was measured.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path

from robots.errors import ConfigError

__all__ = ["SHIPPED_ROOT", "ShippedCard", "load_card", "shipped_policy"]

SHIPPED_ROOT = Path(__file__).resolve().parents[1] / "policies"


@dataclass(frozen=True)
class ShippedCard:
    task: str
    execute_steps: int  # actions run from each chunk (1 when ensembled)
    ensemble: float | None  # temporal-ensemble weight M, or None for plain chunk execution
    trained_from: str  # the run folder it was exported from
    recipe: str = ""  # the data recipe and the training command
    measured: str = ""  # what it scored, on which seeds, and the results file that says so

    def __post_init__(self) -> None:
        if self.execute_steps < 1:
            raise ConfigError(f"policy card: execute_steps must be >= 1, got {self.execute_steps}")
        if self.ensemble is not None and (not math.isfinite(self.ensemble) or self.execute_steps != 1):
            raise ConfigError(
                f"policy card: an ensembled rollout runs one action a chunk with a finite M, got "
                f"execute_steps {self.execute_steps}, M {self.ensemble}"
            )

    def to_json(self) -> dict:
        return asdict(self)


def load_card(folder: str | Path) -> ShippedCard:
    """The card of the shipped policy in ``folder``; a clear error when it is not one."""
    path = Path(folder) / "policy.json"
    if not path.is_file():
        raise ConfigError(f"{folder}: not a shipped policy (no policy.json; lima export writes one)")
    d = json.loads(path.read_text())
    unknown = set(d) - set(ShippedCard.__dataclass_fields__)
    if unknown:
        raise ConfigError(f"{path}: unknown keys {sorted(unknown)}")
    return ShippedCard(**d)


def shipped_policy(task: str, root: Path = SHIPPED_ROOT) -> Path | None:
    """The folder of the policy shipped for ``task``, or None when none is."""
    folder = root / task
    return folder if (folder / "policy.json").is_file() else None
