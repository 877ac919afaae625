"""A recording soak: ``lima-teleop record`` on the simulated rig for a long stretch, watched from outside.

A lab session records for hours beside other work; a leak, a file handle left open per episode or a
writer that slowly falls behind shows only then. This runs the real command (a child process, three
cameras, the scripted expert, paced in real time with ``--realtime``) episode after episode, and every
``sample_s`` reads from ``/proc`` what the child holds: resident memory, open file descriptors and
threads. The child's once-a-second log line says the writer's backlog and the dropped frames. At the
end the child is interrupted (the episode in progress is discarded, as Ctrl-C does), and every kept
episode is validated by :func:`recorder.episode_file.inspect_episode`.

Growth is judged on windows, not single samples: a process's RSS steps with the allocator, and open
files rise and fall with each episode's file. Memory growth compares the median RSS of the last
``window_s`` with that of the first ``window_s`` after ``warmup_s``; file and thread growth compare the
maxima of the same two windows.
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from robots.errors import ConfigError
from workflows.errors import HarnessError

__all__ = ["SoakConfig", "SoakReport", "SoakSample", "run_soak"]

_TICK = re.compile(r"\[record\] episode (\d+)/\d+ .* dropped (\d+) +holds (\d+) +backlog (\d+)")
_KEPT = re.compile(r"\[record\] kept (episode_\d+\.h5): (\d+) frames")


@dataclass(frozen=True)
class SoakConfig:
    out: Path  # episodes go to out/episodes, the child's log to out/record.log
    minutes: float = 60.0  # how long the child records
    task: str = "stack_cup"
    image_size: int = 224  # three cameras of this size, px
    episode_seconds: float = 60.0  # an episode rolls over after this, or when the expert is done
    sample_s: float = 5.0  # how often /proc is read
    warmup_s: float = 60.0  # imports, JIT and first allocations settle before the baseline window
    window_s: float = 300.0  # the baseline and final windows
    seed: int = 0

    def __post_init__(self) -> None:
        if not self.minutes > 0 or not self.sample_s > 0 or self.window_s <= 0 or self.warmup_s < 0:
            raise ConfigError(
                f"soak: minutes, sample_s and window_s must be > 0 and warmup_s >= 0, got {self.minutes}, "
                f"{self.sample_s}, {self.window_s}, {self.warmup_s}"
            )
        if self.warmup_s + 2 * self.window_s > 60 * self.minutes:
            raise ConfigError(
                f"soak: {self.minutes} min cannot hold the warm-up ({self.warmup_s} s) and two "
                f"{self.window_s} s windows"
            )


@dataclass
class SoakSample:
    t_s: float  # since the child started
    rss_kb: int
    open_files: int
    threads: int
    backlog: int  # frames waiting for the disk at the child's last log line
    episode: int  # the episode the child was recording


@dataclass
class SoakReport:
    config: dict
    command: list[str]
    samples: list[SoakSample]
    # per kept episode: file, frames (and those the recorder logged), dropped and late frames, valid, error
    episodes: list[dict]
    wall_s: float
    returncode: int
    log_tail: list[str] = field(default_factory=list)

    def _window(self, last: bool) -> list[SoakSample]:
        c = self.config
        if last:
            return [s for s in self.samples if s.t_s >= self.samples[-1].t_s - c["window_s"]]
        lo = c["warmup_s"]
        return [s for s in self.samples if lo <= s.t_s < lo + c["window_s"]]

    def _real_time_fraction(self) -> float:
        """Frame intervals recorded over those the episodes' wall time holds at the nominal rate: below 1
        the loop ran behind the clock (every tick still recorded, later than due, and counted late)."""
        due = sum(e["fps"] * e["duration_s"] for e in self.episodes)
        return sum(max(e["frames"] - 1, 0) for e in self.episodes) / due if due > 0 else 0.0

    def summary(self) -> dict:
        first, last = self._window(False), self._window(True)
        if not first or not last:
            raise HarnessError("soak: too few samples for the baseline and final windows")
        rss0, rss1 = (float(np.median([s.rss_kb for s in w])) for w in (first, last))
        return {
            "minutes": self.wall_s / 60,
            "episodes_kept": len(self.episodes),
            "episodes_valid": sum(e["valid"] for e in self.episodes),
            "frames": sum(e["frames"] for e in self.episodes),
            "dropped_frames": sum(e["dropped_frames"] for e in self.episodes),
            "late_frames": sum(e["late_frames"] for e in self.episodes),
            "late_ticks": sum(e["late_ticks"] for e in self.episodes),
            "frames_unlike_log": sum(e["frames"] != e["logged_frames"] for e in self.episodes),
            "real_time_fraction": self._real_time_fraction(),
            "slow_unflagged": sum(
                e["frames"] - 1 < 0.95 * e["fps"] * e["duration_s"] and e["late_ticks"] == 0
                for e in self.episodes
            ),
            "mean_episode_s": float(np.mean([e["duration_s"] for e in self.episodes] or [0.0])),
            "rss_first_mb": rss0 / 1024,
            "rss_last_mb": rss1 / 1024,
            "rss_growth_pct": 100 * (rss1 - rss0) / rss0,
            "open_files_first_max": max(s.open_files for s in first),
            "open_files_last_max": max(s.open_files for s in last),
            "threads_first_max": max(s.threads for s in first),
            "threads_last_max": max(s.threads for s in last),
            "backlog_max": max(s.backlog for s in self.samples),
        }

    def to_json(self) -> dict:
        return {
            "config": self.config,
            "command": self.command,
            "summary": self.summary(),
            "wall_s": self.wall_s,
            "returncode": self.returncode,
            "episodes": self.episodes,
            "samples": [asdict(s) for s in self.samples],
            "log_tail": self.log_tail,
        }


def _default_sigint() -> None:
    """In the child before exec: Ctrl-C's default, so the recorder's own handler is installed even when
    this process was started with SIGINT ignored (any background job of a non-interactive shell)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _proc_sample(pid: int) -> tuple[int, int, int]:
    """(VmRSS kB, open file descriptors, threads) of a live process."""
    rss = threads = 0
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            rss = int(line.split()[1])
        elif line.startswith("Threads:"):
            threads = int(line.split()[1])
    return rss, len(os.listdir(f"/proc/{pid}/fd")), threads


