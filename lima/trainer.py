"""``lima train``: the LiMA trainer, in its phases.

1. :func:`setup_run`: the data, the model and its normalization, the optimizer, a resumed state.
2. :func:`prepare_tokenizer`: adopt another run's frozen tokenizer, or pretrain this one's and freeze it.
3. :func:`training_windows`: with a frozen tokenizer, every recorded view encoded once (the latent cache).
4. :func:`update_policy`: one optimizer step and the EMA (as LeRobot keeps it apart from the loop).
5. :func:`train`: the loop, logging (tqdm, TensorBoard, ``history.json``) and checkpoints.

An EMA copy of the weights, mixed precision on GPU, safetensors checkpoints beside their config and
statistics, a loss-curve PNG, resume, and data parallelism with ``torchrun`` (DDP; gloo on CPU, NCCL on
GPU). Bad data fails before the first step (the dataset checks it). The schedule: :mod:`lima.train_config`.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch
from safetensors.torch import load_file
from torch.utils.data import DataLoader

from lima.batching import action_stats as output_stats
from lima.batching import collate, input_stats, velocity_stats
from lima.checkpoint import (
    adopt_tokenizer,
    build_model,
    load_model,
    load_weights,
    resolve_preset,
    save_run_state,
)
from lima.configuration_lima import LimaConfig
from lima.configuration_regression import RegressionConfig
from lima.episode_weights import window_weights
from lima.intent_lag import LaggedIntentWindows
from lima.latent_cache import (
    LatentCache,
    LatentWindows,
    freeze,
    link_cache_file,
    pretrain_tokenizer,
    standardized_cache,
)
from lima.object_targets import add_wrist_offsets
from lima.train_config import TrainConfig, lr_at
from recorder.dataset import EpisodeDataset, NormStats, WindowConfig
from robots.errors import ConfigError

__all__ = [
    "TrainConfig",
    "TrainRun",
    "load_model",
    "lr_at",
    "prepare_tokenizer",
    "resolve_preset",
    "setup_run",
    "train",
    "training_loader",
    "training_windows",
    "update_policy",
]


@dataclass
class TrainRun:
    """Everything one training run holds between its phases."""

    folder: Path
    data: Path
    cfg: LimaConfig | RegressionConfig
    tc: TrainConfig
    dataset: EpisodeDataset
    model: torch.nn.Module
    device: torch.device
    action_stats: NormStats  # the chunks' normalization (of ``action - state`` with relative actions)
    state_stats: NormStats
    velocity_stats: NormStats | None = None  # the velocity input's normalization (None: no such input)
    opt: torch.optim.Optimizer | None = None
    rank: int = 0
    distributed: bool = False
    start: int = 0  # the step a resumed run continues from
    resumed: bool = False
    history: list[dict] = field(default_factory=list)
    tokenizer: dict = field(default_factory=lambda: {"frozen": False})  # its record in state.json
    extra: dict = field(default_factory=dict)  # statistics and facts saved beside each checkpoint
    draw_weights: np.ndarray | None = None  # per window (``dataset.index``), from ``tc.episode_weights``

    @property
    def last(self) -> Path:
        return self.folder / "checkpoints" / "last"

    @property
    def main_process(self) -> bool:
        return self.rank == 0


def _resolve(cfg: LimaConfig | RegressionConfig, tc: TrainConfig) -> TrainConfig:
    """The model preset's learning rate and batch where the training config leaves them open."""
    if tc.peak_lr is None:
        tc = dataclasses.replace(tc, peak_lr=cfg.optimizer_lr)
    if tc.batch_size is None:
        tc = dataclasses.replace(tc, batch_size=cfg.train_batch)
    return tc


def _devices(seed: int) -> tuple[torch.device, int, bool]:
    """The device, this process's rank and whether it is one of several (``torchrun``)."""
    distributed = int(os.environ.get("WORLD_SIZE", "1")) > 1
    rank = 0
    device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if distributed:
        torch.distributed.init_process_group("nccl" if device.type == "cuda" else "gloo")
        rank = torch.distributed.get_rank()
        if device.type == "cuda":
            device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
    torch.manual_seed(seed + rank)
    return device, rank, distributed


