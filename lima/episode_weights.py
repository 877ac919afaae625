"""How often each episode's windows are drawn in training: weights by episode file name.

Why: a DAgger round adds corrections beside the demonstrations, and only the frames the expert drove
are labels, so 24 corrections are about 6% of the windows next to 200 demonstrations (measured on
Stack Cup's first round). Drawn uniformly, the states the policy actually reaches are a small part of
every batch; HG-DAgger's practice is to draw the intervention data more often. Here a pattern over the
file names (``fnmatch``, e.g. ``episode_fix_*``) gives its episodes' windows a weight, and the loader
draws windows with replacement in proportion (``torch.utils.data.WeightedRandomSampler``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from fnmatch import fnmatchcase
from pathlib import Path

import numpy as np

from robots.errors import ConfigError

__all__ = ["check_episode_weights", "parse_episode_weight", "window_weights"]


def check_episode_weights(episode_weights: Sequence[tuple[str, float]]) -> None:
    """Each entry a non-empty pattern and a finite weight > 0; a pattern given twice is refused."""
    if isinstance(episode_weights, (str, dict)):
        raise ConfigError(f"episode weights must be (pattern, weight) pairs, got {episode_weights!r}")
    seen = set()
    for entry in episode_weights:
        if not isinstance(entry, (tuple, list)) or len(entry) != 2:
            raise ConfigError(f"episode weight {entry!r}: expected (pattern, weight)")
        pattern, weight = entry
        if not isinstance(pattern, str) or not pattern:
            raise ConfigError(f"episode weight pattern must be a non-empty string, got {pattern!r}")
        if isinstance(weight, bool) or not isinstance(weight, (int, float)):
            raise ConfigError(f"episode weight for {pattern!r} must be a number, got {weight!r}")
        if not (math.isfinite(weight) and weight > 0):
            raise ConfigError(f"episode weight for {pattern!r} must be finite and > 0, got {weight}")
        if pattern in seen:
            raise ConfigError(f"episode weight pattern {pattern!r} given twice")
        seen.add(pattern)


def parse_episode_weight(text: str) -> tuple[str, float]:
    """``PATTERN=WEIGHT`` (the command line's form), e.g. ``episode_fix_*=3``."""
    pattern, sep, value = text.rpartition("=")
    if not sep or not pattern:
        raise ConfigError(f"episode weight {text!r}: expected PATTERN=WEIGHT, e.g. 'episode_fix_*=3'")
    try:
        weight = float(value)
    except ValueError:
        raise ConfigError(f"episode weight {text!r}: {value!r} is not a number") from None
    check_episode_weights([(pattern, weight)])
    return pattern, weight


def window_weights(
    paths: Sequence[str | Path],
    index: Sequence[tuple[int, int]],
    episode_weights: Sequence[tuple[str, float]],
) -> np.ndarray:
    """The draw weight of each window ``index[i] = (episode, t)``: the weight of the first pattern that
    episode's file name (``paths[episode]``) matches, 1 where none does.

    A pattern that matches no episode is an error: a typo would otherwise train unweighted, silently.
    """
    check_episode_weights(episode_weights)
    names = [Path(p).name for p in paths]
    per_episode = np.ones(len(names))
    claimed = np.zeros(len(names), dtype=bool)
    for pattern, weight in episode_weights:
        hits = np.array([fnmatchcase(n, pattern) for n in names], dtype=bool)
        if not hits.any():
            raise ConfigError(
                f"episode weight pattern {pattern!r} matches none of the {len(names)} episode files"
            )
        per_episode[hits & ~claimed] = weight
        claimed |= hits
    episodes = np.fromiter((e for e, _ in index), dtype=np.int64, count=len(index))
    return per_episode[episodes]
