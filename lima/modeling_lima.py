"""The whole LiMA policy: tokenizers, Future Dreamer, Motion Refiner, latent bridge, and its losses.

Training (``losses``): views and future views come encoded by the frozen visual tokenizer
(``batch["latents"]``, see ``lima.latent_cache``) or, with a jointly trained tokenizer, are encoded
here (its reconstruction loss trains it; diffusion losses see detached latents). The Dreamer learns
x0-prediction on a rectified noising path of its target slots (action, *_future), given the current
views and the state.
The Refiner's intent Z_int is what inference hands it: the Dreamer's preliminary denoising from pure
noise (detached; ``refiner_intent``), lightly perturbed by Boundary Noise Injection. The Refiner learns
x0-prediction on the latent bridge between its target X0 and the prior X1 built from that Z_int.
L = L_dream + lambda L_refine (+ L_recon) (+ object_aux L_objects: the chunk Refiner's object read-out),
each the mean of its target slots' MSE, the imagined-view slots weighted by ``future_loss_weight`` and,
with ``pad_mask``, the steps padded past an episode's end left out (both 1 / off in the paper preset:
the paper's plain MSE over the target slots).
Inference: ``dream`` runs a few preliminary denoising steps; ``refine`` samples the bridge from X1 in
N steps; ``read_chunk`` decodes the (K, 56) chunk (normalized; the policy de-normalizes).
"""

from __future__ import annotations

import itertools

import torch
import torch.nn.functional as F
from torch import nn

from lima.augment import random_latent_shift
from lima.bridge import LatentBridge
from lima.configuration_lima import LimaConfig
from lima.latent_layout import CAMERA_SLOTS, DREAMER_SLOTS, REFINER_SLOTS
from lima.modeling_chunk_refiner import ChunkRefiner
from lima.modeling_dreamer import FutureDreamer
from lima.modeling_refiner import MotionRefiner
from lima.object_targets import taught_objects
from lima.processor_lima import LimaProcessor
from lima.tokenizers import ConvAutoencoder, LearnedTextEncoder
from robots.errors import ConfigError

_VIEW_SLOTS = set(CAMERA_SLOTS.values())
_DREAM_TARGETS = tuple(s for s in DREAMER_SLOTS if s not in _VIEW_SLOTS and s != "blank")
_REFINE_TARGETS = tuple(s for s in REFINER_SLOTS if s not in _VIEW_SLOTS and s != "blank")
DREAM_TARGET = torch.tensor([s in _DREAM_TARGETS for s in DREAMER_SLOTS])
REFINE_TARGET = torch.tensor([s in _REFINE_TARGETS for s in REFINER_SLOTS])
_REFINE_ACTIONS = tuple(s for s in _REFINE_TARGETS if s != "primary_future")


def _split(terms: dict[str, torch.Tensor], first: tuple[str, ...]) -> tuple[torch.Tensor, torch.Tensor]:
    """(mean of the ``first`` slots' terms, mean of the others')."""
    a = torch.stack([v for k, v in terms.items() if k in first]).mean()
    b = torch.stack([v for k, v in terms.items() if k not in first]).mean()
    return a, b


def _first(n: int, *values):
    """The first ``n`` samples of each value (tensors, dicts of tensors; None stays None)."""

    def cut(v):
        if v is None:
            return None
        return {k: x[:n] for k, x in v.items()} if isinstance(v, dict) else v[:n]

    return tuple(cut(v) for v in values)


