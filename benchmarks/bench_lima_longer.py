"""LiMA tiny alone with a longer training budget, on the policy-quality data and evaluation.

    .venv/bin/python -m benchmarks.bench_lima_longer --data runs/bench_pq/demos --out runs/bench_pq_long \\
        --train-steps 4000 --max-minutes 68

Same demonstrations (100 scripted Stack Cup episodes, seeds 1000..1099), batch size, schedule shape
(100 warm-up steps, decay over the whole run) and evaluation (20 trials on seeds 0..19, 25 s limit) as
``benchmarks.bench_policy_quality``, which compares every method at 500 steps. This one asks only how
far LiMA gets with 8x the steps on this CPU; the baselines are not retrained, so it is no comparison.
Results: ``benchmarks/results/policy_quality_lima_longer.md`` / ``.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--train-steps", type=int, default=4000)
    ap.add_argument("--max-minutes", type=float, default=None, help="stop training at this budget")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--results", type=Path, default=Path("benchmarks/results/policy_quality_lima_longer"))
    a = ap.parse_args()

    from benchmarks.machine import describe
    from lima.configuration_lima import preset
    from lima.eval_policies import LimaEvalPolicy
    from lima.evaluate import EvalConfig, evaluate
    from lima.trainer import TrainConfig, train

    n = a.train_steps
    t0 = time.perf_counter()
    tc = TrainConfig(
        steps=n,
        batch_size=8,
        warmup_steps=100,
        decay_steps=n,
        checkpoint_every=250,
        max_minutes=a.max_minutes,
    )
    train(a.data, a.out / "run", preset("tiny"), tc)
    minutes = (time.perf_counter() - t0) / 60
    history = json.loads((a.out / "run" / "history.json").read_text())
    steps = int(history[-1]["step"])
    ec = EvalConfig(
        task="stack_cup", trials=a.trials, seed=0, max_seconds=25.0, image_size=128, video_trials=2
    )
    report = evaluate(lambda rig: LimaEvalPolicy(a.out / "run"), a.out / "eval", ec).to_json()
    result = {
        "machine": describe(),
        "config": json.loads((a.out / "run" / "checkpoints" / "last" / "config.json").read_text()),
        "loss_first_last_100_steps": [
            float(sum(h["loss"] for h in history[:10]) / len(history[:10])),
            float(sum(h["loss"] for h in history[-10:]) / len(history[-10:])),
        ],
        "train_steps": steps,
        "train_minutes": minutes,
        "summary": report["summary"],
    }
    a.results.parent.mkdir(parents=True, exist_ok=True)
    a.results.with_suffix(".json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