def _with_object_readout(cfg, dataset: EpisodeDataset, data: Path):
    """A config with ``object_aux`` gets the data's object coordinates (the read-out's size)."""
    if not (getattr(cfg, "object_aux", 0) > 0 and not cfg.object_dims):
        return cfg
    if not dataset.object_dims:
        raise ConfigError(f"{data}: object_aux needs episodes with recorded object poses (simulation)")
    return cfg.replace(object_dims=dataset.object_dims)


def setup_run(
    data: str | Path, out: str | Path, cfg: LimaConfig | RegressionConfig, tc: TrainConfig, resume: bool
) -> TrainRun:
    """Phase 1: read and check the data, build the model with its normalization, the optimizer, and
    load the last checkpoint of a resumed run."""
    tc = _resolve(cfg, tc)
    if isinstance(cfg, RegressionConfig) and tc.joint_tokenizer:
        raise ConfigError("the regression head trains on a frozen tokenizer's latents, not joint_tokenizer")
    device, rank, distributed = _devices(tc.seed)
    window = WindowConfig(chunk=cfg.chunk, future_offsets=(cfg.chunk,), image_size=cfg.image_size)
    dataset = EpisodeDataset(data, window)
    draw_weights = None
    if tc.episode_weights:  # checked before any encoding or training: a typo fails at once
        if distributed:
            raise ConfigError("TrainConfig.episode_weights is not supported with torchrun (data parallel)")
        paths = [ep["path"] for ep in dataset.episodes]
        draw_weights = window_weights(paths, dataset.index, tc.episode_weights)
    folder = Path(out)
    folder.mkdir(parents=True, exist_ok=True)
    if getattr(cfg, "object_offsets", False):
        add_wrist_offsets(dataset)  # before the read-out's size and statistics
    cfg = _with_object_readout(cfg, dataset, Path(data))
    action_stats = output_stats(dataset, cfg.chunk, cfg.relative_actions)
    state_stats = input_stats(dataset)
    vel_stats = velocity_stats(dataset) if getattr(cfg, "velocity_input", False) else None
    model = build_model(cfg, action_stats.mean, action_stats.std, len(dataset.cameras)).to(device)
    if getattr(cfg, "object_dims", 0):  # a resumed run's saved statistics replace these
        objects = np.concatenate([ep["objects"] for ep in dataset.episodes])
        model.set_object_stats(objects.mean(0), objects.std(0))
    run = TrainRun(folder=folder, data=Path(data), cfg=cfg, tc=tc, dataset=dataset, model=model,
                   device=device, action_stats=action_stats, state_stats=state_stats,
                   velocity_stats=vel_stats, rank=rank, distributed=distributed,
                   draw_weights=draw_weights)  # fmt: skip
    run.extra = {
        "action_mean": action_stats.mean.tolist(),  # of the relative chunks with relative_actions
        "action_std": action_stats.std.tolist(),
        "state_mean": state_stats.mean.tolist(),
        "state_std": state_stats.std.tolist(),
        **({} if vel_stats is None else {"velocity_std": vel_stats.std.tolist()}),
        "cameras": list(dataset.cameras),
        "data": str(data),
        "fps": _data_fps(dataset),  # the control rate the chunks were recorded at (intent lag)
        **({"episode_weights": [list(e) for e in tc.episode_weights]} if tc.episode_weights else {}),
    }
    run.resumed = resume and (run.last / "model.safetensors").is_file()
    if run.resumed:
        saved = json.loads((run.last / "state.json").read_text())
        load_weights(model, load_file(str(run.last / "model.safetensors")))
        run.start, run.tokenizer = saved["step"], saved.get("tokenizer", {"frozen": False})
        if (folder / "history.json").is_file():
            run.history = json.loads((folder / "history.json").read_text())
        if run.tokenizer["frozen"] == tc.joint_tokenizer:
            raise ConfigError(f"{folder}: cannot resume with joint_tokenizer={tc.joint_tokenizer}; "
                             f"its tokenizer: {run.tokenizer}")  # fmt: skip
    return run


