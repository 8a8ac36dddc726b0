"""The mission: route progress along the map's legs, and intents from a scripted user.

An :class:`Intent` is what any user (scripted, simulated person, keyboard, replay, live
headset) hands the controller each tick: a thought and an eye command. The run loop asks
an intent source the same question whichever it is.
"""
from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Protocol

import numpy as np

from bsi_mj.maps import N_LEGS, MapSpec
from controllers.safety import segments_from_boxes
from controllers.swarm_controller import ControllerConfig, RobotGeometry, SwarmController


@dataclass(frozen=True)
class Intent:
    """A user's decision at one control tick: thought (aggregate/disperse) and eye command."""

    time_s: float
    thought: str
    eye_command: str | None


class RouteProgress:
    """Which leg the swarm is on, and whether it has reached the goal.

    Leg k (1..4) runs from waypoint k-1 to waypoint k. The swarm moves on to the next leg
    when its centroid has passed leg k's end waypoint along the leg's direction (within the
    map's waypoint tolerance); the mission succeeds when, on the last leg, the centroid is
    inside the goal region. Legs are taken in order, so starting next to the goal does not
    count as reaching it.
    """

    def __init__(self, map_spec: MapSpec) -> None:
        self.map = map_spec
        wp = map_spec.waypoints_m
        steps = np.diff(wp, axis=0)
        self._lengths = np.linalg.norm(steps, axis=1)
        self._directions = steps / self._lengths[:, None]
        self.leg = 1
        self.reached_goal = False

    def update(self, centroid_m: np.ndarray) -> int:
        """Advance with the swarm's centroid (2,); returns the current leg (1..4)."""
        tolerance = self.map.waypoint_tolerance_m
        while self.leg < N_LEGS:
            end = self.map.waypoints_m[self.leg]
            if np.dot(centroid_m - end, self._directions[self.leg - 1]) >= -tolerance:
                self.leg += 1
            else:
                break
        if self.leg == N_LEGS and bool(self.map.goal.contains(centroid_m)):
            self.reached_goal = True
        return self.leg

    def fraction(self, centroid_m: np.ndarray) -> float:
        """Share of the route done (0..1), for progress display."""
        k = self.leg - 1
        along = float(np.dot(centroid_m - self.map.waypoints_m[k], self._directions[k]))
        done = self._lengths[:k].sum() + np.clip(along, 0.0, self._lengths[k])
        return 1.0 if self.reached_goal else float(done / self._lengths.sum())

    @property
    def command(self) -> str:
        """The eye command that drives along the current leg."""
        return self.map.leg_commands[self.leg - 1]


class IntentSource(Protocol):
    """Anything that yields the user's intent at a control tick."""

    name: str

    def intent(self, time_s: float, poses: np.ndarray, progress: RouteProgress) -> Intent: ...


def build_controller(map_spec: MapSpec, robot: RobotGeometry, safety: bool = True,
                     control_rate_hz: float = 30.0) -> SwarmController:
    """The swarm controller a mission uses, simulated or real: the map's gain preset,
    formation gain, drift speed and walls, the robot's geometry (from its MJCF)."""
    from bsi_mj.errors import UsageError

    try:
        config = ControllerConfig(
            geometry=robot,
            preset=map_spec.gain_preset,
            formation_gain=map_spec.formation_gain,
            drift_speed_m_s=map_spec.drift_speed_m_s,
            dt_s=1.0 / control_rate_hz,
        )
        if not safety:
            config.safety = replace(config.safety, enabled=False)
        return SwarmController(config, walls=segments_from_boxes(*map_spec.wall_arrays()))
    except ValueError as exc:
        raise UsageError(f"map {map_spec.path}: {exc}") from exc


NARROW_LEG = 3


def intended_thought(progress: RouteProgress, centroid_m: np.ndarray) -> str:
    """Aggregate on the narrow leg 3, and already on leg 2 once the swarm's centroid is
    within the map's look-ahead of the turn into it (a dispersed swarm turning into the
    passage would press its outer robots against the building); disperse elsewhere."""
    if progress.leg == NARROW_LEG:
        return "aggregate"
    if progress.leg == NARROW_LEG - 1:
        turn = progress.map.waypoints_m[NARROW_LEG - 1]
        if np.linalg.norm(np.asarray(centroid_m) - turn) <= progress.map.aggregate_lookahead_m:
            return "aggregate"
    return "disperse"


class ScriptedUser:
    """A perfect user: the current leg's direction, and aggregate for the narrow leg 3."""

    name = "scripted"

    def intent(self, time_s: float, poses: np.ndarray, progress: RouteProgress) -> Intent:
        thought = intended_thought(progress, poses[:, :2].mean(axis=0))
        return Intent(time_s, thought, progress.command)


USERS = ("scripted", "simulated")


def make_user(name: str, map_spec: MapSpec, seed: int, person_params=None) -> IntentSource:
    """The intent source named ``name``: 'scripted' (perfect intents) or 'simulated' (a
    simulated person whose synthetic EEG goes through the real decoders)."""
    from bsi_mj.errors import UsageError

    if name == "scripted":
        return ScriptedUser()
    if name == "simulated":
        from bsi_mj.person import SimulatedPerson

        return SimulatedPerson(map_spec, seed, person_params)
    raise UsageError(f"unknown user '{name}': choose one of {', '.join(USERS)}")
