"""The asynchronous dual-system runtime (paper, Sec. 3.4).

Every control step the Refiner runs on the newest observation with the cached intent Z_int. Every
``delta_t`` steps a Dreamer refresh is started on its own worker thread (and CUDA stream on a GPU);
while it runs, the Refiner keeps using the previous intent, and the new one replaces it when ready.
The very first step waits for the first intent. ``asynchronous=False`` (the ablation) runs the Dreamer
inline every step. Counters say exactly when each system ran, and ``intent_obs`` which observation
the intent in use came from (its age shifts the Refiner's prior, :mod:`lima.intent_lag`).

On a CPU the two systems share the cores, so where their threads go decides how much the overlap buys
(:class:`RuntimeThreads`). PyTorch's OpenMP thread count is per calling thread, and a thread it did not
start (the Dreamer's worker) begins with one OpenMP thread per core: left alone, the Dreamer and the
Refiner together run more compute threads than there are cores.
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import NamedTuple

import torch

from robots.errors import ConfigError


@dataclass
class RuntimeStats:
    steps: int = 0
    dreamer_started_at: list[int] = field(default_factory=list)  # control steps at which a refresh began
    refiner_calls: int = 0
    dreamer_s: list[float] = field(default_factory=list)  # wall time of each Dreamer run
    refiner_s: list[float] = field(default_factory=list)  # wall time of each Refiner run

    def amortized_latency_s(self, delta_t: int) -> float:
        """(T_D + delta_t * T_R) / delta_t, the paper's amortized per-step latency."""
        if not self.dreamer_s or not self.refiner_s:
            return float("nan")
        td = sum(self.dreamer_s) / len(self.dreamer_s)
        tr = sum(self.refiner_s) / len(self.refiner_s)
        return (td + delta_t * tr) / delta_t


class RuntimeThreads(NamedTuple):
    """Where the runtime's compute runs (CPU). None leaves a setting as PyTorch has it."""

    dreamer: int | None = None  # intra-op threads of the Dreamer's worker thread
    refiner: int | None = None  # intra-op threads of the thread that calls :meth:`AsyncRuntime.step`
    dreamer_nice: int = 0  # added niceness of the Dreamer's worker thread (Linux: per thread)


# what a Policy uses unless told otherwise, chosen by measurement on 2 cores
# (benchmarks/results/lima_tiny.md): the Refiner on both cores, the Dreamer's worker on one. Step wall time
# against synchronous 0.81 (tiny) and 0.75 (a Dreamer as costly as the Refiner), where PyTorch's
# defaults gave 0.94 and 0.71 and one thread each 1.04 and 0.78.
CPU_THREADS = RuntimeThreads(dreamer=1, refiner=2)


class AsyncRuntime:
    """``dream(obs) -> z_int`` slow, ``refine(obs, z_int) -> chunk`` fast."""

    def __init__(
        self,
        dream: Callable[[dict], torch.Tensor],
        refine: Callable[[dict, torch.Tensor], torch.Tensor],
        delta_t: int = 4,
        asynchronous: bool = True,
        threads: RuntimeThreads | None = None,
    ):
        if delta_t < 1:
            raise ConfigError(f"delta_t must be >= 1, got {delta_t}")
        threads = threads or RuntimeThreads()
        for name in ("dreamer", "refiner"):
            n = getattr(threads, name)
            if n is not None and not (isinstance(n, int) and n >= 1):
                raise ConfigError(f"RuntimeThreads.{name} must be an int >= 1 or None, got {n!r}")
        if not (isinstance(threads.dreamer_nice, int) and 0 <= threads.dreamer_nice <= 19):
            raise ConfigError(
                f"RuntimeThreads.dreamer_nice must be an int in [0, 19], got {threads.dreamer_nice!r}"
            )
        self.dream_fn, self.refine_fn, self.delta_t, self.asynchronous = dream, refine, delta_t, asynchronous
        self.threads = threads
        self._pool = self._worker() if asynchronous else None
        self._caller_threads_set = False
        self._lock = threading.Lock()
        self.reset()

    def _worker(self) -> ThreadPoolExecutor:
        return ThreadPoolExecutor(1, thread_name_prefix="dreamer", initializer=self._init_worker)

    def _init_worker(self) -> None:
        if self.threads.dreamer is not None:
            torch.set_num_threads(self.threads.dreamer)
        if self.threads.dreamer_nice and hasattr(os, "setpriority"):
            try:  # on Linux a thread's id names it to setpriority, so this nices the worker alone
                tid = threading.get_native_id()
                os.setpriority(
                    os.PRIO_PROCESS, tid, os.getpriority(os.PRIO_PROCESS, tid) + self.threads.dreamer_nice
                )
            except OSError:
                pass  # not permitted here: the worker keeps the caller's priority

    def set_asynchronous(self, asynchronous: bool) -> None:
        """Switch between the asynchronous runtime and the ablation (the Dreamer on every call)."""
        if asynchronous and self._pool is None:
            self._pool = self._worker()
        self.asynchronous = asynchronous
        self.reset()

    def reset(self) -> None:
        self.stats = RuntimeStats()
        self._z_int: torch.Tensor | None = None
        self._pending: Future | None = None
        self._pending_obs: dict | None = None
        self.intent_obs: dict | None = None  # the observation the intent in use was computed from

    def _run_dreamer(self, obs: dict) -> torch.Tensor:
        t0 = time.perf_counter()
        stream = torch.cuda.Stream() if torch.cuda.is_available() else None
        if stream is not None:
            with torch.cuda.stream(stream):
                z = self.dream_fn(obs)
            stream.synchronize()
        else:
            z = self.dream_fn(obs)
        with self._lock:
            self.stats.dreamer_s.append(time.perf_counter() - t0)
        return z

    def step(self, obs: dict) -> torch.Tensor:
        if not self._caller_threads_set:
            self._caller_threads_set = True
            if self.threads.refiner is not None:
                torch.set_num_threads(self.threads.refiner)
        k = self.stats.steps
        if not self.asynchronous:
            self.stats.dreamer_started_at.append(k)
            self._z_int, self.intent_obs = self._run_dreamer(obs), obs
        else:
            if self._pending is not None and self._pending.done():
                self._take_pending()
            if k % self.delta_t == 0:
                if self._pending is not None:  # the previous refresh is late: wait, never skip one
                    self._take_pending()
                self.stats.dreamer_started_at.append(k)
                self._pending = self._pool.submit(self._run_dreamer, obs)  # type: ignore[union-attr]
                self._pending_obs = obs
            if self._z_int is None:  # the first step has no intent yet
                self._take_pending()
        t0 = time.perf_counter()
        chunk = self.refine_fn(obs, self._z_int)
        self.stats.refiner_s.append(time.perf_counter() - t0)
        self.stats.refiner_calls += 1
        self.stats.steps += 1
        return chunk

    def _take_pending(self) -> None:
        self._z_int = self._pending.result()  # type: ignore[union-attr]
        self.intent_obs, self._pending, self._pending_obs = self._pending_obs, None, None

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True)
