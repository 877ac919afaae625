"""``lima demo``: the README's main job — the whole toolkit end to end on the simulated rig.

1. **Record**: the Stack Cup scripted expert demonstrates the task through the real teleop path
   (expert -> operator state -> retargeter -> SimRig), and the recorder writes the episodes.
2. **Train**: LiMA's ``tiny`` preset trains on them for a wall-clock budget, with a progress bar.
3. **Evaluate**: the trained policy is rolled out in closed loop with the asynchronous runtime on
   unseen seeds; SR, PSR, per-stage rates and the amortized inference time are measured. Beside it, on
   the same seeds, the policy shipped for the task (``policies/<task>``, trained longer on more
   demonstrations; :mod:`workflows.shipped_policy`) is rolled out as its card says it was measured.
4. **Report**: ``report.md`` (tables), ``summary.json``, the loss curves, a per-stage bar chart, a
   montage of a rollout and its video; ``--dashboard`` then serves episodes and policy in the browser.

``--quick`` runs the same chain at toy scale (two short episodes, a few training steps, one short trial)
in well under a minute, so CI exercises every stage. Its policy is not expected to succeed.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from robots.errors import ConfigError


@dataclass(frozen=True)
class DemoConfig:
    out: Path = Path("runs/demo")  # output folder
    task: str = "stack_cup"  # simulated task
    episodes: int = 12  # demonstrations to record
    episode_seconds: float = 20.0  # longest demonstration (the expert usually ends it sooner), s
    image_size: int = 128  # camera and policy resolution, px (the tiny preset's)
    train_minutes: float = 6.0  # training budget, wall clock
    train_steps: int = 20_000  # upper bound on optimizer steps (the budget usually stops first)
    tokenizer_steps: int = 40  # tokenizer-only steps (16 views) before it is frozen, inside the budget
    batch_size: int = 8
    eval_trials: int = 4  # closed-loop trials on unseen seeds
    eval_seconds: float = 20.0  # simulated time limit per trial, s
    chunk: int = 32  # action steps per chunk (the paper's K)
    seed: int = 0  # demonstrations use seeds 1000 + seed + i, trials seed + i: never the same scene
    montage_rows: int = 6  # time samples in the rollout montage
    fps: float = 30.0
    shipped: bool = True  # also roll out the policy shipped for the task, when there is one

    def __post_init__(self) -> None:
        for name in ("episodes", "eval_trials", "train_steps", "batch_size", "montage_rows", "chunk"):
            if getattr(self, name) < 1:
                raise ConfigError(f"DemoConfig.{name} must be >= 1, got {getattr(self, name)}")
        if not 16 <= self.image_size <= 640 or self.image_size % 32:
            raise ConfigError(f"image_size must be a multiple of 32 in [32, 640], got {self.image_size}")
        for name in ("episode_seconds", "train_minutes", "eval_seconds"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"DemoConfig.{name} must be > 0, got {getattr(self, name)}")

    @classmethod
    def quick(cls, out: Path = Path("runs/demo"), seed: int = 0) -> DemoConfig:
        """Every stage at toy scale, for CI (well under a minute)."""
        return cls(
            out=out,
            seed=seed,
            episodes=2,
            episode_seconds=3.0,
            image_size=64,
            train_minutes=2.0,
            train_steps=6,
            tokenizer_steps=4,
            batch_size=2,
            eval_trials=1,
            eval_seconds=2.0,
            chunk=16,
            montage_rows=3,
        )


@dataclass
class DemoResult:
    report: str  # report.md
    summary: str  # summary.json
    episodes: int
    demo_success_rate: float  # of the recorded demonstrations
    train_steps: int
    final_loss: float
    eval_success_rate: float
    eval_progress_success_rate: float
    amortized_inference_ms: float
    stage_seconds: dict[str, float]  # wall time of record / train / eval / report
    video: str | None
    shipped_policy: str | None = None  # the shipped policy's folder, when it was rolled out
    shipped_success_rate: float | None = None
    shipped_progress_success_rate: float | None = None


def run_demo(config: DemoConfig | None = None, log=print) -> DemoResult:
    from lima.configuration_lima import preset
    from lima.trainer import TrainConfig, train
    from robots.sim_rig import SimRig, SimRigConfig
    from teleop.experts import ExpertOperator, make_expert
    from teleop.recording import record_episodes
    from workflows.eval_policies import LimaEvalPolicy
    from workflows.evaluate import EvalConfig, evaluate

    cfg = config or DemoConfig()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    episodes_dir, run_dir, eval_dir = out / "episodes", out / "run", out / "eval"
    for old in episodes_dir.glob("episode_*.h5*"):  # a rerun starts from fresh demonstrations
        old.unlink()
    seconds: dict[str, float] = {}

    # 1. record
    t0 = time.perf_counter()
    log(f"[demo] 1/4 recording {cfg.episodes} {cfg.task} demonstrations with the scripted expert")
    size = (cfg.image_size, cfg.image_size)
    with SimRig(SimRigConfig(fps=cfg.fps, task=cfg.task, image_size=size)) as rig:
        from retarget.profile import CalibrationProfile

        profile = CalibrationProfile.default("scripted")
        kept = record_episodes(
            rig,
            lambda i: ExpertOperator(make_expert(cfg.task, rig, profile=profile, seed=i)),
            episodes_dir,
            cfg.episodes,
            cfg.episode_seconds,
            profile=profile,
            operator="scripted",
            seed=1000 + cfg.seed,
            log=lambda m: log(m) if "kept" in m else None,
        )
    seconds["record"] = time.perf_counter() - t0
    demo_sr = float(np.mean([k.success for k in kept]))

    # 2. train
    t0 = time.perf_counter()
    log(f"[demo] 2/4 training LiMA tiny for up to {cfg.train_minutes:g} min")
    # the cached intent is up to 32 control steps old (8 of each chunk executed, delta_t = 4)
    model_cfg = preset("tiny", image_size=cfg.image_size, chunk=cfg.chunk, intent_lag=cfg.chunk - 1)
    tc = TrainConfig(
        steps=cfg.train_steps,
        batch_size=cfg.batch_size,
        warmup_steps=min(100, cfg.train_steps),
        decay_steps=cfg.train_steps,
        max_minutes=cfg.train_minutes,
        seed=cfg.seed,
        checkpoint_every=max(cfg.train_steps, 1),
        tokenizer_steps=cfg.tokenizer_steps,
        log_every=min(10, cfg.train_steps),
    )
    train(episodes_dir, run_dir, model_cfg, tc)
    history = json.loads((run_dir / "history.json").read_text())
    seconds["train"] = time.perf_counter() - t0

    # 3. evaluate
    t0 = time.perf_counter()
    log(f"[demo] 3/4 evaluating {cfg.eval_trials} closed-loop trials on unseen seeds")
    ec = EvalConfig(
        task=cfg.task,
        trials=cfg.eval_trials,
        seed=cfg.seed,
        max_seconds=cfg.eval_seconds,
        image_size=cfg.image_size,
        video_trials=1,
        settle_seconds=min(1.0, cfg.eval_seconds / 4),
    )
    report = evaluate(lambda rig: LimaEvalPolicy(run_dir), eval_dir, ec, log=log)
    shipped = _evaluate_shipped(cfg, ec, out / "eval_shipped", log) if cfg.shipped else None
    seconds["eval"] = time.perf_counter() - t0

    # 4. report
    t0 = time.perf_counter()
    video = report.trials[0].video
    montage_path = out / "rollout_montage.png"
    if video:
        rollout_montage(Path(video), cfg.montage_rows).save(montage_path)
    stage_chart(report, out / "stage_rates.png")
    seconds["report"] = time.perf_counter() - t0
    result = DemoResult(
        report=str(out / "report.md"),
        summary=str(out / "summary.json"),
        episodes=len(kept),
        demo_success_rate=demo_sr,
        train_steps=int(history[-1]["step"]) if history else 0,
        final_loss=float(history[-1]["loss"]) if history else float("nan"),
        eval_success_rate=report.success_rate,
        eval_progress_success_rate=report.progress_success_rate,
        amortized_inference_ms=report.inference_time_s() * 1e3,
        stage_seconds=seconds,
        video=video,
        **_shipped_fields(shipped),
    )
    Path(result.summary).write_text(json.dumps(asdict(result), indent=2) + "\n")
    Path(result.report).write_text(
        _report_md(cfg, result, report, montage_path if video else None, shipped and shipped[1])
    )
    log(report.format_tables())
    if shipped is not None:
        log(shipped[1].format_tables())
    log(
        f"[demo] done in {sum(seconds.values()) / 60:.1f} min: demonstrations "
        f"{100 * demo_sr:.0f}% successful, "
        f"{result.train_steps} training steps, policy SR {100 * result.eval_success_rate:.0f}%"
        + (
            ""
            if result.shipped_success_rate is None
            else f"; the shipped policy SR {100 * result.shipped_success_rate:.0f}%"
        )
    )
    log(f"[demo] report: {result.report}")
    return result


def _shipped_fields(shipped) -> dict:
    if shipped is None:
        return {}
    folder, report = shipped
    return {"shipped_policy": folder, "shipped_success_rate": report.success_rate,
            "shipped_progress_success_rate": report.progress_success_rate}  # fmt: skip


def _evaluate_shipped(cfg: DemoConfig, ec, out: Path, log):
    """The policy shipped for the task, rolled out on the demo's seeds as its card says it was measured:
    (its folder, its report), or None when the task has none."""
    import dataclasses

    from workflows.eval_policies import choose_policy
    from workflows.evaluate import evaluate
    from workflows.shipped_policy import load_card, shipped_policy

    folder = shipped_policy(cfg.task)
    if folder is None:
        log(f"[demo] no policy is shipped for {cfg.task}; only the one trained here is rolled out")
        return None
    card = load_card(folder)
    choice = choose_policy(str(folder), cfg.task)
    log(f"[demo] 3/4 rolling out the shipped policy {folder.name} ({choice.image_size} px) on the same seeds")
    shipped_ec = dataclasses.replace(
        ec, image_size=choice.image_size, execute_steps=card.execute_steps, ensemble=card.ensemble
    )
    return str(folder), evaluate(choice.make, out, shipped_ec, log=log)


def rollout_montage(video: Path, rows: int) -> Image.Image:
    """``rows`` frames sampled evenly from a rollout video, stacked top to bottom with time labels."""
    import cv2

    cap = cv2.VideoCapture(str(video))
    frames = []
    while True:
        ok, frame = cap.read()
        if not ok:
            break
        frames.append(frame[:, :, ::-1])
    cap.release()
    if not frames:
        raise ConfigError(f"no frames could be read from {video}")
    fps = 30.0
    idx = np.linspace(0, len(frames) - 1, min(rows, len(frames))).round().astype(int)
    h, w = frames[0].shape[:2]
    label_h = 14
    sheet = Image.new("RGB", (w, (h + label_h) * len(idx)), (20, 20, 20))
    draw = ImageDraw.Draw(sheet)
    for r, i in enumerate(idx):
        y = r * (h + label_h)
        draw.text((3, y + 1), f"head | right wrist   t={i / fps:.1f}s", fill=(230, 230, 230))
        sheet.paste(Image.fromarray(np.ascontiguousarray(frames[i])), (0, y + label_h))
    return sheet


def stage_chart(report, path: Path) -> None:
    """Bar chart of the per-stage success rates and SR / PSR."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rates = report.stage_rates()
    labels = [f"P{i + 1}\n{s}" for i, s in enumerate(rates)] + ["SR", "PSR"]
    values = [100 * v for v in rates.values()]
    values += [100 * report.success_rate, 100 * report.progress_success_rate]
    fig, ax = plt.subplots(figsize=(5, 3))
    ax.bar(labels, values, color=["#4c72b0"] * len(rates) + ["#55a868", "#c44e52"])
    ax.set_ylim(0, 100)
    ax.set_ylabel("%")
    ax.set_title(f"{report.policy} on {report.task}, {len(report.trials)} trials")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _report_md(cfg: DemoConfig, result: DemoResult, report, montage: Path | None, shipped=None) -> str:
    s = result.stage_seconds
    lines = [
        f"# lima demo — {cfg.task}",
        "",
        f"Machine: {report.machine}.",
        "",
        "| stage | what | wall time |",
        "|---|---|---|",
        f"| record | {result.episodes} demonstrations by the scripted expert through the teleop path, "
        f"{100 * result.demo_success_rate:.0f}% successful | {s['record']:.0f} s |",
        f"| train | LiMA tiny ({cfg.image_size} px, chunk {cfg.chunk}), {result.train_steps} steps, "
        f"final loss {result.final_loss:.4f} | {s['train']:.0f} s |",
        f"| eval | {len(report.trials)} closed-loop trials on unseen seeds | {s['eval']:.0f} s |",
        "",
        report.format_tables(),
        "",
        *(
            []
            if shipped is None
            else [
                f"The policy shipped for {cfg.task} (`{result.shipped_policy}`, its card in `policy.json`), "
                "on the same seeds:",
                "",
                shipped.format_tables(),
                "",
            ]
        ),
        "Loss curves: `run/loss_curves.png`; per-stage rates: `stage_rates.png`; "
        "per-trial logs: `eval/trials/`.",
    ]
    if result.video:
        lines.append(f"Rollout video: `{Path(result.video).relative_to(cfg.out)}`.")
    if montage is not None:
        lines += ["", f"![rollout]({montage.name})"]
    return "\n".join(lines) + "\n"
