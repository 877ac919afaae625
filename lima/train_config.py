"""What a training run does and for how long: :class:`TrainConfig` and the learning-rate schedule.

AdamW with the paper's schedule (linear warm-up to the peak over ``warmup_steps``, linear decay to 0.3x
by ``decay_steps``, then 0.06x constant; the paper's numbers are 1e-4, 2.5K and 40K), or a cosine over a
wall-clock budget. The schedule's defaults follow the step count, so a Python caller and ``lima train``
get the same run from the same numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from lima.episode_weights import check_episode_weights
from robots.errors import ConfigError

__all__ = ["TrainConfig", "lr_at"]


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 2000  # optimizer steps
    batch_size: int | None = None  # None: the model preset's ``LimaConfig.train_batch``
    peak_lr: float | None = None  # None: the model preset's ``LimaConfig.optimizer_lr``
    # linear warm-up (paper: 2.5K); None: 2.5K, capped at 5% of ``steps`` (a short run is not all warm-up)
    warmup_steps: int | None = None
    # reach 0.3x here (paper: 40K), then 0.06x; None: 40K, capped at ``steps``
    decay_steps: int | None = None
    weight_decay: float = 0.01
    ema_decay: float = 0.999  # upper bound; early on it is (1 + step) / (10 + step), so short runs use it
    max_minutes: float | None = None  # stop at this wall-clock budget even before ``steps`` (demo)
    # True: ``max_minutes`` covers the whole run, set-up included (pretraining the tokenizer, encoding
    # the views), as a newcomer's wall clock does; False: only the optimizer steps, so that runs whose
    # set-up differs (a DAgger round encodes its new episodes first) get the same training time
    budget_includes_setup: bool = True
    # "paper": the schedule over steps (lr_at); "budget": with max_minutes, after the warm-up a cosine
    # from the peak to 0.06x over the wall-clock budget, so a run stopped by its deadline has annealed
    # (at a fixed budget the step count is not known in advance, and "paper" would stay near the peak)
    schedule: str = "paper"
    seed: int = 0
    num_workers: int = 2  # DataLoader workers (2 is best on 2 cores)
    log_every: int = 10
    checkpoint_every: int = 500
    grad_clip: float = 1.0
    # the visual tokenizer is trained alone on the recorded frames for this many steps, then frozen,
    # and every view encoded once (lima.latent_cache), as the paper's frozen pretrained VAE; 0 freezes
    # it as initialized
    tokenizer_steps: int = 500
    tokenizer_batch: int = 16  # views per tokenizer step (300 x 16 took 4.8 min on 2 CPU cores)
    tokenizer_lr: float = 1e-3
    joint_tokenizer: bool = False  # True: no freezing, the tokenizer trains with the policy (no cache)
    # keep the encoded views in the run folder (latent_cache.pt, ~1 GB per 100 Stack Cup demos) so a
    # resumed run loads them instead of encoding every view again
    cache_on_disk: bool = True
    # a run folder whose pretrained, frozen tokenizer this run adopts instead of pretraining its own,
    # with its encoded views when they match (linked, not copied): ablations share one visual
    # tokenizer, as the paper's variants share one frozen VAE
    tokenizer_from: str | None = None
    # (file-name pattern, weight) pairs: windows of the episodes a pattern matches (the first that does)
    # are drawn that many times as often, with replacement (lima.episode_weights); () draws uniformly.
    # A DAgger round weights its corrections (``episode_fix_*``) above the demonstrations beside them
    episode_weights: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        if self.warmup_steps is None:
            object.__setattr__(self, "warmup_steps", min(2500, max(1, self.steps // 20)))
        if self.decay_steps is None:
            object.__setattr__(self, "decay_steps", min(40_000, max(self.warmup_steps + 1, self.steps)))
        if self.warmup_steps < 1 or self.decay_steps < 1:
            raise ConfigError(f"TrainConfig: warmup_steps and decay_steps must be >= 1, got "
                             f"{self.warmup_steps}, {self.decay_steps}")  # fmt: skip
        if self.tokenizer_steps < 0:
            raise ConfigError(f"TrainConfig.tokenizer_steps must be >= 0, got {self.tokenizer_steps}")
        for name in ("steps", "batch_size", "log_every", "checkpoint_every", "tokenizer_batch"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ConfigError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.peak_lr is not None and not self.peak_lr > 0:
            raise ConfigError(f"TrainConfig.peak_lr must be > 0, got {self.peak_lr}")
        if self.max_minutes is not None and not self.max_minutes > 0:
            raise ConfigError(f"TrainConfig.max_minutes must be > 0 or None, got {self.max_minutes}")
        if self.schedule not in ("paper", "budget"):
            raise ConfigError(f"TrainConfig.schedule must be 'paper' or 'budget', got {self.schedule!r}")
        if self.schedule == "budget" and self.max_minutes is None:
            raise ConfigError("TrainConfig.schedule = 'budget' anneals over max_minutes; set max_minutes")
        check_episode_weights(self.episode_weights)
        object.__setattr__(self, "episode_weights", tuple((p, float(w)) for p, w in self.episode_weights))
        if self.tokenizer_from is not None and self.joint_tokenizer:
            raise ConfigError(
                f"TrainConfig.tokenizer_from = {self.tokenizer_from!r} adopts a frozen tokenizer; "
                "it cannot be combined with joint_tokenizer=True"
            )


def lr_at(step: int, tc: TrainConfig, budget_used: float | None = None) -> float:
    """The paper's schedule: warm-up, linear decay to 0.3x by decay_steps, then 0.06x; with
    ``tc.schedule == "budget"``, after the warm-up a cosine to 0.06x over ``budget_used`` (0..1, the
    fraction of the wall-clock budget spent)."""
    if tc.peak_lr is None:
        raise ConfigError("lr_at needs TrainConfig.peak_lr; train() sets it from the preset's optimizer_lr")
    if step < tc.warmup_steps:
        return tc.peak_lr * (step + 1) / tc.warmup_steps
    if tc.schedule == "budget":
        if budget_used is None:
            raise ConfigError("the 'budget' schedule needs the fraction of the wall-clock budget spent")
        f = min(max(budget_used, 0.0), 1.0)
        return tc.peak_lr * (0.06 + 0.94 * 0.5 * (1.0 + math.cos(math.pi * f)))
    if step < tc.decay_steps:
        frac = (step - tc.warmup_steps) / max(1, tc.decay_steps - tc.warmup_steps)
        return tc.peak_lr * (1.0 - 0.7 * frac)
    return tc.peak_lr * 0.06
