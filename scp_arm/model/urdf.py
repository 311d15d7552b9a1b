"""A rigid two-link arm read from a URDF: two revolute joints with parallel axes (a planar chain).

The plane of motion is perpendicular to the joint axes n. "Up" (against gravity) is the base frame's
+z unless the axes are along z (then +y); the arm's horizontal is up × n, so that θ measures
counter-clockwise about n from it, as :class:`~scp_arm.model.arm.Arm` does. Link 1's length is the
in-plane distance from joint 1 to joint 2; link 2's is the distance from joint 2 to its tip frame (the
child of a fixed joint on link 2). Each link's mass, centre of mass (on the line through its joint
and the next) and inertia about the axis come from its ``<inertial>``; damping from
``<dynamics damping>``; the driven joints from the ``<transmission>`` elements (none: both). Other
chains — one or three movable joints, prismatic joints, axes that are not parallel, a centre of mass
off the link's line, a zero pose that is not θ = 0 in the arm's convention — are refused, naming why.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import InvalidParameterError
from .base import Array, Manipulator

__all__ = ["arm_from_urdf"]

_TOL = 1e-9


def _floats(text: str | None, n: int, default: float = 0.0) -> Array:
    if text is None:
        return np.full(n, default)
    vals = np.array([float(v) for v in text.split()])
    if vals.shape != (n,):
        raise ValueError(f"expected {n} numbers, got {text!r}")
    return vals


def _rpy(rpy: Array) -> Array:
    """URDF's rotation from roll, pitch, yaw: Rz(y) Ry(p) Rx(r)."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array([[cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
                     [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
                     [-sp, cp * sr, cp * cr]])


def _origin(el: ET.Element | None) -> tuple[Array, Array]:
    """(R, p) of an ``<origin>`` element (identity when absent)."""
    o = None if el is None else el.find("origin")
    if o is None:
        return np.eye(3), np.zeros(3)
    return _rpy(_floats(o.get("rpy"), 3)), _floats(o.get("xyz"), 3)


def _refuse(path: Path, why: str) -> InvalidParameterError:
    return InvalidParameterError("urdf", str(path), f"is not a planar two-revolute-joint arm: {why}")


def arm_from_urdf(cls: Callable[..., Manipulator], path: str | Path, *, g: float = 9.81, **overrides: Any) -> Any:
    """The :class:`~scp_arm.model.arm.Arm` of a planar 2R URDF (see the module docstring); ``g``
    [m/s²] (a URDF carries no gravity) and any Arm parameter (e.g. ``J1``, ``actuated``) given here."""
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise InvalidParameterError("urdf", str(path), f"cannot be read as XML ({exc})") from None
    try:
        return cls(**_arm(path, root, g, overrides))
    except (ValueError, TypeError) as exc:
        raise _refuse(path, str(exc)) from None


