"""Open-loop fit while the red cup is carried: does a run's chunk go where the recorded one goes?

    python -m benchmarks.carry_fit --policy runs/sc/exec/runs/budget_shift0 --data runs/sc/heldout

`lima check` averages over every frame, most of which barely move; the placing is decided during the
carry. For each episode with the red cup lifted (3 cm above where it started) this samples six frames
evenly from the lift to 8 frames before the cup's last lifted frame, and compares the run's chunk with the
recorded one by the right wrist's position (forward kinematics): at the chunk's end, over the chunk, and
against holding still. The slope of the predicted chunk-end move on the recorded one (x and y) says
whether the chunk heads where the demonstrator went; the error by carry fraction says when it does not.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def carry_fit(policy_run: Path, data: Path, frames_per_episode: int = 6) -> dict:
    from lima.policy import load_policy
    from recorder.dataset import EpisodeDataset, WindowConfig
    from robots.wrist_positions import WristPositions

    policy = load_policy(policy_run)
    c = policy.config
    ds = EpisodeDataset(data, WindowConfig(chunk=c.chunk, future_offsets=(c.chunk,), image_size=c.image_size))
    where = {key: i for i, key in enumerate(ds.index)}
    wrists = WristPositions()
    rows = []
    try:
        for e, ep in enumerate(ds.episodes):
            red_z = ep["objects"][:, 2]  # the first object is the red cup (object_names order)
            lifted = np.flatnonzero(red_z > red_z[0] + 0.03)
            if not len(lifted):
                continue
            t0, t1 = int(lifted[0]), int(lifted[-1])
            for t in np.linspace(t0, max(t0, t1 - 8), frames_per_episode).astype(int):
                item = ds[where[(e, int(t))]]
                policy.reset(item["instruction"])
                chunk = policy.act({"images": item["images"], "q": item["state"]})
                pol, rec, now = (
                    wrists.positions(x)["right"] for x in (chunk, item["action"], item["state"][None])
                )
                rows.append({
                    "frac": (t - t0) / max(1, t1 - t0),
                    "end_cm": 100 * float(np.linalg.norm(pol[-1] - rec[-1])),
                    "mean_cm": 100 * float(np.linalg.norm(pol - rec, axis=1).mean()),
                    "hold_cm": 100 * float(np.linalg.norm(now[0] - rec[-1])),
                    "pred_move": pol[-1, :2] - now[0, :2], "rec_move": rec[-1, :2] - now[0, :2],
                })  # fmt: skip
    finally:
        policy.close()
        ds.close()
    pm, rm = np.array([r["pred_move"] for r in rows]), np.array([r["rec_move"] for r in rows])
    by: dict[float, list[float]] = {}
    for r in rows:
        by.setdefault(float(round(r["frac"], 1)), []).append(r["end_cm"])
    return {
        "frames": len(rows),
        "chunk_end_cm": float(np.mean([r["end_cm"] for r in rows])),
        "chunk_mean_cm": float(np.mean([r["mean_cm"] for r in rows])),
        "hold_still_end_cm": float(np.mean([r["hold_cm"] for r in rows])),
        "slope_xy": [float(np.polyfit(rm[:, a], pm[:, a], 1)[0]) for a in (0, 1)],
        "corr_xy": [float(np.corrcoef(rm[:, a], pm[:, a])[0, 1]) for a in (0, 1)],
        "end_cm_by_carry_fraction": {k: float(np.mean(v)) for k, v in sorted(by.items())},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", type=Path, required=True, help="a lima train run")
    ap.add_argument("--data", type=Path, required=True, help="episodes (held-out, or the training ones)")
    ap.add_argument("--frames-per-episode", type=int, default=6)
    args = ap.parse_args()
    r = carry_fit(args.policy, args.data, args.frames_per_episode)
    print(f"{args.policy} on {args.data}: {r['frames']} carry frames")
    print(f"  chunk-end error {r['chunk_end_cm']:.2f} cm (holding still {r['hold_still_end_cm']:.2f}), "
          f"over the chunk {r['chunk_mean_cm']:.2f} cm")  # fmt: skip
    print(f"  predicted on recorded chunk-end move: slope x {r['slope_xy'][0]:.2f}, y {r['slope_xy'][1]:.2f} "
          f"(corr {r['corr_xy'][0]:.2f}, {r['corr_xy'][1]:.2f})")  # fmt: skip
    print("  chunk-end error by carry fraction (cm):",
          {k: round(v, 2) for k, v in r["end_cm_by_carry_fraction"].items()})  # fmt: skip


if __name__ == "__main__":
    main()
