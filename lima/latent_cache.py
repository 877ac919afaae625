"""A frozen visual tokenizer and the recorded views encoded once.

The paper's tokenizer is a pretrained VAE (Wan2.1) that stays frozen while the Dreamer and the Refiner
train. Without its weights here, ``lima train`` does the same in two stages: it trains the
convolutional autoencoder alone on the recorded frames for a number of steps, freezes it, standardizes
its latents per channel, and encodes every recorded view once (:class:`LatentCache`). The policy then
trains on the cached latents (:class:`LatentWindows`): the views stop being a moving target under the
diffusion models, and a training step no longer encodes six views and decodes three per sample, nor
decodes any JPEG.

Encoding every view takes minutes (100 Stack Cup demonstrations: about 7 on two CPU cores), so the
cache is also kept on disk in the run folder (:meth:`LatentCache.save`) under a key of the tokenizer's
weights and standardization and of the episodes it was built from; a resumed run whose key matches
loads it instead of encoding again, any other key is rebuilt.
"""

from __future__ import annotations

import hashlib
import time
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from lima.tokenizers import ConvAutoencoder
from recorder.dataset import EpisodeDataset
from robots.errors import ConfigError


def _batch_to_tensor(frames: list[np.ndarray]) -> torch.Tensor:
    return torch.from_numpy(np.stack(frames)).permute(0, 3, 1, 2).float() / 255.0  # (B, 3, H, W)


def pretrain_tokenizer(
    tokenizer: ConvAutoencoder,
    dataset: EpisodeDataset,
    steps: int,
    batch_size: int = 32,
    lr: float = 1e-3,
    seed: int = 0,
    progress: bool = False,
    deadline: float | None = None,
) -> list[dict]:
    """Train the autoencoder alone on random recorded views (every camera); returns its loss history.
    Stops early once ``time.monotonic()`` passes ``deadline`` (the training's wall-clock budget)."""
    if steps < 0 or batch_size < 1:
        got = (steps, batch_size)
        raise ConfigError(f"pretrain_tokenizer: need steps >= 0 and batch_size >= 1, got {got}")
    from tqdm import tqdm

    device = next(tokenizer.parameters()).device
    rng = np.random.default_rng(seed)
    opt = torch.optim.AdamW(tokenizer.parameters(), lr=lr, weight_decay=0.0)
    tokenizer.train()
    history = []
    cams = dataset.cameras
    for step in tqdm(range(steps), disable=not progress, desc="lima tokenizer"):
        picks = rng.integers(0, len(dataset.index), size=batch_size)
        cam_ids = rng.integers(0, len(cams), size=batch_size)
        frames = [dataset.view(dataset.index[i][0], cams[c], dataset.index[i][1])
                  for i, c in zip(picks, cam_ids, strict=True)]  # fmt: skip
        x = _batch_to_tensor(frames).to(device)
        loss = F.mse_loss(tokenizer(x), x)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        history.append({"step": step + 1, "recon": float(loss.detach())})
        if deadline is not None and time.monotonic() > deadline:
            break
    return history


def freeze(tokenizer: ConvAutoencoder) -> None:
    tokenizer.eval()
    for p in tokenizer.parameters():
        p.requires_grad_(False)


