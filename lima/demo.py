"""``lima demo``: the README's main job.

Today (foundation stage) it runs one simulated Stack Cup episode on ``SimRig``, driven by the scripted
joint trajectory of :mod:`robots.tasks.stack_cup_script`, and saves a montage of the three camera views
over time plus a JSON summary (stages reached, success, real-time factor). Later stages add recording,
training and evaluation to the same command.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw

from robots.sim_rig import SimRig, SimRigConfig
from robots.tasks.stack_cup_script import StackCupScript, play


@dataclass(frozen=True)
class DemoConfig:
    out: Path = Path("runs/demo")  # output folder
    seed: int = 0  # initial-condition seed of the task
    image_size: int = 224  # square camera resolution, px
    montage_rows: int = 8  # time samples shown in the montage
    fps: float = 30.0  # control and camera rate, Hz

    def __post_init__(self) -> None:
        if self.montage_rows < 1:
            raise ValueError(f"montage_rows must be >= 1, got {self.montage_rows}")
        if not 16 <= self.image_size <= 640:
            raise ValueError(f"image_size must be in [16, 640], got {self.image_size}")


@dataclass
class DemoResult:
    montage: str
    summary: str
    seed: int
    stages: dict[str, bool]
    success: bool
    sim_seconds: float
    wall_seconds: float
    real_time_factor: float
    control_steps: int
    clamped_commands: int
    rate_limited_commands: int


def montage(frames: list[tuple[float, dict[str, np.ndarray]]], cameras: tuple[str, ...]) -> Image.Image:
    """Rows = time samples, columns = cameras, each tile labelled with camera and time."""
    h, w = frames[0][1][cameras[0]].shape[:2]
    label_h = 14
    sheet = Image.new("RGB", (w * len(cameras), (h + label_h) * len(frames)), (20, 20, 20))
    draw = ImageDraw.Draw(sheet)
    for r, (t, images) in enumerate(frames):
        for c, cam in enumerate(cameras):
            x, y = c * w, r * (h + label_h)
            draw.text((x + 3, y + 1), f"{cam}  t={t:.1f}s", fill=(230, 230, 230))
            sheet.paste(Image.fromarray(images[cam]), (x, y + label_h))
    return sheet


def run_demo(config: DemoConfig | None = None, log=print) -> DemoResult:
    cfg = config or DemoConfig()
    cfg.out.mkdir(parents=True, exist_ok=True)
    rig = SimRig(SimRigConfig(fps=cfg.fps, image_size=(cfg.image_size, cfg.image_size), render=False))
    try:
        rig.reset(cfg.seed)
        script = StackCupScript(rig)
        log(f"[demo] Stack Cup, seed {cfg.seed}: {rig.task.instruction if rig.task else ''}")
        grasp = script.grasp_phase()
        wall0 = time.perf_counter()
        captured: list[tuple[float, dict[str, np.ndarray]]] = []
        steps = [0]
        total_estimate = round(grasp.duration * rig.fps * 2)
        sample_every = max(1, total_estimate // cfg.montage_rows)

        def on_step(r: SimRig, k: int) -> None:
            steps[0] += 1
            # render every step, as a recorder would, so the real-time factor is the honest one
            images = {cam: r.render(cam) for cam in r.camera_names}
            if steps[0] % sample_every == 0 and len(captured) < cfg.montage_rows:
                captured.append((r.data.time, images))
            if steps[0] % int(r.fps) == 0:
                log(f"[demo] t={r.data.time:4.1f}s  stages={r.tracker.reached}")

        play(rig, grasp, on_step)
        play(rig, script.place_phase(), on_step)
        wall = time.perf_counter() - wall0
        captured.append((rig.data.time, {cam: rig.render(cam) for cam in rig.camera_names}))
        sheet = montage(captured[-cfg.montage_rows :], rig.camera_names)
        montage_path = cfg.out / "montage.png"
        sheet.save(montage_path)
        result = DemoResult(
            montage=str(montage_path),
            summary=str(cfg.out / "summary.json"),
            seed=cfg.seed,
            stages=dict(rig.tracker.reached),
            success=bool(rig.tracker.success),
            sim_seconds=float(rig.data.time),
            wall_seconds=wall,
            real_time_factor=float(rig.data.time) / wall,
            control_steps=steps[0],
            clamped_commands=rig.filter.counts["clamped"],
            rate_limited_commands=rig.filter.counts["rate_limited"],
        )
        Path(result.summary).write_text(json.dumps(asdict(result), indent=2) + "\n")
        log(
            f"[demo] done: success={result.success} stages={result.stages} "
            f"sim {result.sim_seconds:.1f}s in {wall:.1f}s wall (x{result.real_time_factor:.2f} real time, "
            f"3 cameras at {cfg.image_size}px every step)"
        )
        log(f"[demo] montage: {montage_path}")
        return result
    finally:
        rig.close()
