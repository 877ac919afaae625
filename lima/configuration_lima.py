"""LiMA configuration: sizes, horizons, bridge, and the paper's ablation switches, with presets.

``tiny`` trains on a laptop CPU: 128 px views -> 16x16x16 latents, patch 4, 128 tokens per model, a
few million parameters (a slot holds 4096 values, enough for a 32 x 56 action chunk). ``paper``
matches the paper: 224 px views -> 28x28x16 latents, patch 2, Dreamer about 2B and Refiner about 1B
parameters.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

from lima.bridge import BridgeConfig
from robots.errors import ConfigError


@dataclass(frozen=True)
class LimaConfig:
    preset: str = "tiny"  # name of the preset this config came from
    image_size: int = 128  # square camera views fed to the visual tokenizer, px
    latent_channels: int = 16  # C of the latent tensor (Wan2.1 VAE: 16)
    downsample: int = 8  # spatial downsampling of the visual tokenizer
    patch: int = 4  # DiT patch size on the latent grid (paper preset: 2)
    chunk: int = 32  # K, action steps per chunk
    coarse_steps: int = 8  # steps of the Dreamer's coarse action prior (replicated up to K)
    delta_t: int = 4  # Dreamer refresh interval in Refiner updates
    action_dim: int = 56  # the 56-vector
    # True: chunks as targets relative to the state at the chunk's start (de-normalized, then added to
    # the measured q), so the network predicts the motion instead of rebuilding the pose to 0.01 rad on
    # every output. Off in the paper preset (absolute targets, as the paper); a single early run whose
    # model was still no better than holding still open loop had drifted with it, which says the model
    # was unfit, not that relative targets drift
    relative_actions: bool = False
    # the slow system is the heavy one (paper: Dreamer ~2B, Refiner ~1B); tiny keeps that proportion
    # (about 3M and 1.1M parameters): a 7.5M-parameter Dreamer took 0.95 of a 1.2 s CPU step
    dreamer_width: int = 192
    dreamer_depth: int = 4
    dreamer_heads: int = 4
    refiner_width: int = 128
    refiner_depth: int = 3
    refiner_heads: int = 4
    mlp_ratio: float = 4.0
    # the Refiner's network: "dit" (the paper's) or "chunk_mlp", a convolution over the current and
    # imagined views and an MLP over the chunk (lima/modeling_chunk_refiner.py says why), same bridge
    refiner_arch: str = "dit"
    chunk_conv_width: int = 64  # chunk_mlp: channels of its first convolution (then 2x, 2x at stride 2)
    chunk_hidden: int = 512  # chunk_mlp: MLP width
    chunk_state_width: int = 128  # chunk_mlp: width of the state's projection
    text_dim: int = 128  # language embedding width (T5-XXL: 4096)
    # "preliminary" denoising steps of the Dreamer, at inference and for the Refiner's training-time
    # intent alike (so the Refiner trains on the intents it will get); each costs a Dreamer pass per
    # training step, so tiny takes one, the paper preset four
    dreamer_steps: int = 1
    # the Dreamer sees the proprioceptive state, tiled into its blank slot (the paper's state tokens by
    # "structural repetitive padding", no projection); without it the coarse absolute-joint action prior
    # must be read off the pixels
    dreamer_state: bool = True
    # what the Refiner is trained on as Z_int: "preliminary" = the Dreamer's own preliminary denoising
    # from pure noise (detached; what inference hands over), "training_sample" = its x0 prediction at
    # the Dreamer's training time t, which near t = 0 is almost the ground truth the Refiner must produce
    refiner_intent: str = "preliminary"
    # the Refiner trains on an intent up to this many control steps old, with the Dreamer's coarse
    # action prior shifted by that age (lima.intent_lag). At run time, with 8 of each 32-step chunk
    # executed and delta_t = 4, the cached intent is 8, 16 or 24 steps old, and 32 (clipped to 31) at
    # a refresh, whose new intent is not ready yet. Trained on fresh intents only, the Refiner followed
    # the stale prior back in time (Stack Cup, 3846 steps: 0.8 rad off the demonstrated path in 1 s)
    intent_lag: int = 31
    refine_loss_weight: float = 1.0  # lambda in L = L_dream + lambda L_refine
    # --- how actions are laid out and learned (the paper preset keeps the paper's choices) ---
    # "tile": the flattened chunk part repeated over its whole slot (paper); every 4x4 patch token then
    # holds a different scatter of (step, joint) values. "per_step": token j of an action slot holds
    # the values of steps [g j, g j + g) of that slot's joints only (g = chunk / tokens per slot), tiled
    # within the token, so the patch embedding and the output layer act as one linear map over the
    # joints of a step, the same for every token
    action_layout: str = "tile"
    # leave the steps padded past an episode's end (``action_is_pad``: they repeat its last action) out
    # of the action terms of both losses (the paper's MSE over the target slots counts them)
    pad_mask: bool = False
    # weight of the imagined-view terms against the action terms in both losses (1: as the paper); with
    # 1 they were 70% of LiMA tiny's loss and carried its largest gradient (issue 22)
    future_loss_weight: float = 1.0
    # bridge time in training is u ** power, u ~ U(0, 1]; below 1 more samples near the prior end. The
    # bridge's total variance is small (0.10), so at t <= 0.3 its input is >= 89% ground truth and a
    # uniform t spends 30% of the samples on copying
    bridge_time_power: float = 1.0
    # random shift of every cached view latent by up to this many grid cells (8 px each) in training,
    # the same shift for a camera's current, future and intent views (DrQ-style augmentation); 0: none
    latent_shift: int = 0
    train_batch: int = 8  # samples per optimizer step when ``TrainConfig.batch_size`` is None
    # the Dreamer's loss on only the first this many samples of each batch (0: all of them), while the
    # Refiner learns on all, with intents the Dreamer computes for each: with the chunk_mlp Refiner the
    # Dreamer is most of a tiny step (at batch 64 on this CPU its no-grad intent pass alone took 0.21 s,
    # the Refiner's forward and backward 0.09 s)
    dreamer_batch: int = 0
    # the measured joint velocities as a Refiner input beside the state (the fast system acts on the
    # current proprioception; the Dreamer keeps the state alone). Why: a PD-tracked arm lags its command
    # while it moves, which a single q does not show (benchmarks/results/privileged_state_stack_cup.md)
    velocity_input: bool = False
    # weight of an auxiliary read-out of the task objects' positions from the chunk Refiner's view
    # features (L1 on their normalized xyz, recorded in simulation), which also feeds its MLP: a
    # supervised, low-dimensional path from the views to where the target is, as the regression head's
    # (lima/configuration_regression.py). 0: off. chunk_mlp Refiner only.
    object_aux: float = 0.0
    # with object_aux: the read-out also places each object relative to the right wrist (world axes),
    # the offsets a placing chunk must close (lima/object_targets.py)
    object_offsets: bool = False
    # with object_aux: teacher forcing of the read-out's path, as RegressionConfig.object_teacher: in
    # training the Refiner's MLP gets the recorded positions (and offsets) with Gaussian noise of this
    # std (metres) in place of its read-out, which learns from its own loss alone. 0: off.
    object_teacher: float = 0.0
    object_dims: int = 0  # coordinates read out (3 per object, 6 with offsets); the trainer sets it
    # AdamW peak learning rate for a model of this size (``TrainConfig.peak_lr = None`` takes it). The
    # paper's 1e-4 is for its 2B + 1B models; tiny learned half as fast at 1e-4 (Stack Cup, 2000 steps
    # at batch 8: loss 0.27 against 0.12 at 1e-3, grasps in 0 against 5 of 20 trials;
    # benchmarks/results/lima_learning_rate.md)
    optimizer_lr: float = 1e-3
    bridge: BridgeConfig = field(default_factory=BridgeConfig)
    # --- the paper's ablations as switches ---
    future_visual_intent: bool = True  # False: the Dreamer's imagined views are not passed on
    refiner_prior: str = (
        "bridge"  # "bridge" (I2SB from Z_int) | "gaussian_crossattn" (noise + cross-attention)
    )
    objective: str = "bridge"  # "bridge" | "flow_matching"
    adaptive_modulation: bool = True  # eq. 2 per-camera AdaLN fusion
    multi_action_tokens: bool = True  # False: one action slot instead of arm / left hand / right hand
    asynchronous: bool = True  # False: the Dreamer runs every control step

    def __post_init__(self) -> None:
        self._check_sizes()
        self._check_choices()
        self._check_action_layout()
        self._check_training()

    def _bad(self, name: str, why: str) -> None:
        raise ConfigError(f"LimaConfig.{name} = {getattr(self, name)!r}: {why}")

    def _check_sizes(self) -> None:
        """The views, patches, widths and chunk fit together."""
        bad = self._bad
        if self.image_size % self.downsample:
            bad("image_size", f"must be divisible by downsample {self.downsample}")
        if self.latent_hw % self.patch:
            bad("patch", f"must divide the latent grid {self.latent_hw}")
        for name in ("dreamer", "refiner"):
            w, h = getattr(self, f"{name}_width"), getattr(self, f"{name}_heads")
            if w % h:
                bad(f"{name}_width", f"must be divisible by {name}_heads {h}")
        if self.chunk % self.coarse_steps:
            bad("coarse_steps", f"must divide chunk {self.chunk}")
        if self.delta_t < 1:
            bad("delta_t", "must be >= 1")

    def _check_choices(self) -> None:
        """Every switch holds one of its values, and the intent lag fits the chunk."""
        bad = self._bad
        if self.refiner_prior not in ("bridge", "gaussian_crossattn"):
            bad("refiner_prior", "expected 'bridge' or 'gaussian_crossattn'")
        if self.refiner_intent not in ("preliminary", "training_sample"):
            bad("refiner_intent", "expected 'preliminary' or 'training_sample'")
        if not 0 <= self.intent_lag < self.chunk:
            bad("intent_lag", f"must be in [0, chunk {self.chunk})")
        if self.intent_lag and self.refiner_intent != "preliminary":
            bad("intent_lag", "needs refiner_intent='preliminary' (a lagged intent is a Dreamer pass)")
        if not self.optimizer_lr > 0:
            bad("optimizer_lr", "must be > 0")
        if self.dreamer_steps < 1:
            bad("dreamer_steps", "must be >= 1")
        if self.objective not in ("bridge", "flow_matching"):
            bad("objective", "expected 'bridge' or 'flow_matching'")
        if self.refiner_arch not in ("dit", "chunk_mlp"):
            bad("refiner_arch", "expected 'dit' or 'chunk_mlp'")
        if self.action_layout not in ("tile", "per_step"):
            bad("action_layout", "expected 'tile' or 'per_step'")

    def _check_action_layout(self) -> None:
        """A per-step token can hold its steps' values."""
        bad = self._bad
        if self.action_layout == "per_step":
            tokens = (self.latent_hw // self.patch) ** 2
            if self.chunk % tokens and tokens % self.chunk:
                bad(
                    "action_layout",
                    f"per_step needs chunk {self.chunk} and {tokens} tokens per slot to divide",
                )
            widest = self.action_dim if not self.multi_action_tokens else 22
            if widest * max(1, self.chunk // tokens) > self.latent_channels * self.patch**2:
                bad("action_layout", "a token cannot hold its steps' values at this patch size")

    def _check_training(self) -> None:
        """Loss weights, bridge time, augmentation and batch, and a chunk that fits a slot."""
        bad = self._bad
        if self.future_loss_weight < 0:
            bad("future_loss_weight", "must be >= 0")
        if not self.bridge_time_power > 0:
            bad("bridge_time_power", "must be > 0")
        if self.latent_shift < 0 or self.latent_shift >= self.latent_hw:
            bad("latent_shift", f"must be in [0, {self.latent_hw})")
        if self.train_batch < 1:
            bad("train_batch", "must be >= 1")
        if self.dreamer_batch < 0:
            bad("dreamer_batch", "must be >= 0 (0: the whole batch)")
        if self.dreamer_batch and self.refiner_intent != "preliminary":
            bad("dreamer_batch", "needs refiner_intent='preliminary' (an intent for every sample)")
        if self.object_aux < 0:
            bad("object_aux", "must be >= 0")
        if self.object_aux and self.refiner_arch != "chunk_mlp":
            bad("object_aux", "the object read-out is the chunk_mlp Refiner's (refiner_arch='chunk_mlp')")
        if self.object_offsets and not self.object_aux > 0:
            bad("object_offsets", "needs object_aux > 0 (the read-out that places the offsets)")
        if not self.object_teacher >= 0:
            bad("object_teacher", "must be >= 0 (a noise std, metres)")
        if self.object_teacher and not self.object_aux > 0:
            bad("object_teacher", "needs object_aux > 0 (the read-out whose path it teaches)")
        if self.object_dims < 0 or self.object_dims % 3:
            bad("object_dims", "must be a multiple of 3 (xyz per object)")
        slot = self.latent_channels * self.latent_hw**2
        if self.chunk * self.action_dim > slot:
            bad(
                "chunk",
                f"chunk x action_dim = {self.chunk * self.action_dim} does not fit a {slot}-value slot",
            )

    @property
    def latent_hw(self) -> int:
        return self.image_size // self.downsample

    def replace(self, **kw) -> LimaConfig:
        return dataclasses.replace(self, **kw)


PRESETS = {
    # the paper's architecture at CPU size, with the learning recipe measured in issue 22 (see
    # benchmarks/results/policy_quality.md): relative chunks laid out a token per step, losses on the
    # chunk's values with the imagined views down-weighted, bridge times nearer the prior, shifted
    # views, batch 32
    "tiny": LimaConfig(
        relative_actions=True,
        action_layout="per_step",
        pad_mask=True,
        # the Dreamer at the Refiner's size: 48 samples/s against 33 with 192 x 4 (Stack Cup, batch
        # 32, this 2-core CPU), and at equal wall-clock the samples are what the tiny preset lacks
        dreamer_width=128,
        dreamer_depth=3,
        future_loss_weight=0.1,
        bridge_time_power=0.5,
        latent_shift=1,
        train_batch=32,
    ),
    "paper": LimaConfig(
        preset="paper",
        image_size=224,
        patch=2,
        dreamer_width=2048,
        dreamer_depth=28,
        dreamer_heads=16,
        refiner_width=1536,
        refiner_depth=24,
        refiner_heads=16,
        text_dim=4096,
        dreamer_steps=4,
        optimizer_lr=1e-4,  # the paper's peak learning rate
    ),
}


def preset(name: str, **overrides) -> LimaConfig:
    if name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r}; presets: {sorted(PRESETS)}")
    return PRESETS[name].replace(**overrides) if overrides else PRESETS[name]
