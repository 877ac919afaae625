"""LiMA tiny alone with a longer training budget, on the policy-quality data and evaluation.

    .venv/bin/python -m benchmarks.bench_lima_longer --data runs/bench_pq/demos --out runs/bench_pq_long \\
        --train-steps 4000 --max-minutes 68

Same demonstrations (100 scripted Stack Cup episodes, seeds 1000..1099), batch size, schedule shape
(100 warm-up steps, decay over the whole run) and evaluation (20 trials on seeds 0..19, 25 s limit) as
``benchmarks.bench_policy_quality``, which compares every method at 500 steps. This one asks only how
far LiMA gets with 8x the steps on this CPU; the baselines are not retrained, so it is no comparison.
Results: ``--results`` STEM.md / .json (default ``benchmarks/results/policy_quality_lima_longer``); the runs
so far are folded into ``benchmarks/results/lima_recipe.md``, ``lima_learning_rate.md`` and
``lima_intent_lag.md`` (one table per question).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", type=Path, required=True)
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--train-steps", type=int, default=4000)
    ap.add_argument("--max-minutes", type=float, default=None, help="stop training at this budget")
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--lr", type=float, default=None, help="peak learning rate (default: the preset's)")
    ap.add_argument("--tokenizer-steps", type=int, default=500, help="tokenizer-only steps before freezing")
    ap.add_argument("--tokenizer-batch", type=int, default=16, help="views per tokenizer step")
    ap.add_argument("--joint-tokenizer", action="store_true", help="the tokenizer trains with the policy")
    ap.add_argument(
        "--init-from",
        type=Path,
        default=None,
        help="a lima train run to continue (its checkpoint, optimizer and history are copied)",
    )
    ap.add_argument(
        "--tokenizer-from",
        type=Path,
        default=None,
        help="adopt this run's frozen tokenizer and encoded views (TrainConfig.tokenizer_from)",
    )
    ap.add_argument("--intent-lag", type=int, default=None, help="LimaConfig.intent_lag (default: preset's)")
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--results", type=Path, default=Path("benchmarks/results/policy_quality_lima_longer"))
    a = ap.parse_args()

    from lima.configuration_lima import preset
    from lima.latent_cache import link_cache_file
    from lima.trainer import TrainConfig, train
    from workflows.eval_policies import LimaEvalPolicy
    from workflows.evaluate import EvalConfig, evaluate
    from workflows.machine import describe
    from workflows.open_loop import open_loop_check

    n = a.train_steps
    t0 = time.perf_counter()
    tc = TrainConfig(
        steps=n,
        batch_size=a.batch_size,
        peak_lr=a.lr,
        warmup_steps=100,
        decay_steps=n,
        checkpoint_every=250,
        max_minutes=a.max_minutes,
        tokenizer_steps=a.tokenizer_steps,
        tokenizer_batch=a.tokenizer_batch,
        joint_tokenizer=a.joint_tokenizer,
        tokenizer_from=None if a.tokenizer_from is None else str(a.tokenizer_from),
    )
    cfg = preset("tiny") if a.intent_lag is None else preset("tiny", intent_lag=a.intent_lag)
    if a.init_from is not None:  # continue an earlier run (same data, tokenizer and weights) in a new folder
        (a.out / "run").mkdir(parents=True, exist_ok=True)
        shutil.copytree(a.init_from / "checkpoints" / "last", a.out / "run" / "checkpoints" / "last")
        shutil.copy2(a.init_from / "history.json", a.out / "run" / "history.json")
        tok_history = a.init_from / "tokenizer_history.json"  # absent where the tokenizer was adopted
        if tok_history.is_file():
            shutil.copy2(tok_history, a.out / "run" / tok_history.name)
        cache = a.init_from / "latent_cache.pt"  # the encoded views (same data, same frozen tokenizer)
        if cache.is_file() and not (a.out / "run" / cache.name).exists():
            link_cache_file(cache, a.out / "run" / cache.name)
    train(a.data, a.out / "run", cfg, tc, resume=a.init_from is not None)
    minutes = (time.perf_counter() - t0) / 60
    history = json.loads((a.out / "run" / "history.json").read_text())
    steps = int(history[-1]["step"])
    check = open_loop_check(a.out / "run", a.data, samples=32, seed=0)
    print(check.format_table())
    ec = EvalConfig(
        task="stack_cup", trials=a.trials, seed=0, max_seconds=25.0, image_size=128, video_trials=2
    )
    ckpt = a.out / "run" / "checkpoints" / "last"
    report = evaluate(lambda rig: LimaEvalPolicy(a.out / "run"), a.out / "eval", ec).to_json()
    result = {
        "machine": describe(),
        "config": json.loads((ckpt / "config.json").read_text()),
        "train_config": dataclasses.asdict(tc),
        "init_from": None if a.init_from is None else str(a.init_from),
        "tokenizer": json.loads((ckpt / "state.json").read_text())["tokenizer"],
        "open_loop": {
            "samples": check.samples,
            "policy_error": check.policy_error,
            "hold": check.hold_error,
            "wrist_error_cm": check.wrist_error_cm,
            "wrist_hold_cm": check.wrist_hold_cm,
        },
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