def prepare_tokenizer(run: TrainRun, deadline: float | None, progress: bool) -> Path | None:
    """Phase 2: the visual tokenizer adopted from ``tc.tokenizer_from`` or pretrained alone on the
    recorded frames, then frozen (unless it trains jointly). Returns the adopted run's saved latent
    cache, if any, for phase 3."""
    tc, model = run.tc, run.model
    shared_cache = None
    if tc.tokenizer_from is not None and not run.resumed:
        run.tokenizer = adopt_tokenizer(model, Path(tc.tokenizer_from))
        shared_cache = Path(tc.tokenizer_from) / "latent_cache.pt"
    if not tc.joint_tokenizer and not run.tokenizer["frozen"]:
        history = pretrain_tokenizer(
            model.tokenizer, run.dataset, tc.tokenizer_steps, tc.tokenizer_batch, tc.tokenizer_lr, tc.seed,
            progress=progress and run.main_process, deadline=deadline,
        )  # fmt: skip
        (run.folder / "tokenizer_history.json").write_text(json.dumps(history))
        recon = [h["recon"] for h in history]
        run.tokenizer = {"frozen": True, "pretrain_steps": len(history),
                         "recon_first": recon[0] if recon else None,
                         "recon_last": recon[-1] if recon else None}  # fmt: skip
    if run.tokenizer["frozen"]:
        freeze(model.tokenizer)
    return shared_cache


def _latent_cache(run: TrainRun, shared_cache: Path | None, progress: bool) -> LatentCache:
    """The frozen tokenizer's encoding of every recorded view: loaded where a saved one has the same
    key (this run's, when resumed, or the adopted run's), else encoded (copying the rows a saved cache
    of the same tokenizer already holds: a DAgger round's folder is the demonstrations plus its
    corrections) and saved."""
    tok, dataset, tc = run.model.tokenizer, run.dataset, run.tc
    cache_file = run.folder / "latent_cache.pt"
    cache = None
    if run.resumed and tc.cache_on_disk:  # the key includes the saved standardization
        cache = LatentCache.load(cache_file, LatentCache.key(tok, dataset))
    if shared_cache is not None:
        cache = LatentCache.load(shared_cache, LatentCache.key(tok, dataset))
        if cache is not None and tc.cache_on_disk and run.main_process:
            link_cache_file(shared_cache, cache_file)
    if cache is not None:
        return cache
    if run.resumed or shared_cache is not None:  # the standardization comes with the tokenizer
        reuse = None
        for src in (shared_cache, cache_file if run.resumed else None):
            if src is not None and reuse is None:
                reuse = LatentCache.load_reusable(src, tok)
        cache = LatentCache(tok, dataset, progress=progress, reuse=reuse)
    else:
        cache = standardized_cache(tok, dataset, progress)
    if tc.cache_on_disk and run.main_process:
        cache.save(cache_file, LatentCache.key(tok, dataset))
    return cache


def training_windows(
    run: TrainRun, shared_cache: Path | None, progress: bool
) -> tuple[torch.utils.data.Dataset, int]:
    """Phase 3: the items the loader draws and its worker count. With a frozen tokenizer the views are
    cached latents (cheap items, so no worker processes); with an intent lag each item also carries
    the older frame its intent is computed from."""
    dataset, workers = run.dataset, run.tc.num_workers
    windows: torch.utils.data.Dataset = dataset
    if run.tokenizer["frozen"]:
        cache = _latent_cache(run, shared_cache, progress and run.main_process)
        windows, workers = LatentWindows(dataset, cache), 0

        def views_at(e: int, t: int) -> dict:
            return {c: cache.get(c, e, t) for c in dataset.cameras}
    else:

        def views_at(e: int, t: int) -> dict:
            return {c: dataset.view(e, c, t) for c in dataset.cameras}

    if run.cfg.intent_lag:
        windows = LaggedIntentWindows(windows, dataset, run.cfg.intent_lag, views_at)
    return windows, workers


