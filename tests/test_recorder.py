"""Episode files: schema round trip, recovery after SIGKILL, a full disk, truncated and corrupt files."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import h5py
import numpy as np
import pytest
from episode_fakes import CAMS, META, fake_obs

from recorder.episode_file import inspect_episode, load_episode, recover_directory
from recorder.episode_writer import EpisodeWriter, RecorderConfig
from recorder.errors import EpisodeFormatError, RecorderError

BIN = Path(sys.executable).parent


def test_round_trip(tmp_path):
    w = EpisodeWriter(tmp_path, META, RecorderConfig(flush_interval_s=0.1))
    obs = [fake_obs(k) for k in range(40)]
    for k, o in enumerate(obs):
        w.add_frame(o, np.full(56, k + 0.5), t_ns=o.t_ns)
        w.add_operator_sample("glove_left", o.t_ns, np.full(20, 0.1 * k), True)
    w.add_operator_sample("clutch", 5, 1.0, True)
    for j in range(100):  # servo-rate joint state, 125 Hz beside the 30 fps frames
        w.add_servo_state(1_000_000_000 + j * 8_000_000, np.full(56, float(j)))
    path = w.finish(success=True, stages={"grasp_cup": True, "stack_cup": False}, counts={"late_ticks": 0})
    assert path.name == "episode_000000.h5" and not w.partial_path.exists()
    s = inspect_episode(path)
    assert (s.frames, s.status, s.success, s.task) == (40, "complete", True, "stack_cup")
    assert s.stages == {"grasp_cup": True, "stack_cup": False} and s.fps_achieved == pytest.approx(
        30, rel=1e-3
    )
    e = load_episode(path)
    np.testing.assert_array_equal(e["state"][:, 0], np.arange(40))
    np.testing.assert_array_equal(e["action"][:, 0], np.arange(40) + 0.5)
    np.testing.assert_array_equal(e["t_ns"], [o.t_ns for o in obs])
    for c in CAMS:
        mse = np.mean(
            (e["images"][c].astype(float) - np.stack([o.images[c] for o in obs]).astype(float)) ** 2
        )
        psnr = 10 * np.log10(255**2 / mse)
        assert e["images"][c].shape == (40, 64, 64, 3) and psnr > 30, psnr  # JPEG q90: lossy, but close
    np.testing.assert_allclose(e["operator"]["glove_left"]["value"][:, 0], 0.1 * np.arange(40))
    np.testing.assert_array_equal(e["servo_state"]["value"][:, 3], np.arange(100))
    assert s.servo_samples == 100
    assert json.loads(e["attrs"]["calibration_profile"]) == {"x": 1}
    # readable by plain h5py, as documented
    with h5py.File(path) as f:
        assert f["frames/state"].shape == (40, 56) and f.attrs["schema"] == "lima-episode"
    # the next episode gets the next index
    w2 = EpisodeWriter(tmp_path, META)
    assert w2.index == 1
    w2.discard()
    assert not list(tmp_path.glob("*.partial"))


CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    sys.path.insert(0, {tests!r})
    from episode_fakes import fake_obs, META
    from recorder.episode_writer import EpisodeWriter, RecorderConfig
    w = EpisodeWriter({out!r}, META, RecorderConfig(flush_interval_s=0.2))
    k = 0
    while True:
        o = fake_obs(k)
        w.add_frame(o, np.zeros(56), t_ns=o.t_ns)
        k += 1
        print(k, flush=True)
        time.sleep(0.02)
    """
)


