"""Named arms (the seed's, uniform rods, Drake's acrobot, a pendubot, Luus's horizontal arm) and arms
read from a TOML or JSON file with :class:`~scp_arm.model.arm.Arm`'s keys."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from ..errors import InvalidParameterError
from .base import Manipulator

__all__ = ["NAMED_ARMS", "arm_from_file", "named_arm", "resolve_arm", "uniform_rods"]


def uniform_rods(cls: Callable[..., Manipulator], m1: float = 1.0, m2: float = 1.0, l1: float = 1.0,
                 l2: float = 1.0, g: float = 9.81, **kw: Any) -> Any:
    """Two uniform rods: the centre of mass mid-link (lc = l/2), I = m l²/12 about it (``cls``: the Arm class)."""
    return cls(m1=m1, m2=m2, l1=l1, l2=l2, g=g, lc1=l1 / 2, lc2=l2 / 2, I1=m1 * l1 * l1 / 12,
               I2=m2 * l2 * l2 / 12, **kw)


def _acrobot(cls: Callable[..., Manipulator], **kw: Any) -> Any:
    """Drake's acrobot (Spong; Tedrake, *Underactuated Robotics*): m 1, 1 kg; l 1, 2 m; lc 0.5, 1 m;
    I 0.083, 0.33 kg·m²; b 0.1, 0.1 N·m·s; g 9.81; the elbow driven."""
    base: dict[str, Any] = dict(m1=1.0, m2=1.0, l1=1.0, l2=2.0, g=9.81, lc1=0.5, lc2=1.0, I1=0.083, I2=0.33,
                                b1=0.1, b2=0.1, actuated="elbow")
    return cls(**{**base, **kw})


def _pendubot(cls: Callable[..., Manipulator], **kw: Any) -> Any:
    """A pendubot: the acrobot's links with the shoulder driven and the elbow free."""
    return _acrobot(cls, **{"actuated": "shoulder", **kw})


def _luus(cls: Callable[..., Manipulator], **kw: Any) -> Any:
    """Luus's horizontal arm (Weinreb & Bryson; Luus, *Iterative Dynamic Programming* §12.4.2) as two
    uniform rods, m1 = 4/9 kg, m2 = 4 kg, l1 = 3/4 m, l2 = 1 m, no gravity: in absolute angles
    φ = (θ1, θ1 + θ2) its mass matrix is [[7/3, 3/2 cos θ2], [3/2 cos θ2, 4/3]] exactly, and its
    generalised forces (u1 − u2, u2) are the joint torques (u1, u2)."""
    return uniform_rods(cls, **{"m1": 4.0 / 9.0, "m2": 4.0, "l1": 0.75, "l2": 1.0, "g": 0.0, **kw})


def _seed(cls: Callable[..., Manipulator], **kw: Any) -> Any:
    """The seed report's point-mass arm (the defaults)."""
    return cls(**kw)


#: the named arms: a constructor each, of the Arm class and keyword arguments that override its parameters
NAMED_ARMS: dict[str, Callable[..., Any]] = {
    "seed": _seed, "uniform-rods": uniform_rods, "acrobot": _acrobot, "pendubot": _pendubot, "luus": _luus,
}


def named_arm(cls: Callable[..., Manipulator], name: str, **overrides: Any) -> Any:
    """The arm of :data:`NAMED_ARMS` called ``name``, with any parameter overridden."""
    if name not in NAMED_ARMS:
        raise InvalidParameterError("arm", name, f"must be one of {', '.join(NAMED_ARMS)} or a .toml/.json file")
    return NAMED_ARMS[name](cls, **overrides)


def _read_mapping(path: Path) -> dict[str, Any]:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise InvalidParameterError("arm", str(path), f"cannot be read ({type(exc).__name__})") from None
    if path.suffix.lower() == ".toml":
        try:
            import tomllib
        except ImportError:  # Python 3.10: tomli, a dependency there
            import tomli as tomllib  # type: ignore[no-redef]
        try:
            data: Any = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InvalidParameterError("arm", str(path), f"is not valid TOML ({exc})") from None
    else:
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise InvalidParameterError("arm", str(path), f"is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise InvalidParameterError("arm", str(path), "must hold a table/object of Arm parameters")
    return data.get("arm", data) if isinstance(data.get("arm"), dict) else data


def arm_from_file(cls: Callable[..., Manipulator], path: str | Path) -> Any:
    """The arm in a TOML or JSON file: Arm's keys (m1, m2, l1, l2, g, lc1, lc2, I1, I2, b1, b2, J1, J2,
    payload, actuated), optionally under a table ``[arm]``; a key ``base = "acrobot"`` starts from a
    named arm."""
    data = dict(_read_mapping(Path(path)))
    base = data.pop("base", None)
    allowed = {"m1", "m2", "l1", "l2", "g", "lc1", "lc2", "I1", "I2", "b1", "b2", "J1", "J2", "payload", "actuated"}
    unknown = sorted(set(data) - allowed)
    if unknown:
        raise InvalidParameterError("arm", str(path), f"has unknown keys {unknown}; allowed: {sorted(allowed)}")
    if isinstance(data.get("actuated"), list):
        data["actuated"] = tuple(data["actuated"])
    return named_arm(cls, str(base), **data) if base is not None else cls(**data)


def resolve_arm(cls: Callable[..., Manipulator], spec: str) -> Any:
    """``--arm NAME|FILE``: a named arm, or a file ending in .toml or .json."""
    if spec in NAMED_ARMS:
        return named_arm(cls, spec)
    if Path(spec).suffix.lower() in (".toml", ".json"):
        return arm_from_file(cls, spec)
    raise InvalidParameterError("--arm", spec, f"must be one of {', '.join(NAMED_ARMS)} or a .toml/.json file")