def _arm(path: Path, root: ET.Element, g: float, overrides: dict[str, Any]) -> dict[str, Any]:
    joints = root.findall("joint")
    links = {el.get("name"): el for el in root.findall("link")}
    movable = [j for j in joints if j.get("type") in ("revolute", "continuous")]
    other = [j for j in joints if j.get("type") not in ("revolute", "continuous", "fixed")]
    if other:
        raise _refuse(path, f"joint {other[0].get('name')!r} is {other[0].get('type')}")
    if len(movable) != 2:
        raise _refuse(path, f"it has {len(movable)} revolute joints (two are needed)")
    by_child = {j.find("child").get("link"): j for j in joints}  # type: ignore[union-attr]

    def parent_of(j: ET.Element) -> str:
        return j.find("parent").get("link")  # type: ignore[union-attr,return-value]

    def child_of(j: ET.Element) -> str:
        return j.find("child").get("link")  # type: ignore[union-attr,return-value]

    def chain_to(link: str) -> list[ET.Element]:
        """The joints from the root to ``link``, in order."""
        out: list[ET.Element] = []
        while link in by_child:
            j = by_child[link]
            out.append(j)
            link = parent_of(j)
        return out[::-1]

    j1, j2 = movable
    if j1 in chain_to(child_of(j2)):
        pass
    elif j2 in chain_to(child_of(j1)):
        j1, j2 = j2, j1
    else:
        raise _refuse(path, "the two revolute joints are not on one chain")
    between = chain_to(child_of(j2))
    between = between[between.index(j1) + 1:between.index(j2)]  # fixed joints from link 1 to joint 2
    # frames at θ = 0 in the base: joint 1's, then joint 2's
    R1 = np.eye(3)
    for j in [*chain_to(parent_of(j1)), j1]:
        R1 = R1 @ _origin(j)[0]
    ax1 = j1.find("axis")
    axis1 = R1 @ (_floats(ax1.get("xyz"), 3) if ax1 is not None else np.array([1.0, 0.0, 0.0]))
    R2, p12 = np.eye(3), np.zeros(3)
    for j in [*between, j2]:
        Rj, pj = _origin(j)
        p12 = p12 + R2 @ pj
        R2 = R2 @ Rj
    ax2 = j2.find("axis")
    axis2 = R1 @ R2 @ (_floats(ax2.get("xyz"), 3) if ax2 is not None else np.array([1.0, 0.0, 0.0]))
    n = axis1 / np.linalg.norm(axis1)
    a2 = axis2 / np.linalg.norm(axis2)
    if np.linalg.norm(np.cross(n, a2)) > 1e-9:
        raise _refuse(path, "the joint axes are not parallel")
    if float(n @ a2) < 0:
        raise _refuse(path, "the joint axes point in opposite directions (flip one axis)")
    up = np.array([0.0, 1.0, 0.0]) if abs(n[2]) > 1 - 1e-9 else np.array([0.0, 0.0, 1.0])
    up = up - (up @ n) * n
    up /= np.linalg.norm(up)
    ex = np.cross(up, n)

    def in_plane(v: Array) -> Array:
        return np.array([v @ ex, v @ up])

    v1 = in_plane(R1 @ p12)
    l1, phi1 = float(np.hypot(*v1)), math.atan2(v1[1], v1[0])
    # link 2's tip: a fixed joint below joint 2's child
    tips = [j for j in joints if j.get("type") == "fixed" and j2 in chain_to(child_of(j))]
    if len(tips) != 1:
        raise _refuse(path, f"link 2 needs exactly one fixed joint to a tip frame (the end effector); "
                            f"found {len(tips)}")
    Rt, pt = np.eye(3), np.zeros(3)
    for j in chain_to(child_of(tips[0]))[chain_to(child_of(tips[0])).index(j2) + 1:]:
        Rj, pj = _origin(j)
        pt = pt + Rt @ pj
        Rt = Rt @ Rj
    R12 = R1 @ R2  # joint 2's frame at θ = 0
    v2 = in_plane(R12 @ pt)
    l2, phi2 = float(np.hypot(*v2)), math.atan2(v2[1], v2[0]) - phi1
    phi2 = (phi2 + math.pi) % (2 * math.pi) - math.pi
    if abs(phi1) > 1e-9 or abs(phi2) > 1e-9:
        raise _refuse(path, f"at zero joint angles link 1 points {math.degrees(phi1):.6g}° and link 2 "
                            f"{math.degrees(phi2):.6g}° off the arm's convention (θ = 0: both links along the "
                            "horizontal up × axis); rotate the joint origins so that the zero pose is outstretched")
    params: dict[str, float] = {}
    for i, (joint, R, direction) in enumerate(((j1, R1, v1), (j2, R12, v2)), start=1):
        link = links.get(child_of(joint))
        inertial = None if link is None else link.find("inertial")
        if inertial is None:
            raise _refuse(path, f"link {i} ({child_of(joint)!r}) has no <inertial>")
        mass_el = inertial.find("mass")
        mass = float(mass_el.get("value", "nan")) if mass_el is not None else math.nan
        Ri, pi = _origin(inertial)
        com = in_plane(R @ pi)
        u = direction / np.hypot(*direction)
        lc, off = float(com @ u), float(com @ np.array([-u[1], u[0]]))
        if abs(off) > _TOL * max(1.0, abs(lc)):
            raise _refuse(path, f"link {i}'s centre of mass lies {off:.6g} m off the line through its joints")
        ie = inertial.find("inertia")
        if ie is None:
            raise _refuse(path, f"link {i} has no <inertia>")
        vals = {k: float(ie.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        tensor = np.array([[vals["ixx"], vals["ixy"], vals["ixz"]], [vals["ixy"], vals["iyy"], vals["iyz"]],
                           [vals["ixz"], vals["iyz"], vals["izz"]]])
        Rw = R @ Ri
        inertia = float(n @ (Rw @ tensor @ Rw.T) @ n)
        dyn = joint.find("dynamics")
        damping = float(dyn.get("damping", "0")) if dyn is not None else 0.0
        params.update({f"m{i}": mass, f"lc{i}": lc, f"I{i}": inertia, f"b{i}": damping})
    for name, el in links.items():
        if el is None or name in (child_of(j1), child_of(j2)):
            continue
        m = el.find("inertial/mass")
        if m is not None and float(m.get("value", "0")) > 0 and name in _descendants(by_child, child_of(j1)):
            raise _refuse(path, f"link {name!r} carries mass but is neither link 1 nor link 2")
    transmissions = root.findall("transmission")
    actuated: Any = "both"
    if transmissions:
        driven = {j.get("name") for t in transmissions for j in t.findall("joint")}
        actuated = (j1.get("name") in driven, j2.get("name") in driven)
    kw: dict[str, Any] = {"l1": l1, "l2": l2, "g": g, "actuated": actuated, **params}
    return {**kw, **overrides}


def _descendants(by_child: dict[str | None, ET.Element], link: str) -> set[str]:
    """The links below ``link``."""
    out = set()
    for child in by_child:
        seen, cur = child, child
        while cur in by_child:
            cur = by_child[cur].find("parent").get("link")  # type: ignore[union-attr]
            if cur == link:
                out.add(str(seen))
                break
    return out