class _LogReader(threading.Thread):
    """Reads the child's output: the latest backlog and episode, every line into the log file."""

    def __init__(self, stream, log_path: Path):
        super().__init__(name="soak-log", daemon=True)
        self.stream, self.log_path = stream, log_path
        self.backlog = self.episode = 0
        self.kept: dict[str, int] = {}  # file name -> the frames the recorder said it kept there
        self.tail: list[str] = []

    def run(self) -> None:
        with self.log_path.open("w") as log:
            for line in self.stream:
                log.write(line)
                m = _TICK.search(line)
                if m:
                    self.episode, self.backlog = int(m.group(1)), int(m.group(4))
                if k := _KEPT.search(line):
                    self.kept[k.group(1)] = int(k.group(2))
                self.tail = (self.tail + [line.rstrip()])[-40:]


def record_command(config: SoakConfig) -> list[str]:
    """The ``lima-teleop record`` command the soak runs."""
    return [
        sys.executable, "-m", "workflows.teleop_cli", "record", "--rig", "sim", "--task", config.task,
        "--operator", "scripted", "--episodes", "1000000", "--seconds", f"{config.episode_seconds:g}",
        "--auto", "--realtime", "--image-size", str(config.image_size), "--seed", str(config.seed),
        "--out", str(config.out / "episodes"),
    ]  # fmt: skip


def run_soak(config: SoakConfig, log=print) -> SoakReport:
    """Record for ``config.minutes``, sampling the child; then validate every kept episode."""
    from recorder.episode_file import inspect_episode

    config.out.mkdir(parents=True, exist_ok=True)
    if any((config.out / "episodes").glob("episode_*")):
        raise ConfigError(f"soak: {config.out / 'episodes'} already holds episodes; give an empty folder")
    cmd = record_command(config)
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"), PYTHONUNBUFFERED="1")
    t0 = time.monotonic()
    child = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env,
                             preexec_fn=_default_sigint)  # fmt: skip
    reader = _LogReader(child.stdout, config.out / "record.log")
    reader.start()
    samples: list[SoakSample] = []
    try:
        next_t = 0.0
        while (t := time.monotonic() - t0) < 60 * config.minutes:
            if child.poll() is not None:
                tail = reader.tail[-5:]
                raise HarnessError(f"soak: the recorder exited early ({child.returncode}): {tail}")
            if t >= next_t:
                rss, files, threads = _proc_sample(child.pid)
                samples.append(SoakSample(t, rss, files, threads, reader.backlog, reader.episode))
                if len(samples) % max(1, round(60 / config.sample_s)) == 0:
                    log(f"[soak] {t / 60:5.1f} min  episode {reader.episode}  RSS {rss / 1024:.0f} MB  "
                        f"files {files}  threads {threads}  backlog {reader.backlog}")  # fmt: skip
                next_t += config.sample_s
            time.sleep(min(0.5, max(0.0, next_t - (time.monotonic() - t0))))
    finally:
        if child.poll() is None:
            child.send_signal(signal.SIGINT)  # as Ctrl-C: the episode in progress is discarded
            try:
                child.wait(timeout=60)
            except subprocess.TimeoutExpired:
                child.kill()
                child.wait()
        reader.join(timeout=10)
    wall = time.monotonic() - t0
    episodes = [
        _check(p, inspect_episode) | {"logged_frames": reader.kept.get(p.name, -1)}
        for p in sorted((config.out / "episodes").glob("episode_*.h5"))
    ]
    return SoakReport(asdict(config) | {"out": str(config.out)}, cmd, samples, episodes, wall,
                      child.returncode, reader.tail)  # fmt: skip


def _check(path: Path, inspect_episode) -> dict:
    try:
        s = inspect_episode(path)
    except Exception as exc:  # a file that fails validation is reported, not skipped
        return {"file": path.name, "valid": False, "error": f"{type(exc).__name__}: {exc}", "frames": 0,
                "dropped_frames": 0, "late_frames": 0, "late_ticks": 0, "duration_s": 0.0,
                "fps": 0.0}  # fmt: skip
    return {
        "file": path.name, "valid": s.status == "complete", "error": "", "frames": s.frames,
        "dropped_frames": int(s.counts.get("dropped_frames", 0)), "late_frames": s.late_frames,
        "late_ticks": int(s.counts.get("late_ticks", 0)), "duration_s": s.duration_s, "fps": s.fps_nominal,
    }  # fmt: skip


def write_report(report: SoakReport, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report.to_json(), indent=1))
