"""Regenerate ``robots/sharpa_wave_data.py`` from the vendor's official SharpaWave URDF.

The toolkit never ships the vendor's files; it ships the *numbers* that describe the hand (joint names,
axes, ranges, link offsets, inertials) and simple collision shapes fitted to the official collision
meshes' bounding boxes. Run this only when the vendor publishes a new model:

    python scripts/gen_sharpa_wave_data.py --models ../shared/models/sharpa_wave > robots/sharpa_wave_data.py
"""

from __future__ import annotations

import argparse
import struct
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np


def _stl_vertices(path: Path) -> np.ndarray:
    raw = path.read_bytes()
    n = struct.unpack("<I", raw[80:84])[0]
    if 84 + 50 * n == len(raw):
        rec = np.dtype([("n", "<3f4"), ("v", "<9f4"), ("a", "<u2")])
        return np.frombuffer(raw[84:], dtype=rec, count=n)["v"].reshape(-1, 3).astype(float)
    rows = [line.split()[1:] for line in raw.decode().splitlines() if line.strip().startswith("vertex")]
    return np.array(rows, dtype=float)


def _floats(text: str | None, n: int) -> tuple[float, ...]:
    vals = tuple(float(x) for x in (text or " ".join(["0"] * n)).split())
    assert len(vals) == n, text
    return vals


def _row(v: np.ndarray) -> tuple[float, ...]:
    return tuple(round(float(x), 5) for x in v)


def _shape(lo: np.ndarray, hi: np.ndarray) -> tuple:
    """A capsule along the box's long axis when the link is elongated, else the box itself."""
    ext = hi - lo
    order = np.argsort(ext)[::-1]
    center = (hi + lo) / 2
    if ext[order[0]] > 1.6 * ext[order[1]]:
        radius = float(ext[order[1]] + ext[order[2]]) / 4
        axis = order[0]
        p0, p1 = center.copy(), center.copy()
        p0[axis] = lo[axis] + radius
        p1[axis] = hi[axis] - radius
        return ("capsule", _row(p0), _row(p1), round(radius, 5))
    return ("box", _row(center), _row(ext / 2))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument(
        "--models", type=Path, required=True, help="folder holding left_sharpa_wave/ and right_sharpa_wave/"
    )
    args = ap.parse_args()
    print('"""SharpaWave hand numbers, read from the vendor\'s official URDF (BSD) by')
    print("scripts/gen_sharpa_wave_data.py. Do not edit by hand: regenerate.\n")
    print("Joint rows: (name, type, parent, child, xyz, rpy, axis, lower, upper, effort, velocity).")
    print("Link rows: (name, mass, com_xyz, (ixx, iyy, izz, ixy, ixz, iyz), collision shape or None).")
    print('Collision shapes are fitted to the official collision meshes\' bounding boxes."""\n')
    print("# fmt: off")
    print("# ruff: noqa: E501")
    for side in ("left", "right"):
        urdf = args.models / f"{side}_sharpa_wave" / f"{side}_sharpa_wave_with_flange.urdf"
        root = ET.parse(urdf).getroot()
        joints = []
        for j in root.findall("joint"):
            o, a, lim = j.find("origin"), j.find("axis"), j.find("limit")
            xyz = _floats(o.get("xyz") if o is not None else None, 3)
            rpy = _floats(o.get("rpy") if o is not None else None, 3)
            axis = _floats(a.get("xyz") if a is not None else None, 3)
            lo = float(lim.get("lower")) if lim is not None else 0.0
            hi = float(lim.get("upper")) if lim is not None else 0.0
            eff = float(lim.get("effort")) if lim is not None else 0.0
            vel = float(lim.get("velocity")) if lim is not None else 0.0
            joints.append(
                (
                    j.get("name"),
                    j.get("type"),
                    j.find("parent").get("link"),
                    j.find("child").get("link"),
                    xyz,
                    rpy,
                    axis,
                    lo,
                    hi,
                    eff,
                    vel,
                )
            )
        links = []
        for link in root.findall("link"):
            inertial = link.find("inertial")
            mass, com, inertia = 0.0, (0.0, 0.0, 0.0), (0.0,) * 6
            if inertial is not None:
                mass = float(inertial.find("mass").get("value"))
                com = _floats(inertial.find("origin").get("xyz"), 3)
                i = inertial.find("inertia")
                inertia = tuple(float(i.get(k)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))
            shape = None
            col = link.find("collision")
            if col is not None:
                mesh = col.find("geometry/mesh").get("filename").split("/")[-1]
                verts = _stl_vertices(urdf.parent / "meshes" / mesh)
                co = col.find("origin")
                assert co is None or _floats(co.get("rpy"), 3) == (0.0, 0.0, 0.0), "rotated collision origin"
                off = np.array(_floats(co.get("xyz") if co is not None else None, 3))
                shape = _shape(verts.min(0) + off, verts.max(0) + off)
            links.append((link.get("name"), mass, com, inertia, shape))
        print(f"\n{side.upper()}_JOINTS = (")
        for row in joints:
            print(f"    {row!r},")
        print(")")
        print(f"\n{side.upper()}_LINKS = (")
        for row in links:
            print(f"    {row!r},")
        print(")")
    print("# fmt: on")


if __name__ == "__main__":
    main()