def training_loader(run: TrainRun, windows, workers: int):
    """The DataLoader over ``windows`` and the distributed sampler whose epoch the loop sets (None on
    one process). With ``TrainConfig.episode_weights`` windows are drawn with replacement in
    proportion to their episode's weight, ``len(windows)`` per epoch."""
    sampler = torch.utils.data.DistributedSampler(windows, seed=run.tc.seed) if run.distributed else None
    draw = None
    if run.draw_weights is not None:
        if len(run.draw_weights) != len(windows):
            raise ConfigError(f"episode weights: {len(run.draw_weights)} weights for {len(windows)} windows")
        draw = torch.utils.data.WeightedRandomSampler(
            torch.as_tensor(run.draw_weights, dtype=torch.double), num_samples=len(windows), replacement=True,
            generator=torch.Generator().manual_seed(run.tc.seed),
        )  # fmt: skip
    collate_fn = functools.partial(
        collate, dataset=run.dataset, action_stats=run.action_stats, relative=run.cfg.relative_actions,
        state_stats=run.state_stats, velocity_stats=run.velocity_stats,
    )  # fmt: skip
    loader = DataLoader(
        windows,
        batch_size=run.tc.batch_size,
        shuffle=sampler is None and draw is None,
        sampler=sampler if draw is None else draw,
        num_workers=workers,
        collate_fn=collate_fn,
        drop_last=len(run.dataset) >= run.tc.batch_size,
        generator=torch.Generator().manual_seed(run.tc.seed),
        persistent_workers=workers > 0,
    )
    return loader, sampler


def _to_device(batch: dict, device: torch.device) -> dict:
    def move(x: Any) -> Any:
        if isinstance(x, dict):
            return {c: v.to(device) for c, v in x.items()}
        return x.to(device) if torch.is_tensor(x) else x

    return {k: move(x) for k, x in batch.items()}


def update_policy(
    train_model: torch.nn.Module,
    model: torch.nn.Module,
    ema: torch.nn.Module,
    opt: torch.optim.Optimizer,
    batch: dict,
    lr: float,
    step: int,
    tc: TrainConfig,
    generator: torch.Generator,
) -> dict[str, torch.Tensor]:
    """Phase 4: one optimizer step at learning rate ``lr`` on ``batch`` (already on the device), the
    gradient clipped, then the EMA moved; returns the losses. ``train_model`` is ``model`` or its DDP
    wrapper."""
    for group in opt.param_groups:
        group["lr"] = lr
    amp = next(model.parameters()).device.type == "cuda"
    with torch.autocast("cuda" if amp else "cpu", dtype=torch.bfloat16, enabled=amp):
        losses = train_model(batch, generator)  # forward = losses; through DDP when distributed
    opt.zero_grad(set_to_none=True)
    losses["loss"].backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), tc.grad_clip)
    opt.step()
    decay = min(tc.ema_decay, (1 + step) / (10 + step))
    with torch.no_grad():
        for pe, pm in zip(ema.parameters(), model.parameters(), strict=True):
            pe.lerp_(pm, 1 - decay)
    return losses


def _ema_of(run: TrainRun) -> torch.nn.Module:
    ema = copy.deepcopy(run.model).eval()
    if run.resumed and (run.last / "ema.safetensors").is_file():
        load_weights(ema, load_file(str(run.last / "ema.safetensors")))
    for p in ema.parameters():
        p.requires_grad_(False)
    return ema


def _optimizer(run: TrainRun) -> torch.optim.Optimizer:
    params = [p for p in run.model.parameters() if p.requires_grad]
    opt = torch.optim.AdamW(params, lr=run.tc.peak_lr, weight_decay=run.tc.weight_decay)
    if run.resumed and (run.last / "optimizer.pt").is_file():
        opt.load_state_dict(torch.load(run.last / "optimizer.pt", weights_only=True))
    return opt


class _Clock:
    """The wall-clock budget: the deadline, and the fraction of it spent (the "budget" schedule)."""

    def __init__(self, minutes: float | None):
        self.minutes = minutes
        self.t0 = time.monotonic()
        self.deadline = None if minutes is None else self.t0 + 60.0 * minutes

    def start_loop(self, restart_budget: bool) -> None:
        """The first optimizer step is now: the schedule anneals over what is left of the budget, or
        (``restart_budget``) the whole budget starts here, set-up left out of it."""
        self.t0 = time.monotonic()
        if restart_budget and self.minutes is not None:
            self.deadline = self.t0 + 60.0 * self.minutes

    def used(self) -> float | None:
        if self.deadline is None:
            return None
        return (time.monotonic() - self.t0) / max(self.deadline - self.t0, 1e-9)

    def out_of_time(self, distributed: bool) -> bool:
        if self.deadline is None:
            return False
        flag = torch.tensor([float(time.monotonic() > self.deadline)])
        if distributed:  # every rank stops at the same step, or DDP would hang
            torch.distributed.broadcast(flag, src=0)
        return bool(flag.item())


