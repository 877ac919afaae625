"""``RateGovernor``: the dashboard slows its updates while the control loop falls behind.

Every scene update makes each open browser tab re-render (viser renders on demand), and on a machine
without a GPU those renders share the CPUs with the control loop. The loop matters more than the view,
so the dashboard watches the loop's achieved rate (from the samples it publishes) and scales its own
update rates multiplicatively down while the loop runs slow, then back up additively once it keeps up
(AIMD, as congestion control does). The loop itself never waits either way.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from robots.errors import ConfigError


@dataclass
class RateGovernor:
    nominal_hz: float = 30.0  # the control loop's rate when it keeps up
    slow_below: float = 0.97  # loop rate / nominal under which the dashboard backs off
    fast_above: float = 0.99  # ... and over which it speeds up again
    decrease: float = 0.6  # multiplicative back-off per adjustment
    increase: float = 0.05  # additive recovery per adjustment
    min_scale: float = 0.1  # never slower than this fraction of the configured rates
    interval_s: float = 0.5  # at most one adjustment per interval (the rate estimate needs time)
    scale: float = field(default=1.0, init=False)  # the factor applied to the configured update rates
    backoffs: int = field(default=0, init=False)  # times it slowed down

    def __post_init__(self) -> None:
        if not self.nominal_hz > 0:
            raise ConfigError(f"nominal_hz must be > 0, got {self.nominal_hz}")
        if not 0 < self.slow_below <= self.fast_above <= 1:
            raise ConfigError(
                f"need 0 < slow_below <= fast_above <= 1, got {self.slow_below}, {self.fast_above}"
            )
        if not 0 < self.decrease < 1 or not 0 < self.increase <= 1 or not 0 < self.min_scale <= 1:
            raise ConfigError("decrease must be in (0, 1), increase and min_scale in (0, 1]")
        self._last_s: float | None = None

    def reset(self) -> None:
        """Full rates again (no loop is running: the next one starts unthrottled)."""
        self.scale, self._last_s = 1.0, None

    def update(self, loop_hz: float, now_s: float) -> float:
        """Feed the loop's recent rate (NaN: unknown, e.g. no loop running); returns the scale."""
        if loop_hz != loop_hz:
            return self.scale
        if self._last_s is not None and now_s - self._last_s < self.interval_s:
            return self.scale
        ratio = loop_hz / self.nominal_hz
        if ratio < self.slow_below and self.scale > self.min_scale:
            self.scale = max(self.min_scale, self.scale * self.decrease)
            self.backoffs += 1
        elif ratio > self.fast_above and self.scale < 1.0:
            self.scale = min(1.0, self.scale + self.increase)
        self._last_s = now_s
        return self.scale
