"""Collecting recording folders into one training folder: links, names, left-out failures, refusals."""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from episode_fakes import META, fake_obs

from recorder.dataset import EpisodeDataset, WindowConfig
from recorder.episode_collection import MANIFEST, collect_episodes
from recorder.episode_writer import EpisodeWriter, RecorderConfig
from recorder.errors import EpisodeFormatError

BIN = Path(sys.executable).parent


def _record(directory: Path, outcomes: list[bool], frames: int = 40) -> list[Path]:
    paths = []
    for success in outcomes:
        w = EpisodeWriter(directory, META, RecorderConfig(flush_interval_s=0.1))
        for k in range(frames):
            o = fake_obs(k, 48)
            w.add_frame(o, np.full(56, k + 0.5), t_ns=o.t_ns)
        paths.append(w.finish(success=success))
    return paths


def _digest(p: Path) -> str:
    return hashlib.sha256(p.read_bytes()).hexdigest()


def test_collects_folders_in_order_under_new_names_without_changing_a_byte(tmp_path):
    a = _record(tmp_path / "a", [True, False])
    b = _record(tmp_path / "b", [True])
    before = {p: _digest(p) for p in a + b}
    out = tmp_path / "train"
    c = collect_episodes([tmp_path / "a", tmp_path / "b"], out, successful_only=True)
    assert [n for n, _ in c.linked] == ["episode_000000.h5", "episode_000001.h5"]
    assert [Path(s) for _, s in c.linked] == [a[0].resolve(), b[0].resolve()]
    assert c.skipped_unsuccessful == [str(a[1])]
    assert not c.copied
    for name, src in c.linked:  # the same file on disk, not a copy
        assert (out / name).stat().st_ino == Path(src).stat().st_ino
    assert {p: _digest(p) for p in a + b} == before
    manifest = json.loads((out / MANIFEST).read_text())
    assert manifest["left_out_unsuccessful"] == [str(a[1])]
    ds = EpisodeDataset(out, WindowConfig(chunk=8, future_offsets=(8,), image_size=48))
    assert len(ds.episodes) == 2


def test_keeps_failures_unless_asked_and_refuses_a_folder_that_holds_episodes(tmp_path):
    _record(tmp_path / "a", [True, False])
    c = collect_episodes([tmp_path / "a"], tmp_path / "all")
    assert len(c.linked) == 2 and c.skipped_unsuccessful == []
    with pytest.raises(FileExistsError, match="already holds episodes"):
        collect_episodes([tmp_path / "a"], tmp_path / "all")
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="no finished episodes"):
        collect_episodes([tmp_path / "empty"], tmp_path / "x")


def test_a_broken_file_stops_it_before_anything_is_linked(tmp_path):
    _record(tmp_path / "a", [True])
    (tmp_path / "a" / "episode_000001.h5").write_bytes(b"not hdf5")
    with pytest.raises(EpisodeFormatError, match="not a readable HDF5 file"):
        collect_episodes([tmp_path / "a"], tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_cli_prints_what_it_left_out(tmp_path):
    _record(tmp_path / "a", [False, True])
    r = subprocess.run(
        [str(BIN / "lima-teleop"), "collect", str(tmp_path / "a"), "--out", str(tmp_path / "t"),
         "--successful-only"], capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "1 episodes hard-linked" in r.stdout and "left out 1 recorded with success=False" in r.stdout
    r = subprocess.run(
        [str(BIN / "lima-teleop"), "collect", str(tmp_path / "nope"), "--out", str(tmp_path / "u")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    assert r.returncode == 2 and "no such episode folder" in r.stderr