def _mask(m: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    return m.to(z.device).view(1, 1, -1, 1, 1)


class LimaModel(nn.Module):
    def __init__(self, config: LimaConfig, processor: LimaProcessor):
        super().__init__()
        self.config, self.processor = config, processor
        self.tokenizer = ConvAutoencoder(config.latent_channels)
        self.text = LearnedTextEncoder(config.text_dim)
        self.dreamer = FutureDreamer(config)
        self.refiner = (
            MotionRefiner(config) if config.refiner_arch == "dit" else ChunkRefiner(config, processor)
        )
        self.bridge = LatentBridge(config.bridge)

    # --- pieces ----------------------------------------------------------------------------------
    def encode(self, images: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
        return {cam: self.tokenizer.encode(img) for cam, img in images.items()}

    def _dream_x0(self, z_t, t, text, mask, views_target):
        x0 = self.dreamer(z_t, t, text, mask)
        m = _mask(DREAM_TARGET, z_t)
        return torch.where(m, x0, views_target)

    # --- training --------------------------------------------------------------------------------
    def _slot_terms(self, pred, target, slots, names, masks: dict | None = None) -> dict[str, torch.Tensor]:
        """Each named slot's MSE; a slot in ``masks`` ((B, C, H, W) weights) is a weighted mean."""
        out = {}
        for n in names:
            err = (pred[:, :, slots.index(n)] - target[:, :, slots.index(n)]).pow(2)  # (B, C, H, W)
            w = None if masks is None else masks.get(n)
            out[n] = err.mean() if w is None else (err * w).sum() / w.sum().clamp(min=1.0)
        return out

    def _training_views(self, batch: dict, generator) -> tuple[dict, dict, dict | None, torch.Tensor]:
        """(current views, future views, intent views or None, the tokenizer's reconstruction loss):
        cached latents, shifted alike per camera when augmenting, or views encoded by a tokenizer that
        trains jointly through its reconstruction loss."""
        c = self.config
        intent_views = batch.get("intent_views")
        if "latents" not in batch:
            images, futures = batch["images"], batch["future_images"]
            recon = sum(F.mse_loss(self.tokenizer(img), img) for img in images.values()) / len(images)
            views = {k: v.detach() for k, v in self.encode(images).items()}
            fut = {k: v.detach() for k, v in self.encode(futures).items()}
            return views, fut, intent_views, recon
        views, fut = batch["latents"], batch["future_latents"]
        recon = torch.zeros((), device=batch["action"].device)
        if c.latent_shift and self.training:  # the same shift for a camera's views of one sample
            groups = [views, fut] + ([intent_views] if intent_views is not None else [])
            shifted = random_latent_shift(groups, c.latent_shift, generator)
            views, fut = shifted[0], shifted[1]
            intent_views = shifted[2] if intent_views is not None else None
        return views, fut, intent_views, recon

    def _dreamer_loss(self, views, fut, chunk, state, text, tmask, keep, generator):
        """Rectified noising of the Dreamer's target slots and its x0 prediction. Returns (the clean
        target z0, the prediction, the loss, its action and imagined-view terms)."""
        wf = self.config.future_loss_weight
        z0 = self.processor.dreamer_target(views, fut, chunk, state)
        b = z0.shape[0]
        t = torch.rand(b, generator=generator, device=z0.device)
        eps = torch.randn(z0.shape, generator=generator, device=z0.device)
        m = _mask(DREAM_TARGET, z0)
        tt = t.view(-1, 1, 1, 1, 1)
        z_t = torch.where(m, (1 - tt) * z0 + tt * eps, z0)
        z0_hat = self._dream_x0(z_t, t, text, tmask, z0)
        d_masks = None if keep is None else self.processor.dreamer_action_mask(keep)
        d_terms = self._slot_terms(z0_hat, z0, DREAMER_SLOTS, _DREAM_TARGETS, d_masks)
        dream_action, dream_future = _split(d_terms, ("action",))
        # mean over the target slots (the paper's MSE over them), the imagined views weighted by wf
        dream = (dream_action + wf * dream_future * (len(d_terms) - 1)) / len(d_terms)
        return z0, z0_hat, dream, dream_action, dream_future

    def _training_intent(self, batch, z0, z0_hat, intent_views, text, tmask, generator) -> torch.Tensor:
        """Z_int the Refiner trains on: the Dreamer's preliminary denoising (of an older frame with an
        intent lag), as inference hands it over, or its training-time x0 prediction; then BNI."""
        c = self.config
        if c.refiner_intent == "preliminary":  # the intent inference hands over, not a near-clean one
            with torch.no_grad():
                if batch.get("intent_lag") is None:
                    cond = z0
                else:  # the intent of an older frame, as the runtime's cached intent is (lima.intent_lag)
                    iv = intent_views if "latents" in batch else self.encode(intent_views)
                    cond = self.processor.dreamer_condition(iv, batch["intent_state"])
                z_int = self._denoise(cond, text, tmask, generator, c.dreamer_steps)
        else:
            z_int = z0_hat.detach()
        return self.bridge.inject_boundary_noise(z_int, generator)  # BNI on the conditioning path

    def _refiner_loss(self, batch, views, fut, chunk, z_int, keep, generator):
        """The latent bridge from the intent prior to the execution latent (or an ablation's source).
        Returns (the loss, its action and imagined-view terms, the object read-out's L1 or None)."""
        c = self.config
        x0 = self.processor.refiner_target(views, fut, chunk)
        lag = batch.get("intent_lag")  # (B,) control steps, with LimaConfig.intent_lag
        offset = batch.get("intent_offset")  # (B, 56), relative actions: re-refers the older prior
        r = _mask(REFINE_TARGET, x0)
        if c.refiner_prior == "bridge" and c.objective == "bridge":
            x1 = self.processor.bridge_prior(z_int, views, lag, offset)
            x_t, tb = self.bridge.training_pair(x0, x1, generator, c.bridge_time_power)
        else:  # ablations: Gaussian source (cross-attention variant) or flow matching from the prior
            src = (
                self.processor.bridge_prior(z_int, views, lag, offset)
                if c.objective == "flow_matching"
                else None
            )
            tb = torch.rand(x0.shape[0], generator=generator, device=x0.device) ** c.bridge_time_power
            noise = torch.randn(x0.shape, generator=generator, device=x0.device)
            src = noise if src is None else src
            w = tb.view(-1, 1, 1, 1, 1)
            x_t = (1 - w) * x0 + w * src
        x_t = torch.where(r, x_t, x0)  # the current views are given
        state = self.refiner_state(batch["state"], batch.get("velocity"))
        object_loss = None
        if c.object_aux > 0:
            if "objects" not in batch:
                raise ConfigError(
                    "object_aux needs the episodes' recorded object positions (batch 'objects')"
                )
            teach = None
            if c.object_teacher and self.training:  # the MLP gets the recorded positions, with noise
                teach = taught_objects(batch["objects"], c.object_teacher, generator)
            x0_hat, objects = self.refiner(x_t, tb, z_int, state, return_objects=True, objects=teach)
            target = (batch["objects"] - self.refiner.object_mean) / self.refiner.object_std
            object_loss = F.l1_loss(objects, target)
        else:
            x0_hat = self.refiner(x_t, tb, z_int, state)
        r_masks = None if keep is None else self.processor.refiner_action_mask(keep)
        r_terms = self._slot_terms(x0_hat, x0, REFINER_SLOTS, _REFINE_TARGETS, r_masks)
        refine_action, refine_future = _split(r_terms, _REFINE_ACTIONS)
        n_act = len(r_terms) - 1
        refine = (refine_action * n_act + c.future_loss_weight * refine_future) / len(r_terms)
        return refine, refine_action, refine_future, object_loss

    def losses(self, batch: dict, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        c = self.config
        views, fut, intent_views, recon = self._training_views(batch, generator)
        chunk = batch["action"]  # (B, K, 56) normalized
        pad = batch.get("action_is_pad")  # (B, K) steps past the episode's end
        text, tmask = self.text(batch["instruction"])
        # padded steps past an episode's end (their targets repeat the last action) left out, through
        # the same layout as the chunk, so every copy of a step is weighted alike (the sampler feeds
        # whole slots back, so every copy must be fit, not only their mean)
        keep = None
        if c.pad_mask and pad is not None:
            keep = (~pad).to(chunk.dtype)[..., None].expand(chunk.shape)  # (B, K, 56)
        # the Dreamer learns on the batch's first dreamer_batch samples; the Refiner on all of them
        b, n = chunk.shape[0], c.dreamer_batch or chunk.shape[0]
        z0, z0_hat, dream, dream_action, dream_future = self._dreamer_loss(
            *_first(n, views, fut, chunk, batch["state"], text, tmask, keep), generator
        )
        if n < b:  # the intent's given slots for the whole batch
            z0 = self.processor.dreamer_target(views, fut, chunk, batch["state"])
        z_int = self._training_intent(batch, z0, z0_hat, intent_views, text, tmask, generator)
        refine, refine_action, refine_future, object_loss = self._refiner_loss(
            batch, views, fut, chunk, z_int, keep, generator
        )
        total = dream + c.refine_loss_weight * refine + recon
        parts = {"dream_action": dream_action, "dream_future": dream_future,
                 "refine_action": refine_action, "refine_future": refine_future}  # fmt: skip
        if object_loss is not None:
            total = total + c.object_aux * object_loss
            parts["objects"] = object_loss
        return {"loss": total, "dream": dream.detach(), "refine": refine.detach(), "recon": recon.detach(),
                **{k: v.detach() for k, v in parts.items()}}  # fmt: skip

    def forward(self, batch: dict, generator: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """The training losses (so that DDP wraps it)."""
        return self.losses(batch, generator)

    def set_object_stats(self, mean, std) -> None:
        """The object read-out targets' mean and std (metres): the chunk Refiner's read-out."""
        self.refiner.set_object_stats(mean, std)

    def refiner_state(self, state: torch.Tensor, velocity: torch.Tensor | None) -> torch.Tensor:
        """The Refiner's proprioceptive input: the normalized state (B, 56), and with
        ``velocity_input`` the normalized joint velocities beside it (B, 112)."""
        if not self.config.velocity_input:
            return state
        if velocity is None:
            raise ConfigError("this run's Refiner takes the joint velocities (velocity_input); none given")
        return torch.cat([state, velocity], dim=-1)

    # --- inference -------------------------------------------------------------------------------
    @torch.no_grad()
    def dream(self, views, state, text, tmask, generator=None, steps: int | None = None) -> torch.Tensor:
        """Z_int after a few preliminary denoising steps (Dreamer layout); ``state`` (B, 56) normalized."""
        target = self.processor.dreamer_condition(views, state)
        return self._denoise(target, text, tmask, generator, steps or self.config.dreamer_steps)

    def _denoise(self, target, text, tmask, generator, steps: int) -> torch.Tensor:
        """From noise in the target slots (the given slots taken from ``target``) down in ``steps``."""
        b = target.shape[0]
        m = _mask(DREAM_TARGET, target)
        eps = torch.randn(target.shape, generator=generator, device=target.device)
        z = torch.where(m, eps, target)
        ts = torch.linspace(1.0, 0.0, steps + 1)
        x0 = z
        for t, s in itertools.pairwise(ts):
            x0 = self._dream_x0(z, torch.full((b,), float(t), device=z.device), text, tmask, target)
            if s == 0:  # the last step's prediction is the answer; no state to carry on
                break
            eps_hat = (z - (1 - t) * x0) / t
            z = torch.where(m, (1 - s) * x0 + s * eps_hat, target)
        return x0

    @torch.no_grad()
    def refine(
        self,
        z_int,
        views,
        state,
        generator=None,
        steps: int | None = None,
        lag: torch.Tensor | None = None,
        offset: torch.Tensor | None = None,
        velocity: torch.Tensor | None = None,
        objects: torch.Tensor | None = None,
        return_objects: bool = False,
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """The execution latent (Refiner layout): the bridge from X1, or an ablation's sampler; ``lag``
        (B,) is the intent's age in control steps (None: fresh), ``offset`` (B, 56) re-refers a relative
        prior to the current state (:meth:`LimaProcessor.bridge_prior`); ``velocity`` (B, 56) normalized,
        for a Refiner with ``velocity_input``. A chunk Refiner with an object read-out: ``objects``
        (B, object_dims) metres replace its placing where not NaN (:mod:`lima.held_objects`), and
        ``return_objects`` returns (latent, what the read-out placed, metres)."""
        c = self.config
        readout = isinstance(self.refiner, ChunkRefiner) and c.object_dims
        if (objects is not None or return_objects) and not readout:
            raise ConfigError("objects are read and handed in by a chunk Refiner with object_aux only")
        state = self.refiner_state(state, velocity)
        steps = steps or c.bridge.sampling_steps
        x1 = self.processor.bridge_prior(z_int, views, lag, offset)
        r = _mask(REFINE_TARGET, x1)

        read = None
        if isinstance(self.refiner, ChunkRefiner):  # its view features once for all the steps
            net, read = self.refiner.sampler(x1, z_int, state, objects)
        else:

            def net(x, t):
                return self.refiner(x, t, z_int, state)

        def predict(x_t, t):
            return torch.where(r, net(torch.where(r, x_t, x1), t), x1)

        def answer(z: torch.Tensor):
            if not return_objects:
                return z
            return z, read * self.refiner.object_std + self.refiner.object_mean

        if c.refiner_prior == "bridge" and c.objective == "bridge":
            return answer(self.bridge.sample(x1, predict, steps, generator))
        # ablations: a straight path x_t = (1 - t) x0 + t src from src = Gaussian noise (cross-attention
        # variant) or src = X1 (flow matching), integrated deterministically with x0 prediction
        if c.objective == "flow_matching":
            src = x1
        else:
            src = torch.where(r, torch.randn(x1.shape, generator=generator, device=x1.device), x1)
        x, b = src, x1.shape[0]
        ts = torch.linspace(1.0, 0.0, steps + 1)
        for t, s_ in itertools.pairwise(ts):
            x0_hat = predict(x, torch.full((b,), float(t), device=x.device))
            x = x0_hat + (float(s_) / float(t)) * (x - x0_hat)  # stays on the path through x0_hat
        return answer(x)
