"""``lima train``: the LiMA trainer.

AdamW with the paper's learning-rate schedule (linear warm-up to the peak over ``warmup_steps``, linear
decay to 0.3x by ``decay_steps``, then 0.06x constant — the paper's numbers are 1e-4, 2.5K and 40K), an
EMA copy of the weights, mixed precision on GPU, checkpoints as safetensors beside their config and
normalization statistics, a tqdm progress bar with loss and throughput, TensorBoard logs, loss curves
saved as a PNG, resume, and multi-GPU/CPU data parallelism with ``torchrun`` (DDP; gloo on CPU, NCCL on
GPU). Bad data fails before the first step (the dataset checks it).
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch.utils.data import DataLoader

from lima.batching import action_stats as output_stats
from lima.batching import collate, input_stats
from lima.bridge import BridgeConfig
from lima.configuration_lima import LimaConfig, preset
from lima.configuration_regression import RegressionConfig
from lima.intent_lag import LaggedIntentWindows
from lima.latent_cache import (
    LatentCache,
    LatentWindows,
    freeze,
    link_cache_file,
    pretrain_tokenizer,
    standardized_cache,
)
from lima.modeling_lima import LimaModel
from lima.modeling_regression import LatentRegressionModel
from lima.processor_lima import LimaProcessor
from recorder.dataset import EpisodeDataset, WindowConfig


@dataclass(frozen=True)
class TrainConfig:
    steps: int = 2000  # optimizer steps
    batch_size: int | None = None  # None: the model preset's ``LimaConfig.train_batch``
    peak_lr: float | None = None  # None: the model preset's ``LimaConfig.optimizer_lr``
    warmup_steps: int = 2500  # linear warm-up (paper: 2.5K)
    decay_steps: int = 40_000  # reach 0.3x here (paper: 40K), then 0.06x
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

    def __post_init__(self) -> None:
        if self.tokenizer_steps < 0:
            raise ValueError(f"TrainConfig.tokenizer_steps must be >= 0, got {self.tokenizer_steps}")
        for name in ("steps", "batch_size", "log_every", "checkpoint_every", "tokenizer_batch"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.peak_lr is not None and not self.peak_lr > 0:
            raise ValueError(f"TrainConfig.peak_lr must be > 0, got {self.peak_lr}")
        if self.max_minutes is not None and not self.max_minutes > 0:
            raise ValueError(f"TrainConfig.max_minutes must be > 0 or None, got {self.max_minutes}")
        if self.schedule not in ("paper", "budget"):
            raise ValueError(f"TrainConfig.schedule must be 'paper' or 'budget', got {self.schedule!r}")
        if self.schedule == "budget" and self.max_minutes is None:
            raise ValueError("TrainConfig.schedule = 'budget' anneals over max_minutes; set max_minutes")
        if self.tokenizer_from is not None and self.joint_tokenizer:
            raise ValueError(
                f"TrainConfig.tokenizer_from = {self.tokenizer_from!r} adopts a frozen tokenizer; "
                "it cannot be combined with joint_tokenizer=True"
            )


def lr_at(step: int, tc: TrainConfig, budget_used: float | None = None) -> float:
    """The paper's schedule: warm-up, linear decay to 0.3x by decay_steps, then 0.06x; with
    ``tc.schedule == "budget"``, after the warm-up a cosine to 0.06x over ``budget_used`` (0..1, the
    fraction of the wall-clock budget spent)."""
    if tc.peak_lr is None:
        raise ValueError("lr_at needs TrainConfig.peak_lr; train() sets it from the preset's optimizer_lr")
    if step < tc.warmup_steps:
        return tc.peak_lr * (step + 1) / tc.warmup_steps
    if tc.schedule == "budget":
        if budget_used is None:
            raise ValueError("the 'budget' schedule needs the fraction of the wall-clock budget spent")
        f = min(max(budget_used, 0.0), 1.0)
        return tc.peak_lr * (0.06 + 0.94 * 0.5 * (1.0 + math.cos(math.pi * f)))
    if step < tc.decay_steps:
        frac = (step - tc.warmup_steps) / max(1, tc.decay_steps - tc.warmup_steps)
        return tc.peak_lr * (1.0 - 0.7 * frac)
    return tc.peak_lr * 0.06


def _config_to_json(cfg: LimaConfig) -> dict:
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
    (ckpt / "config.json").write_text(json.dumps(_config_to_json(model.config), indent=2))
    (ckpt / "state.json").write_text(json.dumps({"step": step, **extra}, indent=2))
    return ckpt


def load_model(ckpt: str | Path, use_ema: bool = True) -> tuple[LimaModel, dict]:
    """A trained model (EMA weights when present) and its saved state (stats, step)."""
    ckpt = Path(ckpt)
    if (ckpt / "checkpoints").is_dir():
        ckpt = ckpt / "checkpoints" / "last"
    if not (ckpt / "config.json").is_file():
        raise FileNotFoundError(f"no LiMA checkpoint at {ckpt} (expected config.json and model.safetensors)")
    cfg = config_from_json(json.loads((ckpt / "config.json").read_text()))
    state = json.loads((ckpt / "state.json").read_text())
    model = build_model(
        cfg, np.array(state["action_mean"]), np.array(state["action_std"]), len(state["cameras"])
    )
    weights = ckpt / (
        "ema.safetensors" if use_ema and (ckpt / "ema.safetensors").is_file() else "model.safetensors"
    )
    _load_weights(model, load_file(str(weights)))
    model.eval()
    return model, state


# buffers that runs saved before they existed lack; their defaults reproduce the old behaviour
_OPTIONAL_KEYS = {"tokenizer.latent_shift", "tokenizer.latent_scale"}


def _load_weights(model: LimaModel, weights: dict[str, torch.Tensor]) -> None:
    missing, unexpected = model.load_state_dict(weights, strict=False)
    if unexpected or set(missing) - _OPTIONAL_KEYS:
        raise RuntimeError(
            f"checkpoint does not match the model: missing {sorted(set(missing) - _OPTIONAL_KEYS)}, "
            f"unexpected {sorted(unexpected)}"
        )


def _plot(history: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    steps = [h["step"] for h in history]
    for key in ("loss", "dream", "refine", "recon"):
        if any(h.get(key, 0) > 0 for h in history):  # recon is 0 with a frozen tokenizer
            ax.plot(steps, [h.get(key, 0) for h in history], label=key)
    ax.set_yscale("log")
    ax.set_xlabel("step")
    ax.legend()
    ax.set_title("LiMA training losses")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def train(
    data: str | Path,
    out: str | Path,
    config: LimaConfig | str = "tiny",
    train_config: TrainConfig | None = None,
    resume: bool = False,
    progress: bool = True,
) -> Path:
    """Train on the episodes in ``data``; writes checkpoints, logs and curves into ``out``."""
    tc = train_config or TrainConfig()
    cfg = resolve_preset(config) if isinstance(config, str) else config
    if tc.peak_lr is None:  # the learning rate that suits the model's size
        tc = dataclasses.replace(tc, peak_lr=cfg.optimizer_lr)
    if tc.batch_size is None:
        tc = dataclasses.replace(tc, batch_size=cfg.train_batch)
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    rank = 0
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if distributed:
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
        rank = torch.distributed.get_rank()
        if device.type == "cuda":
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    torch.manual_seed(tc.seed + rank)
    window = WindowConfig(chunk=cfg.chunk, future_offsets=(cfg.chunk,), image_size=cfg.image_size)
    dataset = EpisodeDataset(data, window)
    run = Path(out)
    run.mkdir(parents=True, exist_ok=True)
    action_stats = output_stats(dataset, cfg.chunk, cfg.relative_actions)
    state_stats = input_stats(dataset)
    if isinstance(cfg, RegressionConfig) and cfg.object_aux > 0 and not cfg.object_dims:
        if not dataset.object_dims:
            raise ValueError(f"{data}: object_aux needs episodes with recorded object poses (simulation)")
        cfg = cfg.replace(object_dims=dataset.object_dims)
    model = build_model(cfg, action_stats.mean, action_stats.std, len(dataset.cameras)).to(device)
    if getattr(cfg, "object_dims", 0):  # a resumed run's saved statistics replace these
        objects = np.concatenate([ep["objects"] for ep in dataset.episodes])
        model.set_object_stats(objects.mean(0), objects.std(0))
    if isinstance(cfg, RegressionConfig) and tc.joint_tokenizer:
        raise ValueError("the regression head trains on a frozen tokenizer's latents, not joint_tokenizer")
    deadline = None if tc.max_minutes is None else time.monotonic() + 60.0 * tc.max_minutes
    start = 0
    history: list[dict] = []
    last = run / "checkpoints" / "last"
    resumed = resume and (last / "model.safetensors").is_file()
    saved_state = json.loads((last / "state.json").read_text()) if resumed else {}
    if resumed:
        _load_weights(model, load_file(str(last / "model.safetensors")))
        start = saved_state["step"]
        if (run / "history.json").is_file():
            history = json.loads((run / "history.json").read_text())
    tok_info = saved_state.get("tokenizer", {"frozen": False})
    if resumed and tok_info["frozen"] == tc.joint_tokenizer:
        raise ValueError(
            f"{run}: cannot resume with joint_tokenizer={tc.joint_tokenizer}; its tokenizer: {tok_info}"
        )
    shared_cache: Path | None = None
    if tc.tokenizer_from is not None and not resumed:
        tok_info = adopt_tokenizer(model, Path(tc.tokenizer_from))
        shared_cache = Path(tc.tokenizer_from) / "latent_cache.pt"
    if not tc.joint_tokenizer and not tok_info["frozen"]:
        tok_history = pretrain_tokenizer(
            model.tokenizer, dataset, tc.tokenizer_steps, tc.tokenizer_batch, tc.tokenizer_lr, tc.seed,
            progress=progress and rank == 0, deadline=deadline,
        )  # fmt: skip
        (run / "tokenizer_history.json").write_text(json.dumps(tok_history))
        recon = [h["recon"] for h in tok_history]
        tok_info = {"frozen": True, "pretrain_steps": len(tok_history),
                    "recon_first": recon[0] if recon else None,
                    "recon_last": recon[-1] if recon else None}  # fmt: skip
    if tok_info["frozen"]:
        freeze(model.tokenizer)
    opt = torch.optim.AdamW(
        [p for p in model.parameters() if p.requires_grad], lr=tc.peak_lr, weight_decay=tc.weight_decay
    )
    if resumed and (last / "optimizer.pt").is_file():
        opt.load_state_dict(torch.load(last / "optimizer.pt", weights_only=True))
    train_model = model
    if distributed:  # DDP copies rank 0's weights and buffers (the pretrained tokenizer too) to every rank
        ids = [device.index] if device.type == "cuda" else None
        train_model = torch.nn.parallel.DistributedDataParallel(model, device_ids=ids)
    windows: torch.utils.data.Dataset = dataset
    workers = tc.num_workers
    if tok_info["frozen"]:  # every view encoded once; items are cheap, so no worker processes
        tok = model.tokenizer  # a resumed run keeps its saved standardization
        show = progress and rank == 0
        cache_file = run / "latent_cache.pt"
        cache = None
        if resumed and tc.cache_on_disk:  # the key includes the saved standardization
            cache = LatentCache.load(cache_file, LatentCache.key(tok, dataset))
        if shared_cache is not None:  # the adopted tokenizer's views, if they are of this data
            cache = LatentCache.load(shared_cache, LatentCache.key(tok, dataset))
            if cache is not None and tc.cache_on_disk and rank == 0:
                link_cache_file(shared_cache, cache_file)
        if cache is None:
            if resumed or shared_cache is not None:  # the standardization comes with the tokenizer
                # episodes the adopted tokenizer's (or this run's) saved cache holds are copied, not
                # encoded again: a DAgger round's folder is the demonstrations plus its corrections
                reuse = None
                for src in (shared_cache, cache_file if resumed else None):
                    if src is not None and reuse is None:
                        reuse = LatentCache.load_reusable(src, tok)
                cache = LatentCache(tok, dataset, progress=show, reuse=reuse)
                del reuse
            else:
                cache = standardized_cache(tok, dataset, show)
            if tc.cache_on_disk and rank == 0:
                cache.save(cache_file, LatentCache.key(tok, dataset))
        windows, workers = LatentWindows(dataset, cache), 0
    if cfg.intent_lag:
        if tok_info["frozen"]:

            def views_at(e: int, t: int) -> dict:
                return {c: cache.get(c, e, t) for c in dataset.cameras}
        else:

            def views_at(e: int, t: int) -> dict:
                return {c: dataset.view(e, c, t) for c in dataset.cameras}

        windows = LaggedIntentWindows(windows, dataset, cfg.intent_lag, views_at)
    ema = copy.deepcopy(model).eval()
    if resumed and (last / "ema.safetensors").is_file():
        _load_weights(ema, load_file(str(last / "ema.safetensors")))
    for p in ema.parameters():
        p.requires_grad_(False)
    sampler = torch.utils.data.DistributedSampler(windows, seed=tc.seed) if distributed else None
    g = torch.Generator().manual_seed(tc.seed)
    loader = DataLoader(
        windows,
        batch_size=tc.batch_size,
        shuffle=sampler is None,
        sampler=sampler,
        num_workers=workers,
        collate_fn=functools.partial(
            collate,
            dataset=dataset,
            action_stats=action_stats,
            relative=cfg.relative_actions,
            state_stats=state_stats,
        ),
        drop_last=len(dataset) >= tc.batch_size,
        generator=g,
        persistent_workers=workers > 0,
    )
    writer = None
    if rank == 0:
        from torch.utils.tensorboard import SummaryWriter

        writer = SummaryWriter(str(run / "tensorboard"))
    extra = {
        "action_mean": action_stats.mean.tolist(),  # of the relative chunks with relative_actions
        "action_std": action_stats.std.tolist(),
        "state_mean": state_stats.mean.tolist(),
        "state_std": state_stats.std.tolist(),
        "cameras": list(dataset.cameras),
        "data": str(data),
        "tokenizer": tok_info,
        "fps": _data_fps(dataset),  # the control rate the chunks were recorded at (intent lag)
    }
    from tqdm import tqdm

    if deadline is not None and not tc.budget_includes_setup:  # the budget starts with the first step
        deadline = time.monotonic() + 60.0 * tc.max_minutes  # type: ignore[operator]
    t_loop = time.monotonic()

    def budget_used() -> float | None:  # the fraction of the training budget left behind, for "budget"
        if deadline is None:
            return None
        return (time.monotonic() - t_loop) / max(deadline - t_loop, 1e-9)

    bar = tqdm(total=tc.steps, initial=start, disable=not (progress and rank == 0), desc="lima train")
    amp = device.type == "cuda"
    step, t_last, seen = start, time.perf_counter(), 0
    gen = torch.Generator(device=device.type).manual_seed(tc.seed + 1000 * rank + start)
    epoch = 0
    out_of_time = False
    while step < tc.steps and not out_of_time:
        if sampler is not None:
            sampler.set_epoch(epoch)
        for batch in loader:
            if step >= tc.steps or out_of_time:
                break
            batch = {k: ({c: v.to(device) for c, v in x.items()} if isinstance(x, dict) else x.to(device)
                         if torch.is_tensor(x) else x) for k, x in batch.items()}  # fmt: skip
            for group in opt.param_groups:
                group["lr"] = lr_at(step, tc, budget_used())
            with torch.autocast(device.type, dtype=torch.bfloat16, enabled=amp):
                losses = train_model(batch, gen)  # forward = losses; through DDP when distributed
            opt.zero_grad(set_to_none=True)
            losses["loss"].backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
            opt.step()
            decay = min(tc.ema_decay, (1 + step) / (10 + step))
            with torch.no_grad():
                for pe, pm in zip(ema.parameters(), model.parameters(), strict=True):
                    pe.lerp_(pm, 1 - decay)
            step += 1
            seen += batch["action"].shape[0]
            if deadline is not None:
                flag = torch.tensor([float(time.monotonic() > deadline)])
                if distributed:  # every rank stops at the same step, or DDP would hang
                    torch.distributed.broadcast(flag, src=0)
                out_of_time = bool(flag.item())
            if rank == 0 and (step % tc.log_every == 0 or step == tc.steps or out_of_time):
                rate = seen / (time.perf_counter() - t_last)
                t_last, seen = time.perf_counter(), 0
                rec = {k: float(v.detach()) for k, v in losses.items()}
                rec |= {"step": step, "lr": lr_at(step - 1, tc, budget_used()), "samples_per_s": rate}
                history.append(rec)
                for k, v in rec.items():
                    if k != "step":
                        writer.add_scalar(f"train/{k}", v, step)  # type: ignore[union-attr]
                bar.set_postfix(loss=f"{rec['loss']:.4f}", samples_s=f"{rate:.1f}")
            bar.update(1)
            if rank == 0 and (step % tc.checkpoint_every == 0 or step == tc.steps):
                _save_all(run, model, ema, opt, step, extra, history)
        epoch += 1
    bar.close()
    if rank == 0:
        _save_all(run, model, ema, opt, step, extra, history)
        if history:
            _plot(history, run / "loss_curves.png")
        writer.close()  # type: ignore[union-attr]
    if distributed:
        torch.distributed.destroy_process_group()
    return run


def adopt_tokenizer(model: LimaModel, source: Path) -> dict:
    """Load the frozen, pretrained tokenizer of the run in ``source`` into ``model``; returns its
    tokenizer record (as saved in ``state.json``) with ``adopted_from`` added."""
    last = source / "checkpoints" / "last"
    if not (last / "state.json").is_file() or not (last / "model.safetensors").is_file():
        raise FileNotFoundError(f"tokenizer_from: no LiMA run at {source} (no {last}/model.safetensors)")
    info = json.loads((last / "state.json").read_text()).get("tokenizer", {"frozen": False})
    if not info.get("frozen"):
        raise ValueError(f"tokenizer_from: the run at {source} trained its tokenizer jointly; none is frozen")
    weights = {k.removeprefix("tokenizer."): v for k, v in load_file(str(last / "model.safetensors")).items()
               if k.startswith("tokenizer.")}  # fmt: skip
    try:
        model.tokenizer.load_state_dict(weights)
    except RuntimeError as err:
        raise ValueError(f"tokenizer_from: the tokenizer of {source} does not fit this model: {err}") from err
    return {**info, "adopted_from": str(source)}


def _data_fps(dataset: EpisodeDataset) -> float:
    rates = sorted({ep["fps"] for ep in dataset.episodes})
    if len(rates) != 1:
        raise ValueError(f"{dataset.directory}: episodes recorded at different rates {rates} fps")
    return rates[0]


def _save_all(run: Path, model, ema, opt, step: int, extra: dict, history: list[dict]) -> None:
    ckpt = save_checkpoint(run, "last", model, ema, step, extra)
    torch.save(opt.state_dict(), ckpt / "optimizer.pt")
    (run / "history.json").write_text(json.dumps(history))
