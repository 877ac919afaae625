"""Judge an evaluation's logged trials again with the task's current stage and success tests.

    python -m benchmarks.rescore_trials EVAL_DIR [EVAL_DIR ...] [--out FILE.json]

A trial log (``trials/trial_NNN.npz`` of ``lima eval``) holds, per control step, the rig's joint
positions and the task objects' poses. Contacts and every stage test depend on those positions only, so
putting them back into the simulator (``mj_forward``; Make Coffee's pour timers also read the logged
time) reproduces what the task saw. When a test is corrected, the same trajectories can be judged again
without rolling the policies out again; the physics does not depend on the test. Success is judged as
the evaluator does: latched stages in order, success at the end of the trial.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import mujoco
import numpy as np


def rescore(eval_dir: Path) -> dict:
    from robots.sim_rig import SimRig, SimRigConfig
    from robots.tasks import ProgressTracker

    report = json.loads((eval_dir / "report.json").read_text())
    task = report["task"]
    trials = []
    with SimRig(SimRigConfig(task=task, render=False)) as rig:
        m, d = rig.model, rig.data
        for path in sorted((eval_dir / "trials").glob("trial_*.npz")):
            log = np.load(path)
            names = [str(n) for n in log["object_names"]]
            adr = {n: m.jnt_qposadr[m.joint(f"{n}_free").id] for n in names}
            rig.reset(0)  # the task's per-episode state (Make Coffee's pour timers) starts over
            tracker = ProgressTracker(tuple(rig.task.stages))  # type: ignore[union-attr]
            status = None
            qadr = rig.joint_qpos_address
            for k in range(len(log["t"])):
                d.qpos[qadr] = log["state"][k]
                for j, n in enumerate(names):
                    d.qpos[adr[n] : adr[n] + 7] = log["objects"][k][7 * j : 7 * j + 7]
                d.time = float(log["t"][k])
                mujoco.mj_forward(m, d)
                status = rig.task_status()
                tracker.update(status)
            success = bool(tracker.success and status is not None and status.success)
            trials.append({"trial": path.stem, "success": success, "stages": dict(tracker.reached),
                           "progress": tracker.progress})  # fmt: skip
    n = len(trials)
    stages = list(trials[0]["stages"]) if trials else []
    return {
        "eval_dir": str(eval_dir),
        "policy": report["policy"],
        "task": task,
        "trials": trials,
        "SR": sum(t["success"] for t in trials) / max(n, 1),
        "PSR": sum(t["progress"] for t in trials) / max(n, 1),
        "stage_rates": {s: sum(t["stages"][s] for t in trials) / max(n, 1) for s in stages},
        "as_evaluated": {k: report["summary"][k] for k in ("SR", "PSR", "stage_rates")},
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("eval_dirs", type=Path, nargs="+", help="lima eval output folders (report.json, trials/)")
    ap.add_argument("--out", type=Path, default=None, help="write the rescored figures here (JSON)")
    args = ap.parse_args()
    docs = [rescore(p) for p in args.eval_dirs]
    for doc in docs:
        was = doc["as_evaluated"]
        rates = ", ".join(f"{s} {100 * r:.0f}% (was {100 * was['stage_rates'][s]:.0f}%)"
                          for s, r in doc["stage_rates"].items())  # fmt: skip
        print(f"{doc['policy']} on {doc['task']}: SR {100 * doc['SR']:.0f}% (was {100 * was['SR']:.0f}%), "
              f"PSR {100 * doc['PSR']:.1f}% (was {100 * was['PSR']:.1f}%); {rates}")  # fmt: skip
    if args.out is not None:
        args.out.write_text(json.dumps(docs, indent=2))


if __name__ == "__main__":
    main()