def test_sigkill_mid_episode_is_recovered(tmp_path):
    code = CHILD.format(tests=str(Path(__file__).parent), out=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    lines: list[str] = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 60:
        line = proc.stdout.readline()  # type: ignore[union-attr]
        if not line:
            break
        lines.append(line)
        if len(lines) >= 60:  # about 1.2 s of recording
            break
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    queued = int(lines[-1])
    partial = list(tmp_path.glob("*.h5.partial"))
    assert len(partial) == 1
    with pytest.raises(EpisodeFormatError):  # never mistaken for a finished one: it is not a .h5
        load_episode(tmp_path / "episode_000000.h5")
    results = recover_directory(tmp_path)
    assert results[0].result is not None, results[0].message
    s = inspect_episode(results[0].result)
    assert s.status == "recovered"
    # at most the last flush interval (0.2 s = 10 frames at 50 Hz) plus the encoder queue is lost
    assert queued - 25 <= s.frames <= queued, (queued, s.frames)
    e = load_episode(results[0].result, images=True)
    np.testing.assert_array_equal(e["state"][:, 0], np.arange(s.frames))  # nothing altered
    r = subprocess.run(
        [str(BIN / "lima-teleop"), "inspect", results[0].result], capture_output=True, text=True, check=False
    )
    assert r.returncode == 0 and "recovered" in r.stdout


@pytest.fixture
def tiny_disk(tmp_path):
    if os.geteuid() != 0:
        pytest.skip("mounting a size-limited tmpfs needs root (CI runs as root)")
    mnt = tmp_path / "disk"
    mnt.mkdir()
    subprocess.run(["mount", "-t", "tmpfs", "-o", "size=3m", "tmpfs", str(mnt)], check=True)
    yield mnt
    if subprocess.run(["umount", str(mnt)], check=False).returncode != 0:
        subprocess.run(["umount", "-l", str(mnt)], check=False)  # still busy: detach lazily


def test_full_disk_gives_a_clear_error_and_keeps_earlier_episodes(tiny_disk):
    cfg = RecorderConfig(flush_interval_s=0.05, min_free_bytes=1_000_000)
    w = EpisodeWriter(tiny_disk, META, cfg)
    for k in range(5):
        w.add_frame(fake_obs(k, 32), np.zeros(56))
    first = w.finish(success=False)
    before = first.read_bytes()
    w = EpisodeWriter(tiny_disk, META, cfg)
    with pytest.raises(RecorderError, match=r"episode_000001.*disk nearly full"):
        for k in range(5000):  # 96 px noise images: ~70 kB per frame, far more than 3 MB in all
            w.add_frame(fake_obs(k, 96, noise=True), np.zeros(56))
            time.sleep(0.001)
        w.finish()
    assert first.read_bytes() == before
    assert inspect_episode(first).frames == 5
    # what the failed episode flushed before it stopped is kept (recover it once there is room again)
    partial = tiny_disk / "episode_000001.h5.partial"
    s = inspect_episode(partial)
    assert s.status == "recording" and s.frames > 0


def test_truncated_and_corrupt_files_give_clear_errors(tmp_path):
    w = EpisodeWriter(tmp_path, META)
    for k in range(10):
        w.add_frame(fake_obs(k), np.zeros(56))
    path = w.finish()
    data = path.read_bytes()
    trunc = tmp_path / "trunc.h5"
    trunc.write_bytes(data[: len(data) // 3])
    with pytest.raises(EpisodeFormatError, match="truncated or corrupt"):
        inspect_episode(trunc)
    garbage = tmp_path / "garbage.h5"
    garbage.write_bytes(b"\\x00" * 4096)
    with pytest.raises(EpisodeFormatError, match="not a readable HDF5 file"):
        inspect_episode(garbage)
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["schema"] = "something"
    with pytest.raises(EpisodeFormatError, match="missing root attribute"):
        inspect_episode(other)
    r = subprocess.run(
        [str(BIN / "lima-teleop"), "inspect", str(trunc)], capture_output=True, text=True, check=False
    )
    assert r.returncode == 2 and "truncated or corrupt" in r.stderr and "Traceback" not in r.stderr


def test_record_cli_on_the_simulated_rig(tmp_path):
    r = subprocess.run(
        [str(BIN / "lima-teleop"), "record", "--episodes", "2", "--seconds", "1", "--out", str(tmp_path),
         "--image-size", "64"],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    files = sorted(tmp_path.glob("episode_*.h5"))
    assert len(files) == 2
    s = inspect_episode(files[0])
    assert (
        s.frames == 30 and s.operator_samples["wrist_left"] > 100 and s.operator_samples["glove_right"] > 80
    )
    e = load_episode(files[1], images=False)
    assert np.all(np.isfinite(e["state"])) and np.abs(np.diff(e["action"], axis=0)).max() > 0


def test_object_poses_round_trip_and_survive_recovery(tmp_path):
    import dataclasses

    from recorder.episode_file import recover_file

    meta = dataclasses.replace(META, object_names=("red_cup", "blue_cup"))
    w = EpisodeWriter(tmp_path, meta, RecorderConfig(flush_interval_s=0.05))
    poses = [
        {"red_cup": np.r_[0.1 * k, 0, 0, 1, 0, 0, 0], "blue_cup": np.r_[0, 0.2 * k, 0, 1, 0, 0, 0]}
        for k in range(12)
    ]
    for k in range(12):
        w.add_frame(fake_obs(k), np.zeros(56), object_poses=poses[k])
    with pytest.raises(RecorderError, match="blue_cup"):
        w.add_frame(fake_obs(12), np.zeros(56), object_poses={"red_cup": poses[0]["red_cup"]})
    path = w.finish()
    e = load_episode(path, images=False)
    assert e["object_names"] == ["red_cup", "blue_cup"] and e["object_poses"].shape == (12, 2, 7)
    np.testing.assert_array_equal(e["object_poses"][:, 0, 0], 0.1 * np.arange(12))
    np.testing.assert_array_equal(e["object_poses"][:, 1, 1], 0.2 * np.arange(12))
    assert inspect_episode(path).frames == 12
    # a partial file whose object poses ran one frame ahead of t_ns is trimmed to the complete frames
    partial = tmp_path / "episode_000009.h5.partial"
    partial.write_bytes(path.read_bytes())
    with h5py.File(partial, "a") as f:
        f.attrs["status"] = "recording"
        ds = f["frames/object_poses"]
        ds.resize((13, 2, 7))
    rec = recover_file(partial)
    assert rec.frames == 12 and load_episode(rec.result, images=False)["object_poses"].shape == (12, 2, 7)
    # names and poses that disagree are a format error naming both
    with h5py.File(path, "a") as f:
        f.attrs["object_names"] = json.dumps(["red_cup"])
    with pytest.raises(EpisodeFormatError, match="object_names"):
        inspect_episode(path)


def test_labels_from_frame_decided_while_recording_is_written_at_finish(tmp_path):
    # a takeover on a cue: the demonstrator's labels start where the expert stepped in, known only then
    w = EpisodeWriter(tmp_path, META)
    for k in range(10):
        w.add_frame(fake_obs(k), np.zeros(56))
    path = w.finish(success=True, labels_from_frame=6)
    assert inspect_episode(path).labels_from_frame == 6
    w = EpisodeWriter(tmp_path, META)
    for k in range(4):
        w.add_frame(fake_obs(k), np.zeros(56))
    with pytest.raises(RecorderError, match="labels_from_frame 4 outside the 4 frames recorded"):
        w.finish(labels_from_frame=4)
    assert w.partial_path.exists() and not w.final_path.exists()  # not finished, and nothing lost
    with h5py.File(w.partial_path) as f:
        assert f["frames/state"].shape[0] == 4