class LatentCache:
    """Every recorded view of every episode, encoded by a frozen tokenizer: ``latents[cam]`` is
    (total frames, C, h, w) in float16, episode ``e`` starting at row ``start[e]``."""

    def __init__(
        self,
        tokenizer: ConvAutoencoder,
        dataset: EpisodeDataset,
        batch: int = 128,
        progress: bool = False,
        reuse: LatentCache | None = None,
    ):
        """Encode every view; an episode that ``reuse`` (a cache of the same tokenizer, see
        :meth:`load_reusable`) already holds is copied from it instead, so a DAgger round that adds
        corrections to the demonstrations encodes only the new episodes."""
        from tqdm import tqdm

        device = next(tokenizer.parameters()).device
        self.start = np.cumsum([0] + [ep["n"] for ep in dataset.episodes[:-1]])
        self.episode_keys = self.keys_of_episodes(dataset)
        self.tokenizer_key = self.key_of_tokenizer(tokenizer)
        if reuse is not None and reuse.tokenizer_key != self.tokenizer_key:
            raise ConfigError("LatentCache: the cache to reuse was encoded by another tokenizer")
        held = {} if reuse is None else {k: e for e, k in enumerate(reuse.episode_keys)}
        self.latents: dict[str, torch.Tensor] = {}
        todo = [e for e, k in enumerate(self.episode_keys) if k not in held]
        total = sum(dataset.episodes[e]["n"] for e in todo) * len(dataset.cameras)
        bar = tqdm(total=total, disable=not progress, desc="lima encode views", unit="view")
        with torch.no_grad():
            for cam in dataset.cameras:
                rows = []
                for e, ep in enumerate(dataset.episodes):
                    src = held.get(self.episode_keys[e])
                    if src is not None and cam in reuse.latents:
                        a = int(reuse.start[src])
                        rows.append(reuse.latents[cam][a : a + ep["n"]])
                        continue
                    for t0 in range(0, ep["n"], batch):
                        frames = [dataset.view(e, cam, t) for t in range(t0, min(ep["n"], t0 + batch))]
                        rows.append(tokenizer.encode(_batch_to_tensor(frames).to(device)).half().cpu())
                        bar.update(len(frames))
                self.latents[cam] = torch.cat(rows)  # (N_total, C, h, w)
        bar.close()
        self.reused = len(dataset.episodes) - len(todo)  # episodes copied from ``reuse``

    @staticmethod
    def key_of_tokenizer(tokenizer: ConvAutoencoder) -> str:
        """Every tokenizer tensor (weights and standardization)."""
        h = hashlib.sha256()
        for name, tensor in sorted(tokenizer.state_dict().items()):
            h.update(name.encode())
            h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
        return h.hexdigest()

    @staticmethod
    def keys_of_episodes(dataset: EpisodeDataset) -> list[str]:
        """Per episode, what its views' latents depend on, by content rather than by path (the same
        file hard-linked into another training folder keeps its key): its frame count, every camera's
        JPEG offsets (a frame's compressed size), its recorded states, and the view size."""
        keys = []
        for ep in dataset.episodes:
            h = hashlib.sha256(f"{ep['n']}:{dataset.config.image_size}".encode())
            for cam in dataset.cameras:
                h.update(cam.encode())
                h.update(np.ascontiguousarray(ep["ends"][cam][: ep["n"]]).tobytes())
            h.update(np.ascontiguousarray(ep["state"][: ep["n"]]).tobytes())
            keys.append(h.hexdigest())
        return keys

    @staticmethod
    def key(tokenizer: ConvAutoencoder, dataset: EpisodeDataset) -> str:
        """What the cached latents depend on: every tokenizer tensor (weights and standardization), the
        episode files with their frame counts, the cameras and the view size."""
        h = hashlib.sha256()
        for name, tensor in sorted(tokenizer.state_dict().items()):
            h.update(name.encode())
            h.update(tensor.detach().cpu().contiguous().numpy().tobytes())
        for ep in dataset.episodes:
            p = Path(ep["path"])
            h.update(f"{p.resolve()}:{p.stat().st_size}:{ep['n']}".encode())
        h.update(f"{','.join(dataset.cameras)}:{dataset.config.image_size}".encode())
        return h.hexdigest()

    def save(self, path: str | Path, key: str) -> None:
        """Write the cache (written to a temporary name first, so a crash leaves no partial file)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        torch.save(
            {"key": key, "start": torch.from_numpy(self.start), "latents": self.latents,
             "tokenizer_key": self.tokenizer_key, "episode_keys": self.episode_keys},
            tmp,
        )  # fmt: skip
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path, key: str) -> LatentCache | None:
        """The cache saved at ``path`` if its key is ``key``; None if there is none or it is stale."""
        path = Path(path)
        if not path.is_file():
            return None
        saved = torch.load(path, weights_only=True)
        if saved.get("key") != key:
            return None
        return cls._from_saved(saved)

    @classmethod
    def load_reusable(cls, path: str | Path, tokenizer: ConvAutoencoder) -> LatentCache | None:
        """The cache saved at ``path`` if this tokenizer encoded it, whatever episodes it holds (for
        ``reuse``); None if there is none, another tokenizer's, or one saved without episode keys."""
        path = Path(path)
        if not path.is_file():
            return None
        saved = torch.load(path, weights_only=True)
        if saved.get("tokenizer_key") != cls.key_of_tokenizer(tokenizer) or "episode_keys" not in saved:
            return None
        return cls._from_saved(saved)

    @classmethod
    def _from_saved(cls, saved: dict) -> LatentCache:
        cache = cls.__new__(cls)
        cache.start, cache.latents = saved["start"].numpy(), saved["latents"]
        cache.tokenizer_key = saved.get("tokenizer_key")
        cache.episode_keys = list(saved.get("episode_keys", []))
        cache.reused = 0
        return cache

    def get(self, cam: str, e: int, t: int) -> torch.Tensor:
        return self.latents[cam][int(self.start[e]) + t]  # (C, h, w)

    def channel_stats(self) -> tuple[torch.Tensor, torch.Tensor]:
        """Per-channel mean and std over every cached view of every camera (float64 sums)."""
        n, s1, s2 = 0, 0.0, 0.0
        for lat in self.latents.values():
            x = lat.double()
            s1 = s1 + x.sum(dim=(0, 2, 3))
            s2 = s2 + (x**2).sum(dim=(0, 2, 3))
            n += x.shape[0] * x.shape[2] * x.shape[3]
        mean = s1 / n
        return mean.float(), (s2 / n - mean**2).clamp(min=0).sqrt().float()

    def standardize(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """Apply the tokenizer's new standardization to the cached rows (as ``encode`` now does)."""
        m, s = mean.view(1, -1, 1, 1), std.clamp(min=1e-3).view(1, -1, 1, 1)
        for cam, lat in self.latents.items():
            self.latents[cam] = ((lat.float() - m) / s).half()


def link_cache_file(src: str | Path, dst: str | Path) -> None:
    """``dst`` as a hard link to the saved cache ``src`` (about 1 GB per 100 Stack Cup demonstrations),
    or a copy where the two are on different file systems."""
    import shutil

    src, dst = Path(src), Path(dst)
    if dst.exists() and dst.samefile(src):  # already the same file: unlinking dst would delete it
        return
    dst.unlink(missing_ok=True)
    try:
        dst.hardlink_to(src)
    except OSError:
        shutil.copy2(src, dst)


def standardized_cache(
    tokenizer: ConvAutoencoder, dataset: EpisodeDataset, progress: bool = False
) -> LatentCache:
    """Fit the frozen tokenizer's per-channel standardization on the data, and the cache under it."""
    tokenizer.set_latent_stats(torch.zeros(tokenizer.latent_channels), torch.ones(tokenizer.latent_channels))
    cache = LatentCache(tokenizer, dataset, progress=progress)
    mean, std = cache.channel_stats()
    tokenizer.set_latent_stats(mean.to(tokenizer.latent_shift.device), std.to(tokenizer.latent_scale.device))
    cache.standardize(mean, std)
    cache.tokenizer_key = LatentCache.key_of_tokenizer(tokenizer)  # the rows are now the standardized one's
    return cache


class LatentWindows(torch.utils.data.Dataset):
    """The dataset's windows with cached view latents in place of images (``latents``,
    ``future_latents``); everything else as :class:`EpisodeDataset` gives it."""

    def __init__(self, dataset: EpisodeDataset, cache: LatentCache):
        self.dataset, self.cache = dataset, cache

    def __len__(self) -> int:
        return len(self.dataset)

    def __getitem__(self, i: int) -> dict:
        ds = self.dataset
        e, t = ds.index[i]
        return {
            "latents": {c: self.cache.get(c, e, t) for c in ds.cameras},
            "future_latents": {
                c: torch.stack([self.cache.get(c, e, f) for f in ds.future_frames(i)]) for c in ds.cameras
            },
            **ds.arrays(i),
        }
