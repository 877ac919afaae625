"""Read a URDF into a :class:`KinematicTree`, and write one back out.

Reading resolves ``package://`` mesh paths against ``package_dirs`` (the folders that hold the
packages, as ROS and Pinocchio use them). Writing emits plain URDF that Pinocchio, PlaCo and most
ROS tools load; mesh shapes keep their absolute file paths.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from robots.errors import DescriptionError
from robots.kinematic_tree import Inertial, Joint, KinematicTree, Link, Shape
from robots.rotations import matrix_to_rpy


def _floats(text: str | None, n: int, default: float = 0.0) -> tuple[float, ...]:
    if text is None:
        return (default,) * n
    vals = tuple(float(v) for v in text.split())
    if len(vals) != n:
        raise DescriptionError(f"expected {n} numbers, got {text!r}")
    return vals


def resolve_mesh_path(filename: str, urdf_dir: Path, package_dirs: Sequence[Path]) -> Path:
    """Turn a URDF mesh reference into an existing absolute path, or say which one is missing."""
    if filename.startswith("package://"):
        rel = filename[len("package://") :]
        for base in package_dirs:
            cand = Path(base) / rel
            if cand.exists():
                return cand.resolve()
        # ROS packages are often the URDF's own parent folder
        pkg, _, rest = rel.partition("/")
        for cand in (urdf_dir / rest, urdf_dir.parent / rest):
            if cand.exists() and (urdf_dir.name == pkg or urdf_dir.parent.name == pkg):
                return cand.resolve()
        raise DescriptionError(
            f"mesh {filename!r} not found under package dirs {[str(p) for p in package_dirs]}"
        )
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    path = Path(filename)
    path = path if path.is_absolute() else urdf_dir / path
    if not path.exists():
        raise DescriptionError(f"mesh file {str(path)!r} does not exist")
    return path.resolve()


def _shape(elem: ET.Element, urdf_dir: Path, package_dirs: Sequence[Path]) -> Shape | None:
    origin = elem.find("origin")
    xyz = _floats(origin.get("xyz") if origin is not None else None, 3)
    rpy = _floats(origin.get("rpy") if origin is not None else None, 3)
    geom = elem.find("geometry")
    if geom is None or len(geom) == 0:
        return None
    g = geom[0]
    if g.tag == "box":
        size = tuple(v / 2 for v in _floats(g.get("size"), 3))
        return Shape("box", size, xyz, rpy)
    if g.tag == "sphere":
        return Shape("sphere", (float(g.get("radius")),), xyz, rpy)
    if g.tag == "cylinder":
        return Shape("cylinder", (float(g.get("radius")), float(g.get("length")) / 2), xyz, rpy)
    if g.tag == "mesh":
        path = resolve_mesh_path(g.get("filename", ""), urdf_dir, package_dirs)
        scale = _floats(g.get("scale"), 3, 1.0)
        return Shape("mesh", (), xyz, rpy, mesh_file=str(path), scale=scale)  # type: ignore[arg-type]
    return None


def read_urdf(path: str | Path, package_dirs: Sequence[str | Path] = ()) -> KinematicTree:
    """Parse a URDF file. Raises :class:`DescriptionError` naming the file and the problem."""
    path = Path(path)
    if not path.is_file():
        raise DescriptionError(f"URDF {str(path)!r} does not exist")
    try:
        root = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise DescriptionError(f"URDF {str(path)!r} is not valid XML: {exc}") from exc
    dirs = [Path(p) for p in package_dirs]
    links: dict[str, Link] = {}
    for le in root.findall("link"):
        inertial = None
        ie = le.find("inertial")
        if ie is not None and ie.find("mass") is not None:
            o = ie.find("origin")
            i = ie.find("inertia")
            inertia = (
                tuple(float(i.get(k, 0.0)) for k in ("ixx", "iyy", "izz", "ixy", "ixz", "iyz"))
                if i is not None
                else (0.0,) * 6
            )
            inertial = Inertial(
                float(ie.find("mass").get("value")),  # type: ignore[union-attr]
                _floats(o.get("xyz") if o is not None else None, 3),  # type: ignore[arg-type]
                inertia,  # type: ignore[arg-type]
            )
        cols = tuple(s for s in (_shape(c, path.parent, dirs) for c in le.findall("collision")) if s)
        vis = tuple(s for s in (_shape(v, path.parent, dirs) for v in le.findall("visual")) if s)
        links[le.get("name", "")] = Link(le.get("name", ""), inertial, cols, vis)
    joints: list[Joint] = []
    for je in root.findall("joint"):
        o, a, lim = je.find("origin"), je.find("axis"), je.find("limit")
        parent, child = je.find("parent"), je.find("child")
        if parent is None or child is None:
            raise DescriptionError(f"URDF {path.name}: joint {je.get('name')!r} lacks parent or child")
        joints.append(
            Joint(
                name=je.get("name", ""),
                type=je.get("type", "fixed"),
                parent=parent.get("link", ""),
                child=child.get("link", ""),
                xyz=_floats(o.get("xyz") if o is not None else None, 3),  # type: ignore[arg-type]
                rpy=_floats(o.get("rpy") if o is not None else None, 3),  # type: ignore[arg-type]
                axis=_floats(a.get("xyz") if a is not None else "1 0 0", 3),  # type: ignore[arg-type]
                lower=float(lim.get("lower", 0.0)) if lim is not None else 0.0,
                upper=float(lim.get("upper", 0.0)) if lim is not None else 0.0,
                effort=float(lim.get("effort", 0.0)) if lim is not None else 0.0,
                velocity=float(lim.get("velocity", 0.0)) if lim is not None else 0.0,
            )
        )
    return KinematicTree(root.get("name", path.stem), links, joints)


def _fmt(v: Sequence[float]) -> str:
    return " ".join(f"{x:.10g}" for x in v)


def _shape_xml(tag: str, s: Shape) -> ET.Element | None:
    e = ET.Element(tag)
    if s.kind == "capsule":
        # URDF has no capsule: write the cylinder that spans the capsule's full length.
        p0, p1 = np.asarray(s.p0), np.asarray(s.p1)
        d = p1 - p0
        length = float(np.linalg.norm(d))
        z = d / length if length > 0 else np.array([0.0, 0.0, 1.0])
        x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.99 else np.array([1.0, 0.0, 0.0])
        x /= np.linalg.norm(x)
        R = np.stack([x, np.cross(z, x), z], axis=1)
        ET.SubElement(e, "origin", xyz=_fmt((p0 + p1) / 2), rpy=_fmt(matrix_to_rpy(R)))
        g = ET.SubElement(e, "geometry")
        ET.SubElement(g, "cylinder", radius=f"{s.size[0]:.10g}", length=f"{length + 2 * s.size[0]:.10g}")
        return e
    ET.SubElement(e, "origin", xyz=_fmt(s.xyz), rpy=_fmt(s.rpy))
    g = ET.SubElement(e, "geometry")
    if s.kind == "box":
        ET.SubElement(g, "box", size=_fmt([2 * v for v in s.size]))
    elif s.kind == "sphere":
        ET.SubElement(g, "sphere", radius=f"{s.size[0]:.10g}")
    elif s.kind == "cylinder":
        ET.SubElement(g, "cylinder", radius=f"{s.size[0]:.10g}", length=f"{2 * s.size[1]:.10g}")
    elif s.kind == "mesh":
        ET.SubElement(g, "mesh", filename=str(s.mesh_file), scale=_fmt(s.scale))
    return e


def urdf_string(tree: KinematicTree) -> str:
    """Serialize a tree as URDF text."""
    robot = ET.Element("robot", name=tree.name)
    for link in tree.links.values():
        le = ET.SubElement(robot, "link", name=link.name)
        if link.inertial is not None:
            ie = ET.SubElement(le, "inertial")
            ET.SubElement(ie, "origin", xyz=_fmt(link.inertial.com), rpy="0 0 0")
            ET.SubElement(ie, "mass", value=f"{link.inertial.mass:.10g}")
            ixx, iyy, izz, ixy, ixz, iyz = link.inertial.inertia
            ET.SubElement(
                ie, "inertia", ixx=f"{ixx:.10g}", iyy=f"{iyy:.10g}", izz=f"{izz:.10g}",
                ixy=f"{ixy:.10g}", ixz=f"{ixz:.10g}", iyz=f"{iyz:.10g}",
            )  # fmt: skip
        for s in link.visuals:
            if (e := _shape_xml("visual", s)) is not None:
                le.append(e)
        for s in link.collisions:
            if (e := _shape_xml("collision", s)) is not None:
                le.append(e)
    for j in tree.joints:
        je = ET.SubElement(robot, "joint", name=j.name, type=j.type)
        ET.SubElement(je, "origin", xyz=_fmt(j.xyz), rpy=_fmt(j.rpy))
        ET.SubElement(je, "parent", link=j.parent)
        ET.SubElement(je, "child", link=j.child)
        if j.type != "fixed":
            ET.SubElement(je, "axis", xyz=_fmt(j.axis))
            ET.SubElement(
                je, "limit", lower=f"{j.lower:.10g}", upper=f"{j.upper:.10g}",
                effort=f"{j.effort:.10g}", velocity=f"{j.velocity:.10g}",
            )  # fmt: skip
    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def write_urdf(tree: KinematicTree, path: str | Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(urdf_string(tree))
    return path
