"""A run's checkpoints: the config and weights (safetensors) beside the normalization statistics they
were trained with, the model a config describes, and a frozen tokenizer adopted from another run."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file

from lima.bridge import BridgeConfig
from lima.configuration_lima import LimaConfig, preset
from lima.configuration_regression import RegressionConfig
from lima.errors import CheckpointMismatchError, CheckpointNotFoundError
from lima.modeling_lima import LimaModel
from lima.modeling_regression import LatentRegressionModel
from lima.processor_lima import LimaProcessor
from robots.errors import ConfigError

__all__ = [
    "adopt_tokenizer",
    "build_model",
    "config_from_json",
    "config_to_json",
    "export_checkpoint",
    "load_model",
    "load_weights",
    "resolve_preset",
    "save_checkpoint",
    "save_run_state",
]


def config_to_json(cfg: LimaConfig | RegressionConfig) -> dict:
    return dataclasses.asdict(cfg)


def resolve_preset(name: str) -> LimaConfig | RegressionConfig:
    """A LiMA preset (``tiny``, ``paper``) or the baseline ``regression`` head."""
    return RegressionConfig() if name == "regression" else preset(name)


def build_model(cfg: LimaConfig | RegressionConfig, action_mean, action_std, cameras: int = 3):
    """The model a config describes, with the chunk normalization it is trained and run with."""
    if isinstance(cfg, RegressionConfig):
        return LatentRegressionModel(cfg, action_mean, action_std, cameras)
    return LimaModel(cfg, LimaProcessor(cfg, np.asarray(action_mean), np.asarray(action_std)))


def config_from_json(d: dict) -> LimaConfig | RegressionConfig:
    d = dict(d)
    if d.get("model") == "regression":
        return RegressionConfig(**d)
    # runs saved before these switches existed were trained without them
    d.setdefault("dreamer_state", False)
    d.setdefault("refiner_intent", "training_sample")
    d.setdefault("relative_actions", False)
    d.setdefault("intent_lag", 0)
    d.setdefault("optimizer_lr", 1e-4)  # the default then; the rate a run used is in its history.json
    # the action layout and losses before issue 22: tiled chunks, latent MSE, uniform bridge time
    d.setdefault("action_layout", "tile")
    d.setdefault("pad_mask", False)
    d.setdefault("future_loss_weight", 1.0)
    d.setdefault("bridge_time_power", 1.0)
    d.setdefault("latent_shift", 0)
    d.setdefault("train_batch", 8)
    d["bridge"] = BridgeConfig(**d["bridge"])
    return LimaConfig(**d)


def save_checkpoint(
    run: Path, name: str, model: LimaModel, ema: LimaModel | None, step: int, extra: dict
) -> Path:
    ckpt = run / "checkpoints" / name
    ckpt.mkdir(parents=True, exist_ok=True)

    def tensors(m: LimaModel) -> dict[str, torch.Tensor]:
        return {k: v.detach().cpu().contiguous() for k, v in m.state_dict().items()}

    save_file(tensors(model), str(ckpt / "model.safetensors"))
    if ema is not None:
        save_file(tensors(ema), str(ckpt / "ema.safetensors"))
    (ckpt / "config.json").write_text(json.dumps(config_to_json(model.config), indent=2))
    (ckpt / "state.json").write_text(json.dumps({"step": step, **extra}, indent=2))
    return ckpt


def load_model(ckpt: str | Path, use_ema: bool = True) -> tuple[LimaModel, dict]:
    """A trained model (EMA weights when present) and its saved state (stats, step)."""
    ckpt = Path(ckpt)
    if (ckpt / "checkpoints").is_dir():
        ckpt = ckpt / "checkpoints" / "last"
    if not (ckpt / "config.json").is_file():
        raise CheckpointNotFoundError(
            f"no LiMA checkpoint at {ckpt} (expected config.json and model.safetensors)"
        )
    cfg = config_from_json(json.loads((ckpt / "config.json").read_text()))
    state = json.loads((ckpt / "state.json").read_text())
    model = build_model(
        cfg, np.array(state["action_mean"]), np.array(state["action_std"]), len(state["cameras"])
    )
    weights = ckpt / (
        "ema.safetensors" if use_ema and (ckpt / "ema.safetensors").is_file() else "model.safetensors"
    )
    load_weights(model, load_file(str(weights)))
    model.eval()
    return model, state


def export_checkpoint(run: str | Path, out: str | Path, card: dict | None = None) -> Path:
    """A run's policy as it is shipped: the weights it runs with (EMA when present) with the parameters
    in float16 and the buffers (normalization statistics, latent scale) kept in float32, beside its
    config and state, without the optimizer; ``card`` (how it was trained and measured) goes to
    ``policy.json``. :func:`load_model` reads the folder as it reads a checkpoint: ``load_state_dict``
    casts the half weights back to the model's float32, so inference is unchanged but for rounding."""
    model, state = load_model(run)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    params = {k for k, _ in model.named_parameters()}
    tensors = {k: (v.detach().half() if k in params else v.detach()).cpu().contiguous()
               for k, v in model.state_dict().items()}  # fmt: skip
    save_file(tensors, str(out / "model.safetensors"))
    (out / "config.json").write_text(json.dumps(config_to_json(model.config), indent=2))
    (out / "state.json").write_text(json.dumps(state, indent=2))
    if card is not None:
        (out / "policy.json").write_text(json.dumps(card, indent=2) + "\n")
    return out


# buffers that runs saved before they existed lack; their defaults reproduce the old behaviour
_OPTIONAL_KEYS = {"tokenizer.latent_shift", "tokenizer.latent_scale"}


def load_weights(model: LimaModel, weights: dict[str, torch.Tensor]) -> None:
    missing, unexpected = model.load_state_dict(weights, strict=False)
    if unexpected or set(missing) - _OPTIONAL_KEYS:
        raise CheckpointMismatchError(
            f"checkpoint does not match the model: missing {sorted(set(missing) - _OPTIONAL_KEYS)}, "
            f"unexpected {sorted(unexpected)}"
        )


def adopt_tokenizer(model: LimaModel, source: Path) -> dict:
    """Load the frozen, pretrained tokenizer of the run in ``source`` into ``model``; returns its
    tokenizer record (as saved in ``state.json``) with ``adopted_from`` added."""
    last = source / "checkpoints" / "last"
    if not (last / "state.json").is_file() or not (last / "model.safetensors").is_file():
        raise CheckpointNotFoundError(
            f"tokenizer_from: no LiMA run at {source} (no {last}/model.safetensors)"
        )
    info = json.loads((last / "state.json").read_text()).get("tokenizer", {"frozen": False})
    if not info.get("frozen"):
        raise ConfigError(
            f"tokenizer_from: the run at {source} trained its tokenizer jointly; none is frozen"
        )
    weights = {k.removeprefix("tokenizer."): v for k, v in load_file(str(last / "model.safetensors")).items()
               if k.startswith("tokenizer.")}  # fmt: skip
    try:
        model.tokenizer.load_state_dict(weights)
    except RuntimeError as err:
        raise ConfigError(
            f"tokenizer_from: the tokenizer of {source} does not fit this model: {err}"
        ) from err
    return {**info, "adopted_from": str(source)}


def save_run_state(run: Path, model, ema, opt, step: int, extra: dict, history: list[dict]) -> None:
    """The last checkpoint with the optimizer and the loss history, so a run can resume from it."""
    ckpt = save_checkpoint(run, "last", model, ema, step, extra)
    torch.save(opt.state_dict(), ckpt / "optimizer.pt")
    (run / "history.json").write_text(json.dumps(history))
