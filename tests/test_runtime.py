"""The asynchronous runtime calls the Dreamer exactly every delta_t steps and the Refiner every step."""

from __future__ import annotations

import time

import pytest
import torch

from lima.runtime import AsyncRuntime


@pytest.mark.parametrize("asynchronous", [True, False])
def test_dreamer_every_delta_t_refiner_every_step(asynchronous):
    calls = {"dream": [], "refine": []}

    def dream(obs):
        time.sleep(0.01)
        calls["dream"].append(obs["k"])
        return torch.tensor([float(obs["k"])])

    def refine(obs, z_int):
        calls["refine"].append((obs["k"], float(z_int)))
        return torch.zeros(32, 56)

    rt = AsyncRuntime(dream, refine, delta_t=4, asynchronous=asynchronous)
    for k in range(13):
        rt.step({"k": k})
        time.sleep(0.002)
    rt.close()
    assert len(calls["refine"]) == rt.stats.refiner_calls == 13
    if asynchronous:
        assert rt.stats.dreamer_started_at == [0, 4, 8, 12]
        assert sorted(calls["dream"]) == [0, 4, 8, 12]
        # the Refiner always used an intent no newer than its own step and no older than the last refresh
        for k, z in calls["refine"]:
            assert z <= k and k - z < 2 * 4
        assert calls["refine"][0] == (0, 0.0)  # the first step waited for the first intent
    else:
        assert rt.stats.dreamer_started_at == list(range(13))
    lat = rt.stats.amortized_latency_s(4)
    assert lat > 0
