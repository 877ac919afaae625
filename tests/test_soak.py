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
    unlike = [(e["file"], e["frames"], e["logged_frames"]) for e in report.episodes]
    assert s["frames_unlike_log"] == 0, unlike
    # the rate is the machine's (bench_soak and bench_sim_rig measure it); what must hold on any machine is
    # that a loop behind the clock says so in the episode's counts rather than pass for real time
    assert s["slow_unflagged"] == 0, [e for e in report.episodes if e["late_ticks"] == 0]
    assert s["rss_growth_pct"] < 5.0, s
    assert s["open_files_last_max"] <= s["open_files_first_max"], s
    assert s["threads_last_max"] <= s["threads_first_max"], s


def test_a_soak_too_short_for_its_windows_is_refused(tmp_path):
    from robots.errors import ConfigError

    with pytest.raises(ConfigError, match="cannot hold"):
        SoakConfig(out=tmp_path, minutes=1, warmup_s=60, window_s=120)


def test_a_recording_behind_the_clock_passes_only_when_its_late_ticks_say_so():
    from workflows.soak import SoakReport, SoakSample

    def episode(frames, late_ticks, logged=None):
        return {"file": "e.h5", "valid": True, "frames": frames, "logged_frames": logged or frames,
                "dropped_frames": 0, "late_frames": 0, "late_ticks": late_ticks, "duration_s": 10.0,
                "fps": 30.0}  # fmt: skip

    samples = [SoakSample(t, 1000, 4, 10, 0, 0) for t in range(0, 400, 5)]
    config = {"warmup_s": 60.0, "window_s": 120.0}
    on_time = SoakReport(config, [], samples, [episode(301, 0)], 400.0, 130).summary()
    assert on_time["real_time_fraction"] == 1.0 and on_time["slow_unflagged"] == 0
    behind = [episode(256, 0), episode(256, 200), episode(301, 0, logged=300)]
    s = SoakReport(config, [], samples, behind, 400.0, 130).summary()
    assert s["slow_unflagged"] == 1  # 85% of real time with no late tick counted
    assert s["frames_unlike_log"] == 1
    assert abs(s["real_time_fraction"] - (255 + 255 + 300) / 900) < 1e-12
