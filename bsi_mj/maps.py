"""Maps as read from their MJCF files: route, regions, walls and mission settings.

The map file is the one source of truth for a route waypoint or a region: this module
reads the named sites and wall geoms with the standard library (no MuJoCo), so the
hardware loop can use the same map. tests/test_models.py checks the values against
MuJoCo's compiled model.
"""
from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bsi_mj.errors import UsageError
from models import MODELS_DIR

MAP_NAMES = ("campus", "lab")
N_LEGS = 4

# Eye commands and the screen direction each one drives (overview camera: x right, y up).
_AXIS_COMMANDS = {(1, 0): "right", (-1, 0): "left", (0, 1): "forward", (0, -1): "backward"}


@dataclass(frozen=True)
class Region:
    """An axis-aligned rectangle on the floor (a box site): centre and half sizes in m."""

    name: str
    center_m: np.ndarray
    half_size_m: np.ndarray

    def contains(self, points_m: np.ndarray) -> np.ndarray:
        """Boolean per point (..., 2): inside the rectangle (edges included)."""
        return np.all(np.abs(np.asarray(points_m) - self.center_m) <= self.half_size_m, axis=-1)

    @property
    def area_m2(self) -> float:
        return float(4.0 * self.half_size_m[0] * self.half_size_m[1])


@dataclass(frozen=True)
class WallBox:
    """A wall geom (box) seen from above: centre, half sizes (m) and yaw (rad)."""

    name: str
    center_m: np.ndarray
    half_size_m: np.ndarray
    yaw_rad: float


@dataclass(frozen=True)
class MapSpec:
    """Everything the mission needs from a map file."""

    name: str
    path: Path
    waypoints_m: np.ndarray  # (N_LEGS + 1, 2): start, corners, goal
    start: Region
    goal: Region
    legs: tuple[Region, ...]
    narrow: Region
    walls: tuple[WallBox, ...]
    gain_preset: str
    drift_speed_m_s: float
    formation_gain: float
    max_time_s: float
    waypoint_tolerance_m: float
    aggregate_lookahead_m: float
    leg_commands: tuple[str, ...] = field(default=())

    def wall_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Wall centres (K, 2), half sizes (K, 2) and yaws (K,), for the safety layer."""
        centers = np.array([w.center_m for w in self.walls]).reshape(-1, 2)
        halves = np.array([w.half_size_m for w in self.walls]).reshape(-1, 2)
        yaws = np.array([w.yaw_rad for w in self.walls], dtype=float)
        return centers, halves, yaws

    @property
    def bounds_m(self) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) corners of the box holding every wall: the arena."""
        centers, halves, yaws = self.wall_arrays()
        c, s = np.abs(np.cos(yaws)), np.abs(np.sin(yaws))
        reach = np.stack([c * halves[:, 0] + s * halves[:, 1], s * halves[:, 0] + c * halves[:, 1]], axis=1)
        return (centers - reach).min(axis=0), (centers + reach).max(axis=0)


def map_path(name: str) -> Path:
    """The MJCF file of a named map, or of a path to a map file."""
    if name in MAP_NAMES:
        return MODELS_DIR / f"{name}.xml"
    path = Path(name)
    if path.suffix == ".xml" and path.is_file():
        return path
    raise UsageError(f"unknown map '{name}': choose one of {', '.join(MAP_NAMES)} or give a map .xml file")


def _vector(element: ET.Element, attribute: str, size: int, where: str) -> np.ndarray:
    text = element.get(attribute)
    if text is None:
        raise UsageError(f"{where}: <{element.tag} name='{element.get('name')}'> needs '{attribute}'")
    values = np.array([float(v) for v in text.split()])
    if values.size < size:
        raise UsageError(f"{where}: '{attribute}' of '{element.get('name')}' needs {size} numbers")
    return values[:size]


