"""How well a regression run's own object read-out places the task objects, on any episodes.

    python -m workflows.object_readout --policy RUN --data DEMOS [--samples 150] [--seed 0]

A run trained with ``object_aux`` (and ``objects_only``) reads the objects' positions out of its views.
When such a run still places badly, this says whether the read-out is to blame: frames sampled from
``DEMOS`` go through the run's policy (its tokenizer, its normalization) and
``LatentRegressionModel.predict_objects``. The error is the mean absolute horizontal error per object
and axis, in cm, against ``/frames/object_poses`` (for a run with ``object_offsets`` also of each
object's offset to the right wrist, ``<object>-wrist``). Run it on the training folder and on held-out
episodes.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from robots.errors import ConfigError

__all__ = ["readout_errors_cm"]


def readout_errors_cm(run: Path, data: Path, samples: int = 150, seed: int = 0) -> dict[str, float]:
    """``{"<object>.x": cm, "<object>.y": cm, ...}``: mean absolute error of the read-out over
    ``samples`` frames drawn without replacement (seeded) from the episodes of ``data``."""
    from lima.object_targets import readout_targets
    from lima.observation import encode_observation
    from lima.policy import load_policy
    from recorder.dataset import EpisodeDataset, WindowConfig
    from robots.wrist_positions import WristPositions

    policy = load_policy(run)
    try:
        cfg = policy.model.config
        if not getattr(cfg, "object_dims", 0):
            raise ConfigError(f"{run}: not a regression run with an object read-out (object_aux = 0)")
        window = WindowConfig(chunk=cfg.chunk, future_offsets=(cfg.chunk,), image_size=cfg.image_size)
        ds = EpisodeDataset(data, window)
        try:
            if not ds.object_dims:
                raise ConfigError(f"{data}: no recorded object poses (simulation episodes needed)")
            names = _object_names(data, ds.object_dims // 3)
            wrists = WristPositions() if getattr(cfg, "object_offsets", False) else None
            if wrists is not None:
                names = names + [f"{n}-wrist" for n in names]
            pick = np.random.default_rng(seed).choice(len(ds), min(samples, len(ds)), replace=False)
            errors = []
            with torch.no_grad():
                for i in pick:
                    item = ds[int(i)]
                    seen = {"images": item["images"], "q": item["state"], "qd": item.get("velocity")}
                    obs = encode_observation(policy, seen)
                    got = policy.model.predict_objects(obs["views"], obs["state"], obs.get("velocity"))
                    got = got[0].numpy()
                    want = readout_targets(item["objects"][None], item["state"][None], wrists)[0]
                    diff = np.abs(got - want).reshape(len(names), 3)[:, :2]
                    errors.append(diff)
        finally:
            ds.close()
    finally:
        policy.close()
    mean = 100 * np.mean(errors, axis=0)  # (objects, 2) cm
    return {f"{n}.{k}": float(mean[i, j]) for i, n in enumerate(names) for j, k in enumerate("xy")}


def _object_names(data: Path, count: int) -> list[str]:
    """The objects' names in the order of ``/frames/object_poses`` (the first episode's attribute)."""
    import json

    import h5py

    first = sorted(Path(data).glob("episode_*.h5"))[0]
    with h5py.File(first, "r") as f:
        names = json.loads(f.attrs.get("object_names", "[]"))
    if len(names) != count:
        raise ConfigError(f"{first}: object_names {names} do not match {count} recorded objects")
    return names


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--policy", type=Path, required=True, help="a regression run trained with object_aux")
    ap.add_argument("--data", type=Path, required=True, help="episodes with recorded object poses")
    ap.add_argument("--samples", type=int, default=150, help="frames to sample")
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args()
    errors = readout_errors_cm(a.policy, a.data, a.samples, a.seed)
    print(f"{a.policy} on {a.data} ({a.samples} frames): mean absolute horizontal error, cm")
    for name, cm in errors.items():
        print(f"  {name:20s} {cm:.2f}")


if __name__ == "__main__":
    main()
