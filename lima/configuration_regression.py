"""Configuration of the latent regression head: the floor a LiMA run must beat.

A plain supervised chunk predictor on the same frozen tokenizer latents as LiMA: the three cameras'
cached view latents stacked on the channels, a small convolution over them, an MLP with the state, and
a chunk of deltas to the current state for the joints that move, trained with L1 (the recipe ACT and
similar behaviour-cloning heads use). It has no diffusion, no Dreamer and no imagined views, so what
LiMA adds must show up as success above this. The fields the trainer shares with :class:`LimaConfig`
(image size, tokenizer shape, chunk, learning rate, batch, augmentation) mean the same here.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from robots.errors import ConfigError

__all__ = ["RegressionConfig"]


@dataclass(frozen=True)
class RegressionConfig:
    model: str = "regression"  # what config.json says it is (LiMA runs: no such key)
    preset: str = "regression"
    image_size: int = 128
    latent_channels: int = 16
    downsample: int = 8
    chunk: int = 32  # K
    action_dim: int = 56
    conv_width: int = 64  # channels of the first convolution (then 2x, 2x at stride 2)
    # how the views reach the MLP: "flatten" the strided feature map (every cell its own weights), or
    # "keypoints": per camera, P learned features' soft-argmax coordinates on the full latent grid
    # (lima/spatial_softmax.py says why that suits placing)
    view_features: str = "flatten"
    keypoints: int = 32  # P per camera ("keypoints" only)
    hidden: int = 512  # MLP width
    state_width: int = 128
    relative_actions: bool = True  # deltas to the state at the chunk's start
    # the proprioceptive state as an input. Off: the head sees only the views (with relative actions it
    # needs no pose to rebuild), so it cannot copy the demonstrator's next move off the current pose
    # (the "copycat" shortcut of behaviour cloning with proprioception) and must place from what it sees
    state_input: bool = True
    # the measured joint velocities as an input beside the state. A PD-tracked arm lags its command by
    # up to 2 cm while it moves, and a single q cannot tell a moving arm from one at rest there: the
    # chunk's deltas to q then depend on what the input does not hold (with the objects' true positions
    # instead of views: benchmarks/results/privileged_state_stack_cup.md)
    velocity_input: bool = False
    # with velocity_input: the chance that a training sample's velocities are hidden (zeroed, with a
    # 0/1 "given" flag beside them that is 1 at run time). A head that can read the arm's motion off qd
    # may replay it and stop reading the views (the "copycat" problem of behaviour cloning with history,
    # Wen et al. 2020); hiding qd from some samples keeps the views' path trained. 0: never hidden.
    velocity_dropout: float = 0.0
    optimizer_lr: float = 1e-3
    train_batch: int = 64
    # random-shift augmentation of the cached latents, grid cells. Off: a shift of one cell moves each view
    # 8 px against the proprioception, and placing needs the blue cup's absolute position (measured in
    # benchmarks/results/chunk_execution_stack_cup.md: without it SR 4/40 and P2 7/40 against 1/40 and 1/40)
    latent_shift: int = 0
    # weight of an auxiliary read-out of the task objects' positions from the views (L1 on their
    # normalized xyz, recorded in simulation); the read-out also feeds the MLP, so that where the blue
    # cup is reaches the chunk through a low-dimensional, supervised path. 0: off.
    object_aux: float = 0.0
    # with object_aux: the views reach the MLP only through that read-out (a diagnostic of the perception
    # bottleneck: the chunk is then a function of the state and a few object coordinates, as the
    # scripted expert's is). Needs recorded object positions, so simulation only.
    objects_only: bool = False
    # with object_aux: the read-out also places each object relative to the right wrist (world axes),
    # the offsets a placing chunk must close (lima/object_targets.py says why); no kinematics at run time
    object_offsets: bool = False
    # with object_aux: teacher forcing of the read-out's path. In training the MLP gets the recorded
    # positions (and offsets) with Gaussian noise of this std (metres) in place of the read-out, which
    # then learns from its own loss alone; at run time it gets the read-out. Perception and control are
    # then trained apart: a head trained on its own read-out learns to place from a read-out that errs by
    # centimetres, and given the true positions it still lowered the cup 1.4-5 cm off in 8 of 20 trials
    # (benchmarks/results/readout_oracle_stack_cup.md). 0: the MLP gets the read-out in training too.
    object_teacher: float = 0.0
    object_dims: int = 0  # coordinates read out (3 per object, 6 with offsets); the trainer sets it
    # how the chunk is learned: "l1" regresses it (one chunk per observation: where demonstrations
    # answer "when" or "where" in more than one way it learns their median), "flow_matching" learns to
    # denoise it from Gaussian noise on a straight path (x0 prediction, MSE) and samples one chunk per
    # call in ``sampling_steps`` deterministic steps from a fresh draw, so it can commit to one of them
    objective: str = "l1"
    # flow_matching: noise draws per observation per step (the views are encoded once for all of them)
    noise_draws: int = 4
    sampling_steps: int = 10  # flow_matching: denoising steps per chunk at inference
    intent_lag: int = 0  # no intent: the trainer's lagged windows are not built
    text_dim: int = 128  # unused (one task per run); kept so the trainer's shared fields exist

    def __post_init__(self) -> None:
        def bad(name: str, why: str) -> None:
            raise ConfigError(f"RegressionConfig.{name} = {getattr(self, name)!r}: {why}")

        if self.model != "regression":
            bad("model", "must be 'regression'")
        if self.image_size % self.downsample or (self.image_size // self.downsample) % 4:
            bad("image_size", f"must give a latent grid divisible by 4 at downsample {self.downsample}")
        if self.objective not in ("l1", "flow_matching"):
            bad("objective", "must be 'l1' or 'flow_matching'")
        for name in ("chunk", "conv_width", "hidden", "state_width", "train_batch", "noise_draws",
                     "sampling_steps"):  # fmt: skip
            if getattr(self, name) < 1:
                bad(name, "must be >= 1")
        if not self.optimizer_lr > 0:
            bad("optimizer_lr", "must be > 0")
        if self.view_features not in ("flatten", "keypoints"):
            bad("view_features", "must be 'flatten' or 'keypoints'")
        if self.keypoints < 1:
            bad("keypoints", "must be >= 1")
        if self.latent_shift < 0:
            bad("latent_shift", "must be >= 0")
        if self.object_aux < 0:
            bad("object_aux", "must be >= 0")
        if not self.object_teacher >= 0:
            bad("object_teacher", "must be >= 0 (a noise std, metres)")
        if self.object_dims < 0 or self.object_dims % 3:
            bad("object_dims", "must be a multiple of 3 (xyz per object)")
        if self.intent_lag != 0:
            bad("intent_lag", "the regression head has no intent")
        self._check_inputs(bad)

    def _check_inputs(self, bad) -> None:
        """The inputs that need another one."""
        if self.objects_only and not self.object_aux > 0:
            bad("objects_only", "needs object_aux > 0 (the read-out it routes the views through)")
        if self.object_teacher and not self.object_aux > 0:
            bad("object_teacher", "needs object_aux > 0 (the read-out whose path it teaches)")
        if self.object_offsets and not self.object_aux > 0:
            bad("object_offsets", "needs object_aux > 0 (the read-out that places the offsets)")
        if self.velocity_input and not self.state_input:
            bad("velocity_input", "joins the state input; it needs state_input = True")
        if not 0 <= self.velocity_dropout < 1:
            bad("velocity_dropout", "must be in [0, 1)")
        if self.velocity_dropout and not self.velocity_input:
            bad("velocity_dropout", "needs velocity_input = True")

    @property
    def latent_hw(self) -> int:
        return self.image_size // self.downsample

    def replace(self, **kw) -> RegressionConfig:
        return dataclasses.replace(self, **kw)
