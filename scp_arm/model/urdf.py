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


class _Tree:
    """The URDF's kinematic tree: each joint by its child link."""

    def __init__(self, root: ET.Element) -> None:
        self.joints = root.findall("joint")
        self.links = {el.get("name"): el for el in root.findall("link")}
        self.by_child = {self.child_of(j): j for j in self.joints}

    @staticmethod
    def parent_of(j: ET.Element) -> str:
        return j.find("parent").get("link")  # type: ignore[union-attr,return-value]

    @staticmethod
    def child_of(j: ET.Element) -> str:
        return j.find("child").get("link")  # type: ignore[union-attr,return-value]

    def chain_to(self, link: str) -> list[ET.Element]:
        """The joints from the root to ``link``, in order."""
        out: list[ET.Element] = []
        while link in self.by_child:
            j = self.by_child[link]
            out.append(j)
            link = self.parent_of(j)
        return out[::-1]

    def frame_after(self, joints: list[ET.Element]) -> tuple[Array, Array]:
        """(R, p) of the frame after ``joints`` (their origins composed) in the frame before them."""
        R, p = np.eye(3), np.zeros(3)
        for j in joints:
            Rj, pj = _origin(j)
            p = p + R @ pj
            R = R @ Rj
        return R, p


def _axis(j: ET.Element) -> Array:
    ax = j.find("axis")
    return _floats(ax.get("xyz"), 3) if ax is not None else np.array([1.0, 0.0, 0.0])  # URDF's default axis


def _arm(path: Path, root: ET.Element, g: float, overrides: dict[str, Any]) -> dict[str, Any]:
    tree = _Tree(root)
    j1, j2 = _revolute_pair(path, tree)
    # frames at θ = 0 in the base: joint 1's, then joint 2's
    R1 = tree.frame_after([*tree.chain_to(tree.parent_of(j1)), j1])[0]
    chain2 = tree.chain_to(tree.child_of(j2))
    R2, p12 = tree.frame_after(chain2[chain2.index(j1) + 1:])  # the fixed joints from link 1, then joint 2
    R12 = R1 @ R2
    n, in_plane = _plane(path, R1 @ _axis(j1), R12 @ _axis(j2))
    v1 = in_plane(R1 @ p12)
    v2 = in_plane(R12 @ _tip(path, tree, j2))
    _check_zero_pose(path, v1, v2)
    params: dict[str, Any] = {"l1": float(np.hypot(*v1)), "l2": float(np.hypot(*v2)), "g": g,
                              "actuated": _actuation(root, j1, j2)}
    for i, (joint, R, direction) in enumerate(((j1, R1, v1), (j2, R12, v2)), start=1):
        params.update(_link(path, tree, i, joint, R, direction, n, in_plane))
    links12 = (tree.child_of(j1), tree.child_of(j2))
    for name, el in tree.links.items():
        m = None if el is None or name in links12 else el.find("inertial/mass")
        if m is not None and float(m.get("value", "0")) > 0 and j1 in tree.chain_to(str(name)):
            raise _refuse(path, f"link {name!r} carries mass but is neither link 1 nor link 2")
    return {**params, **overrides}


def _revolute_pair(path: Path, tree: _Tree) -> tuple[ET.Element, ET.Element]:
    """The two revolute joints, shoulder first (every other joint fixed)."""
    movable = [j for j in tree.joints if j.get("type") in ("revolute", "continuous")]
    other = [j for j in tree.joints if j.get("type") not in ("revolute", "continuous", "fixed")]
    if other:
        raise _refuse(path, f"joint {other[0].get('name')!r} is {other[0].get('type')}")
    if len(movable) != 2:
        raise _refuse(path, f"it has {len(movable)} revolute joints (two are needed)")
    j1, j2 = movable
    if j1 in tree.chain_to(tree.child_of(j2)):
        return j1, j2
    if j2 in tree.chain_to(tree.child_of(j1)):
        return j2, j1
    raise _refuse(path, "the two revolute joints are not on one chain")


def _plane(path: Path, axis1: Array, axis2: Array) -> tuple[Array, Callable[[Array], Array]]:
    """The axes' unit normal n and the map of a base vector to the arm's plane (horizontal up × n, up)."""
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
    return n, lambda v: np.array([v @ ex, v @ up])


def _tip(path: Path, tree: _Tree, j2: ET.Element) -> Array:
    """Link 2's tip in joint 2's frame: the one fixed joint below joint 2's child."""
    tips = [j for j in tree.joints if j.get("type") == "fixed" and j2 in tree.chain_to(tree.child_of(j))]
    if len(tips) != 1:
        raise _refuse(path, f"link 2 needs exactly one fixed joint to a tip frame (the end effector); "
                            f"found {len(tips)}")
    chain = tree.chain_to(tree.child_of(tips[0]))
    return tree.frame_after(chain[chain.index(j2) + 1:])[1]


def _check_zero_pose(path: Path, v1: Array, v2: Array) -> None:
    """At zero joint angles both links must lie along the arm's horizontal."""
    phi1 = math.atan2(v1[1], v1[0])
    phi2 = (math.atan2(v2[1], v2[0]) - phi1 + math.pi) % (2 * math.pi) - math.pi
    if abs(phi1) > 1e-9 or abs(phi2) > 1e-9:
        raise _refuse(path, f"at zero joint angles link 1 points {math.degrees(phi1):.6g}° and link 2 "
                            f"{math.degrees(phi2):.6g}° off the arm's convention (θ = 0: both links along the "
                            "horizontal up × axis); rotate the joint origins so that the zero pose is outstretched")


def _link(path: Path, tree: _Tree, i: int, joint: ET.Element, R: Array, direction: Array, n: Array,
          in_plane: Callable[[Array], Array]) -> dict[str, float]:
    """Link i's mass, centre of mass along the link, inertia about the axis and its joint's damping."""
    link = tree.links.get(tree.child_of(joint))
    inertial = None if link is None else link.find("inertial")
    if inertial is None:
        raise _refuse(path, f"link {i} ({tree.child_of(joint)!r}) has no <inertial>")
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
    v = {k: float(ie.get(k, "0")) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
    tensor = np.array([[v["ixx"], v["ixy"], v["ixz"]], [v["ixy"], v["iyy"], v["iyz"]], [v["ixz"], v["iyz"], v["izz"]]])
    Rw = R @ Ri
    dyn = joint.find("dynamics")
    return {f"m{i}": mass, f"lc{i}": lc, f"I{i}": float(n @ (Rw @ tensor @ Rw.T) @ n),
            f"b{i}": float(dyn.get("damping", "0")) if dyn is not None else 0.0}


def _actuation(root: ET.Element, j1: ET.Element, j2: ET.Element) -> Any:
    """The driven joints: those with a <transmission> (none: both)."""
    transmissions = root.findall("transmission")
    if not transmissions:
        return "both"
    driven = {j.get("name") for t in transmissions for j in t.findall("joint")}
    return (j1.get("name") in driven, j2.get("name") in driven)