class _Log:
    """Throughput, ``history``, TensorBoard and the progress bar of the main process."""

    def __init__(self, run: TrainRun, progress: bool):
        from tqdm import tqdm

        self.run, self.seen, self.t_last = run, 0, time.perf_counter()
        self.writer = None
        if run.main_process:
            from torch.utils.tensorboard import SummaryWriter

            self.writer = SummaryWriter(str(run.folder / "tensorboard"))
        self.bar = tqdm(total=run.tc.steps, initial=run.start, disable=not (progress and run.main_process),
                        desc="lima train")  # fmt: skip

    def step(self, step: int, losses: dict, samples: int, lr: float, last: bool) -> None:
        self.seen += samples
        if self.writer is not None and (step % self.run.tc.log_every == 0 or last):
            rate = self.seen / (time.perf_counter() - self.t_last)
            self.t_last, self.seen = time.perf_counter(), 0
            rec = {k: float(v.detach()) for k, v in losses.items()}
            rec |= {"step": step, "lr": lr, "samples_per_s": rate}
            self.run.history.append(rec)
            for k, v in rec.items():
                if k != "step":
                    self.writer.add_scalar(f"train/{k}", v, step)
            self.bar.set_postfix(loss=f"{rec['loss']:.4f}", samples_s=f"{rate:.1f}")
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()
        if self.writer is not None:
            self.writer.close()


def train(
    data: str | Path,
    out: str | Path,
    config: LimaConfig | RegressionConfig | str = "tiny",
    train_config: TrainConfig | None = None,
    resume: bool = False,
    progress: bool = True,
) -> Path:
    """Train on the episodes in ``data``; writes checkpoints, logs and curves into ``out``."""
    cfg = resolve_preset(config) if isinstance(config, str) else config
    tc = train_config or TrainConfig()
    clock = _Clock(tc.max_minutes)
    run = setup_run(data, out, cfg, tc, resume)
    tc = run.tc
    shared_cache = prepare_tokenizer(run, clock.deadline, progress)
    run.opt = _optimizer(run)
    train_model = run.model
    if (
        run.distributed
    ):  # DDP copies rank 0's weights and buffers (the pretrained tokenizer too) to every rank
        ids = [run.device.index] if run.device.type == "cuda" else None
        train_model = torch.nn.parallel.DistributedDataParallel(run.model, device_ids=ids)
    windows, workers = training_windows(run, shared_cache, progress)
    ema = _ema_of(run)
    loader, sampler = training_loader(run, windows, workers)
    run.extra["tokenizer"] = run.tokenizer
    log = _Log(run, progress)
    clock.start_loop(restart_budget=not tc.budget_includes_setup)
    step, epoch, out_of_time = run.start, 0, False
    gen = torch.Generator(device=run.device.type).manual_seed(tc.seed + 1000 * run.rank + run.start)
    while step < tc.steps and not out_of_time:
        if sampler is not None:
            sampler.set_epoch(epoch)
        for batch in loader:
            if step >= tc.steps or out_of_time:
                break
            lr = lr_at(step, tc, clock.used())
            batch = _to_device(batch, run.device)
            losses = update_policy(train_model, run.model, ema, run.opt, batch, lr, step, tc, gen)
            step += 1
            out_of_time = clock.out_of_time(run.distributed)
            log.step(step, losses, batch["action"].shape[0], lr, last=step == tc.steps or out_of_time)
            if run.main_process and (step % tc.checkpoint_every == 0 or step == tc.steps):
                save_run_state(run.folder, run.model, ema, run.opt, step, run.extra, run.history)
        epoch += 1
    log.close()
    if run.main_process:
        save_run_state(run.folder, run.model, ema, run.opt, step, run.extra, run.history)
        if run.history:
            _plot(run.history, run.folder / "loss_curves.png")
    if run.distributed:
        torch.distributed.destroy_process_group()
    return run.folder


def _data_fps(dataset: EpisodeDataset) -> float:
    rates = sorted({ep["fps"] for ep in dataset.episodes})
    if len(rates) != 1:
        raise ConfigError(f"{dataset.directory}: episodes recorded at different rates {rates} fps")
    return rates[0]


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
