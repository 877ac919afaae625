"""Sustained recording: three 480x640 camera streams at 30 fps plus joint state at 125 Hz, for 60 s,
ours (``EpisodeWriter``) side by side with LeRobot's own recording path (``LeRobotDataset.add_frame`` /
``save_episode`` / ``finalize``, its default settings) on the same frames, in one run.

    .venv/bin/python -m benchmarks.bench_recording [--seconds 60] [--out benchmarks/results/recording.md]

Frames are rendered by SimRig during a scripted Stack Cup motion (a pool of distinct frame sets, cycled,
so rendering is not what is measured). The producer is paced at 30 fps like a live session. Reported:
frames offered / written / dropped, wall time until the episode is final on disk, throughput (frames
per wall second), bytes per minute of data. LeRobot has no servo-rate stream; it gets the 30 Hz state.
"""

from __future__ import annotations

import argparse
import json
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np


def _pool(n: int) -> list[dict[str, np.ndarray]]:
    from robots.sim_rig import SimRig, SimRigConfig
    from robots.tasks.stack_cup_script import StackCupScript

    with SimRig(SimRigConfig(image_size=(480, 640))) as rig:
        rig.reset(1)
        traj = StackCupScript(rig).grasp_phase()
        frames = []
        for k in range(n):
            rig.command(traj.at((k + 1) * traj.duration / n))
            rig.step()
            frames.append({c: rig.render(c) for c in rig.camera_names})
        return frames


def _dir_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def run_ours(pool, seconds: float, out: Path, paced: bool = True) -> dict:
    from recorder.episode_file import inspect_episode
    from recorder.episode_writer import EpisodeMeta, EpisodeWriter, RecorderConfig
    from robots.rig import Observation

    cams = tuple(pool[0])
    w = EpisodeWriter(out, EpisodeMeta("stack_cup", "bench", 30.0, cams), RecorderConfig())
    n = round(seconds * 30)
    t0 = time.monotonic_ns()
    late = 0
    servo_next = 0
    for k in range(n):
        due = t0 + k * 33_333_333
        while paced and (wait := due - time.monotonic_ns()) > 0:
            time.sleep(wait * 1e-9)
        if paced and time.monotonic_ns() - due > 16_666_666:
            late += 1
        now = time.monotonic_ns() if paced else due
        while not paced and w.backlog >= w.config.queue_frames - 2:  # capacity: offer as fast as it drains
            time.sleep(0.001)
        while servo_next <= now - t0:  # 125 Hz servo state, as a UR CB3 streams it
            w.add_servo_state(t0 + servo_next, np.full(56, servo_next * 1e-9))
            servo_next += 8_000_000
        imgs = pool[k % len(pool)]
        obs = Observation(
            t_ns=now, q=np.full(56, float(k)), qd=np.zeros(56), images=imgs,
            image_t_ns=dict.fromkeys(cams, now),
            pose_base_wrist={s: np.array([0, 0, 0, 1, 0, 0, 0.0]) for s in ("left", "right")},
            p_wrist_fingertips={s: np.zeros((5, 3)) for s in ("left", "right")},
        )  # fmt: skip
        w.add_frame(obs, np.zeros(56), t_ns=now)
    t_fed = time.monotonic_ns()
    path = w.finish()
    wall = (time.monotonic_ns() - t0) * 1e-9
    s = inspect_episode(path)
    return {
        "frames_offered": n,
        "frames_written": s.frames,
        "dropped_frames": w.counts["dropped_frames"],
        "late_ticks": late,
        "servo_samples": s.servo_samples,
        "wall_s": wall,
        "finish_blocked_s": (time.monotonic_ns() - t_fed) * 1e-9,
        "throughput_fps": s.frames / wall,
        "mb_per_min": path.stat().st_size / 1e6 / (n / 30 / 60),
    }


def codec_comparison(pool) -> dict:
    """Encode the same frames as JPEG q90 (OpenCV), HDF5 lzf and HDF5 gzip-1: time and bytes, 2 cores."""
    import h5py

    from recorder.image_codec import decode_jpeg, encode_jpeg

    frames = [img for fs in pool for img in fs.values()]
    out = {}
    t = time.perf_counter()
    jpegs = [encode_jpeg(f, 90) for f in frames]
    dt = time.perf_counter() - t
    mse = np.mean(
        [
            np.mean((decode_jpeg(j).astype(float) - f.astype(float)) ** 2)
            for j, f in zip(jpegs, frames, strict=True)
        ]
    )
    kb = sum(j.size for j in jpegs) / 1e3 / len(frames)
    out["jpeg_q90"] = {
        "ms_per_image": 1e3 * dt / len(frames),
        "kb_per_image": kb,
        "psnr_db": 10 * np.log10(255**2 / mse),
    }
    for name, kw in (
        ("hdf5_lzf", {"compression": "lzf"}),
        ("hdf5_gzip1", {"compression": "gzip", "compression_opts": 1}),
    ):
        path = Path(tempfile.mkdtemp()) / "c.h5"
        t = time.perf_counter()
        with h5py.File(path, "w") as f:
            ds = f.create_dataset(
                "x", shape=(len(frames), *frames[0].shape), dtype="u1", chunks=(1, *frames[0].shape), **kw
            )
            for i, fr in enumerate(frames):
                ds[i] = fr
        dt = time.perf_counter() - t
        kb = path.stat().st_size / 1e3 / len(frames)
        out[name] = {"ms_per_image": 1e3 * dt / len(frames), "kb_per_image": kb, "psnr_db": float("inf")}
        shutil.rmtree(path.parent, ignore_errors=True)
    return out


