"""Ten minutes of ``lima-teleop record`` (three cameras, the expert, real time): nothing drops, grows or
breaks. The hour-long version is ``benchmarks/bench_soak.py``."""

import pytest

from workflows.soak import SoakConfig, run_soak


@pytest.mark.slow
def test_ten_minutes_of_recording_drop_nothing_and_grow_nothing(tmp_path):
    report = run_soak(SoakConfig(out=tmp_path, minutes=10, warmup_s=60, window_s=120), log=lambda _: None)
    s = report.summary()
    assert report.returncode == 130, report.log_tail[-5:]  # interrupted on purpose, and said so
    assert s["episodes_kept"] >= 20  # the expert takes about 13 s an episode
    assert s["episodes_valid"] == s["episodes_kept"], [e for e in report.episodes if not e["valid"]]
    assert s["dropped_frames"] == 0
    assert s["frames"] >= 0.95 * 30 * sum(e["duration_s"] for e in report.episodes)
    assert s["rss_growth_pct"] < 5.0, s
    assert s["open_files_last_max"] <= s["open_files_first_max"], s
    assert s["threads_last_max"] <= s["threads_first_max"], s


def test_a_soak_too_short_for_its_windows_is_refused(tmp_path):
    from robots.errors import ConfigError

    with pytest.raises(ConfigError, match="cannot hold"):
        SoakConfig(out=tmp_path, minutes=1, warmup_s=60, window_s=120)
