"""Can the task objects' positions be read back from the frozen tokenizer's latents?

    python -m workflows.latent_probe --data DEMOS --cache RUN/latent_cache.pt [--cameras head] [--out F]

A diagnostic for the policy-quality runs: if a linear read-out of the cached views of held-out
episodes cannot place the objects to well under the task's tolerance (Stack Cup: 1.5 cm), the visual
tokenizer is what limits the policy; if it can, the limit is in the policy's learning. Samples: every
third frame of each episode's first 60 (the objects still where the reset put them), targets the
objects' horizontal positions from ``/frames/object_poses``. The last fifth of the episodes are held out.
Ridge regression (in its dual form: far fewer samples than latent values) on standardized latents,
each penalty reported; the error is the mean absolute error per coordinate on the held-out episodes.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import h5py
import numpy as np
import torch

from robots.errors import ConfigError


def probe_samples(
    data: Path, cache: Path, cameras: list[str] | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list]:
    saved = torch.load(cache, weights_only=True)
    start, latents = saved["start"].numpy(), saved["latents"]
    cams = cameras or sorted(latents)
    missing = [c for c in cams if c not in latents]
    if missing:
        raise ConfigError(f"{cache}: no cached views for cameras {missing}; it has {sorted(latents)}")
    paths = sorted(data.glob("episode_*.h5"))
    if len(paths) != len(start):
        raise ConfigError(f"{cache} holds {len(start)} episodes, {data} {len(paths)}: not the same data")
    x, y, ep, names = [], [], [], []
    for e, p in enumerate(paths):
        with h5py.File(p, "r") as f:
            if "frames/object_poses" not in f:
                raise ConfigError(f"{p}: no /frames/object_poses (recorded on the simulated rig?)")
            names = json.loads(f.attrs["object_names"])
            poses = f["frames/object_poses"][:60]
        for t in range(0, len(poses), 3):
            x.append(torch.cat([latents[c][int(start[e]) + t].float().flatten() for c in cams]).numpy())
            y.append(poses[t, :, :2].reshape(-1))
            ep.append(e)
    return np.asarray(x), np.asarray(y), np.asarray(ep), names


def ridge_errors(
    x: np.ndarray, y: np.ndarray, ep: np.ndarray, penalties: list[float]
) -> dict[str, list[float]]:
    """Held-out mean |error| per coordinate (m) for each ridge penalty."""
    test = ep >= int(0.8 * (ep.max() + 1))
    mu, sd = x[~test].mean(0), x[~test].std(0) + 1e-3
    a, b = (x[~test] - mu) / sd, (x[test] - mu) / sd
    ym = y[~test].mean(0)
    gram = a @ a.T  # (n_train, n_train): the dual form
    out = {}
    for lam in penalties:
        alpha = np.linalg.solve(gram + lam * np.eye(len(a)), y[~test] - ym)
        pred = b @ (a.T @ alpha) + ym
        out[f"{lam:g}"] = np.abs(pred - y[test]).mean(0).tolist()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True, help="the episodes the cache was encoded from")
    ap.add_argument("--cache", type=Path, required=True, help="a run's latent_cache.pt")
    ap.add_argument("--cameras", default=None, help="comma-separated (default: every cached camera)")
    ap.add_argument("--out", type=Path, default=None, help="write the figures as JSON here")
    a = ap.parse_args()
    cams = a.cameras.split(",") if a.cameras else None
    x, y, ep, names = probe_samples(a.data, a.cache, cams)
    errors = ridge_errors(x, y, ep, [1.0, 10.0, 100.0, 1000.0])
    spread = (y.std(0)).tolist()
    coords = [f"{n}.{k}" for n in names for k in "xy"]
    held_out = ep.max() + 1 - int(0.8 * (ep.max() + 1))
    print(f"{len(x)} samples of {x.shape[1]} latent values; held out: the last {held_out} episodes")
    print("coordinate            spread (cm)  " + "  ".join(f"ridge {k:>5}" for k in errors))
    for i, c in enumerate(coords):
        print(
            f"{c:<22}{100 * spread[i]:>10.2f}  " + "  ".join(f"{100 * v[i]:>11.2f}" for v in errors.values())
        )
    if a.out is not None:
        a.out.write_text(json.dumps({"data": str(a.data), "cache": str(a.cache), "cameras": cams or "all",
                                     "samples": len(x), "coordinates": coords, "spread_m": spread,
                                     "heldout_abs_error_m": errors}, indent=1))  # fmt: skip


if __name__ == "__main__":
    main()