def _check_unrotated(element: ET.Element, where: str) -> None:
    for attribute in ("quat", "euler", "axisangle", "xyaxes", "zaxis", "class"):
        if element.get(attribute) is not None:
            raise UsageError(
                f"{where}: site '{element.get('name')}' uses '{attribute}'; regions must be "
                "plain axis-aligned box sites directly in <worldbody>"
            )


def _leg_command(start: np.ndarray, end: np.ndarray, where: str, leg: int) -> str:
    step = end - start
    axis = int(np.argmax(np.abs(step)))
    if abs(step[1 - axis]) > 1e-6 * max(1.0, abs(step[axis])):
        raise UsageError(f"{where}: leg {leg} is not parallel to an axis; legs must run along x or y")
    key = (int(np.sign(step[0])), 0) if axis == 0 else (0, int(np.sign(step[1])))
    return _AXIS_COMMANDS[key]


def load_map(name: str) -> MapSpec:
    """Read a map (by name or path) into a :class:`MapSpec`; bad files raise UsageError."""
    path = map_path(name)
    where = str(path)
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise UsageError(f"cannot read map {path}: {exc}") from exc
    worldbody = root.find("worldbody")
    if worldbody is None:
        raise UsageError(f"{where}: no <worldbody>")
    sites = {s.get("name"): s for s in worldbody.findall("site")}
    for element in sites.values():
        _check_unrotated(element, where)

    def region(site_name: str) -> Region:
        if site_name not in sites:
            raise UsageError(f"{where}: missing region site '{site_name}'")
        s = sites[site_name]
        if s.get("type") != "box":
            raise UsageError(f"{where}: region site '{site_name}' must be type=\"box\"")
        return Region(site_name, _vector(s, "pos", 2, where), _vector(s, "size", 2, where))

    waypoints = []
    for k in range(N_LEGS + 1):
        key = f"route_wp{k}"
        if key not in sites:
            raise UsageError(f"{where}: missing route waypoint site '{key}'")
        waypoints.append(_vector(sites[key], "pos", 2, where))
    waypoints_m = np.array(waypoints)

    walls = []
    for geom in worldbody.findall("geom"):
        gname = geom.get("name") or ""
        if not gname.startswith("wall_"):
            continue
        if geom.get("type") != "box":
            raise UsageError(f"{where}: wall '{gname}' must be a box geom")
        if any(geom.get(a) is not None for a in ("quat", "axisangle", "xyaxes", "zaxis")):
            raise UsageError(f"{where}: wall '{gname}' may only be rotated with euler=\"0 0 yaw\"")
        euler = geom.get("euler")
        yaw = float(euler.split()[2]) if euler else 0.0
        walls.append(WallBox(gname, _vector(geom, "pos", 2, where), _vector(geom, "size", 2, where), yaw))
    if not walls:
        raise UsageError(f"{where}: no wall geoms (names starting with 'wall_')")

    custom: dict[str, str] = {}
    for element in root.iter():
        if element.tag in ("numeric", "text") and element.get("name", "").startswith("mission_"):
            custom[element.get("name")[len("mission_"):]] = element.get("data", "")

    def setting(key: str) -> str:
        if key not in custom:
            raise UsageError(f"{where}: missing <custom> field 'mission_{key}'")
        return custom[key]

    legs = tuple(region(f"leg{k}") for k in range(1, N_LEGS + 1))
    commands = tuple(
        _leg_command(waypoints_m[k], waypoints_m[k + 1], where, k + 1) for k in range(N_LEGS)
    )
    return MapSpec(
        name=path.stem,
        path=path,
        waypoints_m=waypoints_m,
        start=region("start"),
        goal=region("goal"),
        legs=legs,
        narrow=region("narrow"),
        walls=tuple(walls),
        gain_preset=setting("gain_preset"),
        drift_speed_m_s=float(setting("drift_speed_m_s")),
        formation_gain=float(setting("formation_gain")),
        max_time_s=float(setting("max_time_s")),
        waypoint_tolerance_m=float(setting("waypoint_tolerance_m")),
        aggregate_lookahead_m=float(setting("aggregate_lookahead_m")),
        leg_commands=commands,
    )