def reader_throughput(directory: Path) -> dict:
    from recorder.dataset import EpisodeDataset, WindowConfig

    ds = EpisodeDataset(directory, WindowConfig(chunk=32, future_offsets=(32,), image_size=224))
    n = min(300, len(ds))
    t = time.perf_counter()
    for i in range(n):
        ds[(i * 7) % len(ds)]
    return {
        "items_per_s": n / (time.perf_counter() - t),
        "views_per_item": 2 * len(ds.cameras),
        "image_size": 224,
    }


def run_lerobot(pool, seconds: float, out: Path) -> dict:
    from lerobot.datasets.lerobot_dataset import LeRobotDataset

    from recorder.lerobot_export import lerobot_features

    cams = tuple(pool[0])
    h, w_ = pool[0][cams[0]].shape[:2]
    ds = LeRobotDataset.create("local/bench", fps=30, features=lerobot_features(cams, (h, w_)), root=out,
                               use_videos=True, image_writer_threads=4)  # fmt: skip
    n = round(seconds * 30)
    t0 = time.monotonic_ns()
    late = 0
    for k in range(n):
        due = t0 + k * 33_333_333
        while (wait := due - time.monotonic_ns()) > 0:
            time.sleep(wait * 1e-9)
        if time.monotonic_ns() - due > 16_666_666:
            late += 1
        frame = {f"observation.images.{c}": pool[k % len(pool)][c] for c in cams}
        frame["observation.state"] = np.full(56, float(k), np.float32)
        frame["action"] = np.zeros(56, np.float32)
        frame["task"] = "bench"
        ds.add_frame(frame)
    t_fed = time.monotonic_ns()
    ds.save_episode()
    ds.finalize()
    wall = (time.monotonic_ns() - t0) * 1e-9
    check = LeRobotDataset("local/bench", root=out, video_backend="pyav")
    return {
        "frames_offered": n,
        "frames_written": len(check),
        "dropped_frames": n - len(check),
        "late_ticks": late,
        "wall_s": wall,
        "finish_blocked_s": (time.monotonic_ns() - t_fed) * 1e-9,
        "throughput_fps": len(check) / wall,
        "mb_per_min": _dir_bytes(out) / 1e6 / (n / 30 / 60),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    ap.add_argument("--pool", type=int, default=90, help="distinct rendered frame sets to cycle through")
    ap.add_argument("--out", type=Path, default=Path("benchmarks/results/recording.md"))
    args = ap.parse_args()
    from workflows.machine import describe

    tmp = Path(tempfile.mkdtemp(prefix="lima_rec_bench_"))
    pool = _pool(args.pool)
    results = {"machine": describe(), "seconds": args.seconds, "resolution": "480x640", "cameras": 3}
    try:
        results["ours"] = run_ours(pool, args.seconds, tmp / "ours")
        results["reader"] = reader_throughput(tmp / "ours")
        results["ours_unpaced"] = run_ours(pool, args.seconds, tmp / "ours_unpaced", paced=False)
        results["codecs"] = codec_comparison(pool[:30])
        results["lerobot_default"] = run_lerobot(pool, args.seconds, tmp / "lerobot")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    o, lr = results["ours"], results["lerobot_default"]
    results["throughput_ratio"] = o["throughput_fps"] / lr["throughput_fps"]
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(results, indent=2) + "\n")
    m = results["machine"]

    def row(name, r):
        cells = [
            name, r["frames_offered"], r["frames_written"], r["dropped_frames"], r["late_ticks"],
            f"{r['wall_s']:.1f}", f"{r['finish_blocked_s']:.1f}", f"{r['throughput_fps']:.1f}",
            f"{r['mb_per_min']:.0f}",
        ]  # fmt: skip
        return "| " + " | ".join(str(c) for c in cells) + " |"

    lines = [
        "# Sustained recording (three 480x640 cameras at 30 fps + 56-d state at 125 Hz)",
        "",
        f"Machine: {m['cpu']}, {m['logical_cpus']} logical CPUs (both used), "
        f"Python {m['python']}. "
        f"{args.seconds:.0f} s of data, producer paced at 30 fps, rendered Stack Cup frames.",
        "",
        "Command: `.venv/bin/python -m benchmarks.bench_recording`",
        "",
        "| writer | frames offered | written | dropped | late ticks | wall until final, s "
        "| finish blocked, s | throughput, frames/s | MB per minute |",
        "|---|---|---|---|---|---|---|---|---|",
        row("ours: EpisodeWriter (HDF5 SWMR, JPEG q90)", o),
        row("peer: LeRobot 0.6.1 add_frame/save_episode (defaults)", lr),
        row("ours, unpaced (frames offered as fast as the writer drains: capacity)", results["ours_unpaced"]),
        "",
        "Throughput ratio ours / LeRobot (both paced like a live session): "
        f"**{results['throughput_ratio']:.2f}x**; "
        f"ours' own capacity, unpaced: {results['ours_unpaced']['throughput_fps']:.1f} frames/s "
        f"({results['ours_unpaced']['throughput_fps'] / lr['throughput_fps']:.1f}x LeRobot). Ours also wrote "
        f"{o['servo_samples']} servo-rate state samples.",
        "",
        "## Image codec, measured on the same frames (why JPEG)",
        "",
        "| codec | ms per 480x640 image | kB per image | PSNR, dB |",
        "|---|---|---|---|",
        *[
            f"| {k} | {v['ms_per_image']:.2f} | {v['kb_per_image']:.0f} | {v['psnr_db']:.1f} |"
            for k, v in results["codecs"].items()
        ],
        "",
        f"Training-side reader on the recorded episode: {results['reader']['items_per_s']:.0f} items/s "
        f"({results['reader']['views_per_item']} JPEG views decoded and resized to 224 px per item, "
        "one process).",
        "",
    ]
    args.out.write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
