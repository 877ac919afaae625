"""The application layer: the command-line entry points and the harnesses that tie several libraries
together (recording sessions, closed-loop evaluation, DAgger takeover, the demo, analysis tools).

The libraries below import only downward (``robots`` is the leaf; ``retarget`` and ``recorder`` use it;
``teleop`` and ``lima`` use those; ``dashboard`` is a UI over them); only this package may import across
them (``tests/test_import_graph.py``). Every command is a Python function taking a config, behind a thin
argparse wrapper.
"""

from robots.lazy_exports import lazy_exports

_PUBLIC = {
    "RecordConfig": "workflows.record_session",
    "record_session": "workflows.record_session",
    "EvalConfig": "workflows.evaluate",
    "evaluate": "workflows.evaluate",
    "evaluate_on_rig": "workflows.evaluate_real",
    "choose_policy": "workflows.eval_policies",
    "DemoConfig": "workflows.demo",
    "run_demo": "workflows.demo",
    "TakeoverConfig": "workflows.takeover",
    "record_takeovers": "workflows.takeover",
    "open_loop_check": "workflows.open_loop",
    "shipped_policy": "workflows.shipped_policy",
    "train_baseline_from_episodes": "workflows.lerobot_baseline",
}
__all__ = sorted(_PUBLIC)

__getattr__, __dir__ = lazy_exports(__name__, _PUBLIC)
