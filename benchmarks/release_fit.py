"""Open-loop fit around the release: does a run's chunk open the right hand when the recorded one does?

    python -m benchmarks.release_fit --policy RUN --data runs/sc/heldout

For each episode whose recorded right hand opens after the grasp (its 22 finger targets summed under
``--open-below`` rad, as ``workflows.stack_cup_grasps`` reads it), frames from 1 s before the opening
to the opening are taken every 5 frames. At each, the run's chunk and the recorded chunk are compared by
the step at which each first opens the hand (within the chunk; none: it stays closed) and by the right
hand's mean joint error. The run gets the frame's views, state and velocity as recorded. A LiMA run gets
its intent fresh (the Dreamer on that frame), or with ``--intent-age A`` from the frame A steps earlier,
as the asynchronous runtime hands it over (``workflows.open_loop``'s aged intent).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np


def _first_open(chunk: np.ndarray, open_below: float, hand) -> int | None:
    opened = np.flatnonzero(chunk[:, hand].sum(axis=1) < open_below)
    return int(opened[0]) if len(opened) else None


def release_fit(
    policy_run: Path, data: Path, open_below: float = 6.0, before: int = 30, intent_age: int = 0
) -> list[dict]:
    from lima.policy import load_policy
    from recorder.dataset import EpisodeDataset, WindowConfig
    from robots.layout import RIGHT_HAND
    from workflows.open_loop import _older_frame, _Stamped

    policy = load_policy(policy_run)
    c = policy.config
    ds = EpisodeDataset(data, WindowConfig(chunk=c.chunk, future_offsets=(c.chunk,), image_size=c.image_size))
    where = {key: i for i, key in enumerate(ds.index)}
    if intent_age and getattr(policy, "runtime", None) is None:
        raise SystemExit(f"{policy_run}: --intent-age is for a LiMA run (only it has an intent)")
    fps = float(ds.episodes[0]["fps"])
    rows = []
    try:
        for e, ep in enumerate(ds.episodes):
            hand = ep["action"][:, RIGHT_HAND].sum(axis=1)  # (n,) the recorded right-hand targets, summed
            closed = np.flatnonzero(hand >= open_below)
            if not len(closed):
                continue
            after = np.flatnonzero(hand[closed[0] :] < open_below)
            first = int(closed[0] + after[0]) if len(after) else None
            if first is None:
                continue
            for t in range(max(ep["labels_from"], first - before), first + 1, 5):
                item = ds[where[(e, t)]]
                policy.reset(item["instruction"])
                obs = {"images": item["images"], "q": item["state"]}
                if "velocity" in item:
                    obs["qd"] = item["velocity"]
                if intent_age:
                    policy.act(_older_frame(ds, policy.cameras, e, max(0, t - intent_age), fps))  # cached
                    obs = _Stamped(item["images"], item["state"], t / fps, obs.get("qd"))
                chunk = policy.act(obs)
                rec = np.asarray(item["action"])
                rows.append({
                    "to_open": first - t, "k_pol": _first_open(chunk, open_below, RIGHT_HAND),
                    "hand_rad": float(np.abs(chunk[:, RIGHT_HAND] - rec[:, RIGHT_HAND]).mean()),
                })  # fmt: skip
    finally:
        policy.close()
        ds.close()
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", type=Path, required=True)
    ap.add_argument("--data", type=Path, required=True, help="episodes (held-out, or the training ones)")
    ap.add_argument("--intent-age", type=int, default=0, help="LiMA: the intent from this many steps earlier")
    args = ap.parse_args()
    rows = release_fit(args.policy, args.data, intent_age=args.intent_age)
    by = {}
    for r in rows:
        by.setdefault(r["to_open"], []).append(r)
    age = f", intent {args.intent_age} steps old" if args.intent_age else ""
    print(f"{args.policy} on {args.data}{age}: {len(rows)} frames before a recorded release")
    for d in sorted(by, reverse=True):
        rs = by[d]
        opened = [r["k_pol"] for r in rs if r["k_pol"] is not None]
        print(
            f"  {d:3d} frames before: recorded opens at step {d}; run opens in "
            f"{len(opened)}/{len(rs)} chunks (median step {np.median(opened) if opened else '-'}), "
            f"hand error {np.mean([r['hand_rad'] for r in rs]):.3f} rad"
        )


if __name__ == "__main__":
    main()
