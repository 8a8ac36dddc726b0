"""The control loop shared by simulation and hardware: poses -> intent -> controller -> plant.

It knows nothing of MuJoCo: a plant is anything with ``time_s``, ``poses()``,
``apply(command)``, ``advance(duration_s)`` and ``drain_collisions()``. In simulation the
plant's clock drives the loop (as fast as the machine allows); a hardware plant paces
``advance`` by the wall clock. Each tick goes to the trial log through one recorder, so
simulated and real runs leave the same log.
"""
from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Protocol

import numpy as np

from bsi_mj.mission import Intent, RouteProgress
from bsi_mj.progress import ProgressBar
from bsi_mj.trial_log import TrialLog, TrialLogWriter, code, summarize
from scipy.spatial import cKDTree

from controllers.swarm_controller import ControlOutput, RobotGeometry, SwarmController


class PlantFault(RuntimeError):
    """The plant cannot go on (physics diverged, the link to the robots failed); the run stops."""


class TickObserver(Protocol):
    """Something that sees every control tick (a video writer, a monitor)."""

    def on_tick(self, t: float, leg: int, intent: Intent, command: ControlOutput, poses: np.ndarray) -> None: ...


def swarm_stats(positions_m: np.ndarray) -> tuple[np.ndarray, float]:
    """Centroid (2,) and spread (mean distance from the centroid, m) of the robots."""
    centroid = positions_m.mean(axis=0)
    return centroid, float(np.linalg.norm(positions_m - centroid, axis=1).mean())


class TickRecorder:
    """Turns one control tick (intent, command, person's signals, collisions) into log rows."""

    def __init__(self, log: TrialLogWriter) -> None:
        self.log = log

    def calibration(self, user) -> None:
        data = getattr(user, "calibration_metrics", None)
        if data is None:
            return
        cues = np.array([code("thoughts", c) for c in data.cues], dtype=np.int8)
        self.log.append("calibration_metrics", time_s=data.times_s, values=data.values, cue=cues)

    def tick(self, t: float, leg: int, intent, truth, command, poses: np.ndarray) -> None:
        person = truth if truth is not None and hasattr(truth, "eeg_uV") else None
        true_thought = person.true_thought if person else intent.thought
        true_command = person.true_command if person else intent.eye_command
        self.log.append(
            "ticks", time_s=t, leg=leg,
            thought_decoded=code("thoughts", intent.thought),
            p_aggregate=person.p_aggregate if person else np.nan,
            command_decoded=code("commands", intent.eye_command),
            thought_true=code("thoughts", true_thought), command_true=code("commands", true_command),
            a_m2_s=command.a, b_m3_s=command.b, drift_m_s=command.drift_m_s,
            safety_active=command.safety_active, poses=poses,
            wheel_speeds_rad_s=command.wheel_speeds_rad_s,
        )
        if person is None:
            return
        self.log.append("eeg", time_s=person.eeg_time_s, uV=person.eeg_uV)
        self.log.append("metrics", time_s=person.metrics_time_s, values=person.metrics)
        if person.true_events:
            onset, kind, direction = zip(*person.true_events)
            self.log.append("eye_truth", time_s=np.array(onset),
                            kind=np.array([code("eye_kinds", k) for k in kind], dtype=np.int8),
                            direction=np.array([code("directions", d or None) for d in direction], dtype=np.int8))
        if person.decoded_events:
            onset, direction = zip(*person.decoded_events)
            self.log.append("eye_decoded", time_s=np.array(onset),
                            direction=np.array([code("directions", d) for d in direction], dtype=np.int8))

    def collisions(self, events: list[tuple[float, int, int, int]]) -> None:
        if events:
            t, kind, a, b = (np.array(column) for column in zip(*events))
            self.log.append("collisions", time_s=t, kind=kind.astype(np.int8), a=a, b=b)


@dataclass
class LoopOutcome:
    """How a loop ended: 'goal', 'max_time', 'unstable' (a plant fault) or 'interrupted'."""

    ended: str
    message: str
    completion_time_s: float | None
    ticks: int
    wall_time_s: float
    last_poses: np.ndarray


def run_loop(plant, controller: SwarmController, user, progress: RouteProgress, recorder: TickRecorder,
             period_s: float, max_time_s: float, observers: tuple[TickObserver, ...] = (),
             bar: ProgressBar | None = None) -> LoopOutcome:
    """Run control ticks until the goal, the time limit, a plant fault or Ctrl-C."""
    ended, message, completion_time, ticks = "max_time", "", None, 0
    poses = plant.poses()
    wall_start = time.perf_counter()
    try:
        while True:
            t = plant.time_s
            poses = plant.poses()
            centroid, spread = swarm_stats(poses[:, :2])
            leg = progress.update(centroid)
            if progress.reached_goal:
                ended, completion_time = "goal", t
                break
            if t >= max_time_s - 1e-9:
                break
            intent = user.intent(t, poses, progress)
            command = controller.step(poses, intent.thought, intent.eye_command)
            plant.apply(command)  # first: on hardware, logging must not delay the command
            recorder.tick(t, leg, intent, getattr(user, "last_tick", None), command, poses)
            for observer in observers:
                observer.on_tick(t, leg, intent, command, poses)
            plant.advance(period_s)
            recorder.collisions(plant.drain_collisions())
            ticks += 1
            if bar is not None:
                bar.update(progress.fraction(centroid), f"t={t:6.1f}s leg {leg}/4 spread {spread:4.2f} m")
    except PlantFault as exc:
        ended, message = "unstable", str(exc)
    except KeyboardInterrupt:
        ended, message = "interrupted", "stopped by the user (Ctrl-C)"
    return LoopOutcome(ended, message, completion_time, ticks, time.perf_counter() - wall_start, poses)


def controller_meta(controller: SwarmController, robot: RobotGeometry) -> dict:
    """The controller settings a trial log records (simulated and real runs alike)."""
    cfg = controller.config
    return {"gain_preset": cfg.preset, "formation_gain": cfg.formation_gain,
            "drift_speed_m_s": cfg.drift_speed_m_s, "max_speed_m_s": cfg.max_speed_m_s,
            "offset_m": cfg.offset_m, "robot": asdict(robot)}


def least_distance_m(poses: np.ndarray) -> float:
    """Least centre-to-centre distance between two robots over logged poses (T, M, 3)."""
    if poses.shape[0] == 0 or poses.shape[1] < 2:
        return float("inf")
    least = np.inf
    for frame in np.asarray(poses[:, :, :2], dtype=np.float64):
        nearest, _ = cKDTree(frame).query(frame, k=2)
        least = min(least, float(nearest[:, 1].min()))
    return least


def mission_summary(outcome: LoopOutcome, ended: str, progress: RouteProgress, log: TrialLog) -> dict:
    """The summary fields every mission run has, from its loop outcome and its log."""
    poses = outcome.last_poses
    summary = {
        "success": outcome.ended == "goal",
        "ended": ended,
        "completion_time_s": outcome.completion_time_s,
        "leg_spread_m": summarize(log)["leg_spread_m"],
        "legs_reached": progress.leg,
        "min_distance_m": least_distance_m(log.ticks["poses"]),
        "final_max_distance_m": float(np.linalg.norm(poses[:, :2] - poses[:, :2].mean(axis=0), axis=1).max()),
        "wall_time_s": outcome.wall_time_s,
        "control_ticks": outcome.ticks,
    }
    if outcome.message:
        summary["message"] = outcome.message
    return summary
