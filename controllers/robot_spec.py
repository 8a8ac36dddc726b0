"""Robot figures read from the robot's MJCF file (its one source of truth), without MuJoCo.

The hardware loop needs the same wheel radius, track width and motor limit as the
simulator, and must not import mujoco; so these few figures are parsed from the MJCF
with the standard library. tests/test_models.py checks them against MuJoCo's own
compiled model.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from controllers.swarm_controller import RobotGeometry


def _floats(element: ET.Element, attribute: str, path: Path) -> list[float]:
    text = element.get(attribute)
    if text is None:
        raise ValueError(f"{path}: <{element.tag} name='{element.get('name')}'> has no '{attribute}'")
    return [float(v) for v in text.split()]


def _named(root: ET.Element, tag: str, name: str, path: Path) -> ET.Element:
    for element in root.iter(tag):
        if element.get("name") == name:
            return element
    raise ValueError(f"{path}: no <{tag} name='{name}'>; the robot model must define it")


def read_robot_geometry(path: str | Path) -> RobotGeometry:
    """Chassis radius, wheel radius, track width and wheel speed limit of a robot MJCF.

    Reads the geoms ``chassis`` and ``left_wheel``, the bodies ``left_wheel`` and
    ``right_wheel`` (their y offsets give the track) and the velocity actuators
    ``left_motor``/``right_motor`` (their ctrlrange gives the speed limit, rad/s).
    """
    path = Path(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ValueError(f"cannot read robot model {path}: {exc}") from exc
    chassis = _named(root, "geom", "chassis", path)
    wheel = _named(root, "geom", "left_wheel", path)
    left_y = _floats(_named(root, "body", "left_wheel", path), "pos", path)[1]
    right_y = _floats(_named(root, "body", "right_wheel", path), "pos", path)[1]
    limits = []
    for motor in ("left_motor", "right_motor"):
        low, high = _floats(_named(root, "velocity", motor, path), "ctrlrange", path)
        limits.append(min(-low, high))
    return RobotGeometry(
        radius_m=_floats(chassis, "size", path)[0],
        wheel_radius_m=_floats(wheel, "size", path)[0],
        track_m=abs(left_y - right_y),
        max_wheel_rad_s=min(limits),
    )
