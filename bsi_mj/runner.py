"""One mission run: scene, plant, controller and user in the control loop, with outputs.

The loop is the one the hardware runner will share: poses -> intent -> controller ->
plant. In simulation the plant's clock drives everything, so a run is deterministic and
as fast as the machine allows. Outputs (``ticks.csv`` as the run goes, ``summary.json``
and ``video.mp4``) land in the run folder; a run that stops early (goal, time limit,
instability, Ctrl-C) still leaves them readable.
"""
from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from bsi_mj.errors import UsageError
from bsi_mj.mission import RouteProgress, make_user
from bsi_mj.plants import RobotIndex, SimulationUnstable, WheeledPlant, make_plant
from bsi_mj.progress import ProgressBar
from bsi_mj.render import VIDEO_FPS, FrameRenderer, VideoFile, draw_overlay
from bsi_mj.scene import ROBOT_BODY, Scene, build_scene, robot_prefix
from controllers.safety import segments_from_boxes
from controllers.swarm_controller import ControllerConfig, SwarmController

RUN_FILES = ("summary.json", "ticks.csv", "video.mp4", "scene.xml")


@dataclass
class RunConfig:
    """Everything that defines a run (the CLI's options)."""

    map: str = "campus"
    robots: int = 128
    user: str = "scripted"
    plant: str = "wheeled"
    seed: int = 0
    out: Path = Path("runs/run")
    video: bool = False
    camera: str = "overview"
    max_time_s: float | None = None
    control_rate_hz: float = 30.0
    timestep_s: float = 0.002
    safety: bool = True
    force: bool = False
    progress: bool = True
    video_size: tuple[int, int] = (640, 480)
    extra: dict = field(default_factory=dict)


def prepare_output_dir(path: Path, force: bool) -> Path:
    """Create the run folder; refuse one that holds a run unless ``force``; check writable."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UsageError(f"output path {path} is a file; give a folder for --out")
    existing = [name for name in RUN_FILES if (path / name).exists()]
    if existing and not force:
        raise UsageError(f"{path} already holds a run ({existing[0]}); choose another --out or add --force")
    try:
        path.mkdir(parents=True, exist_ok=True)
        probe = path / ".write-test"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise UsageError(f"cannot write to output folder {path}: {exc.strerror}; choose a writable --out") from exc
    for name in existing:
        (path / name).unlink()
    return path


def build_controller(scene: Scene, safety: bool = True, control_rate_hz: float = 30.0) -> SwarmController:
    """The swarm controller for a scene: map's gain preset and drift, robot's geometry, walls."""
    m = scene.map
    try:
        config = ControllerConfig(
            geometry=scene.robot,
            preset=m.gain_preset,
            formation_gain=m.formation_gain,
            drift_speed_m_s=m.drift_speed_m_s,
            dt_s=1.0 / control_rate_hz,
        )
        if not safety:
            config.safety = replace(config.safety, enabled=False)
        return SwarmController(config, walls=segments_from_boxes(*m.wall_arrays()))
    except ValueError as exc:
        raise UsageError(f"map {m.path}: {exc}") from exc


class TickLog:
    """Per-tick trace written as the run goes (CSV, flushed every second of sim time)."""

    COLUMNS = ("time_s", "leg", "thought", "command", "centroid_x_m", "centroid_y_m", "spread_m",
               "min_distance_m", "safety_active", "a_m2_s", "b_m3_s", "drift_x_m_s", "drift_y_m_s")

    def __init__(self, path: Path, flush_every: int = 30) -> None:
        self._file = open(path, "w", newline="")
        self._writer = csv.writer(self._file)
        self._writer.writerow(self.COLUMNS)
        self._flush_every = flush_every
        self._rows = 0

    def write(self, row: tuple) -> None:
        self._writer.writerow(row)
        self._rows += 1
        if self._rows % self._flush_every == 0:
            self._file.flush()

    def close(self) -> None:
        self._file.close()


def swarm_stats(positions_m: np.ndarray) -> tuple[np.ndarray, float, float]:
    """Centroid (2,), spread (mean distance from the centroid, m) and least pair distance (m)."""
    centroid = positions_m.mean(axis=0)
    spread = float(np.linalg.norm(positions_m - centroid, axis=1).mean())
    if len(positions_m) < 2:
        return centroid, spread, float("inf")
    nearest, _ = cKDTree(positions_m).query(positions_m, k=2)
    return centroid, spread, float(nearest[:, 1].min())


def _validate(config: RunConfig) -> None:
    """Reject bad options before anything is built or written."""
    from bsi_mj.mission import USERS
    from bsi_mj.plants import PLANTS
    from bsi_mj.render import CAMERAS

    for option, value, allowed in (("--plant", config.plant, PLANTS), ("--user", config.user, USERS),
                                   ("--camera", config.camera, CAMERAS)):
        if value not in allowed:
            raise UsageError(f"unknown {option[2:]} '{value}': choose one of {', '.join(allowed)}")
    for option, value in (("--control-rate", config.control_rate_hz), ("--timestep", config.timestep_s),
                          ("--max-time", 1.0 if config.max_time_s is None else config.max_time_s)):
        if not (np.isfinite(value) and value > 0):
            raise UsageError(f"{option} must be a positive number (got {value})")
    if config.timestep_s > 1.0 / config.control_rate_hz:
        raise UsageError(f"--timestep ({config.timestep_s} s) must not exceed the control period "
                         f"({1.0 / config.control_rate_hz:.4f} s); use a smaller --timestep")


def run_mission(config: RunConfig) -> dict:
    """Run one mission and write its outputs; returns the summary (also in summary.json)."""
    _validate(config)
    scene = build_scene(config.map, config.robots, seed=config.seed)
    controller = build_controller(scene, config.safety, config.control_rate_hz)
    user = make_user(config.user, scene.map, config.seed)
    plant = make_plant(config.plant, scene, config.timestep_s)
    out = prepare_output_dir(config.out, config.force)
    scene.write(out / "scene.xml")
    progress = RouteProgress(scene.map)
    max_time = scene.map.max_time_s if config.max_time_s is None else config.max_time_s
    dt = 1.0 / config.control_rate_hz

    video = renderer = display = None
    if config.video:
        width, height = config.video_size
        renderer = FrameRenderer(scene.model, config.camera, width, height)
        video = VideoFile(out / "video.mp4", width, height)
        # The wheeled plant is drawn from its live data; point robots are posed into a copy.
        display = plant.data if isinstance(plant, WheeledPlant) else mujoco.MjData(scene.model)
        display_index = RobotIndex(scene.model, scene.n_robots)
        axle_height_m = float(scene.spec.body(robot_prefix(0) + ROBOT_BODY).pos[2])

    log = TickLog(out / "ticks.csv", flush_every=max(1, int(round(config.control_rate_hz))))
    bar = ProgressBar(f"{scene.map.name} x{config.robots} {config.plant}", enabled=config.progress)
    leg_spreads: list[list[float]] = [[] for _ in range(4)]
    min_distance = float("inf")
    ended, message = "max_time", ""
    completion_time = None
    ticks = 0
    next_frame_s = 0.0
    wall_start = time.perf_counter()
    try:
        while True:
            t = plant.time_s
            poses = plant.poses()
            centroid, spread, closest = swarm_stats(poses[:, :2])
            min_distance = min(min_distance, closest)
            leg = progress.update(centroid)
            if progress.reached_goal:
                ended, completion_time = "goal", t
                break
            if t >= max_time - 1e-9:
                break
            intent = user.intent(t, poses, progress)
            command = controller.step(poses, intent.thought, intent.eye_command)
            leg_spreads[leg - 1].append(spread)
            log.write((f"{t:.4f}", leg, intent.thought, intent.eye_command or "", f"{centroid[0]:.4f}",
                       f"{centroid[1]:.4f}", f"{spread:.4f}", f"{closest:.4f}", command.safety_active,
                       f"{command.a:.6g}", f"{command.b:.6g}", f"{command.drift_m_s[0]:.4f}",
                       f"{command.drift_m_s[1]:.4f}"))
            if video is not None and t >= next_frame_s - 0.5 * dt:
                if not isinstance(plant, WheeledPlant):
                    display_index.set_poses(display.qpos, poses, axle_height_m)
                    mujoco.mj_kinematics(scene.model, display)
                    mujoco.mj_camlight(scene.model, display)  # cameras follow the kinematics
                frame = draw_overlay(renderer.render(display), [
                    f"t {t:6.1f} s   leg {leg}/4",
                    f"thought {intent.thought}",
                    f"command {intent.eye_command or '-'}",
                ])
                while t >= next_frame_s - 0.5 * dt:  # slower control rates repeat frames
                    video.write(frame)
                    next_frame_s += 1.0 / VIDEO_FPS
            plant.apply(command)
            plant.advance(dt)
            ticks += 1
            bar.update(progress.fraction(centroid),
                       f"t={t:6.1f}s leg {leg}/4 spread {spread:4.2f} m")
    except SimulationUnstable as exc:
        ended, message = "unstable", str(exc)
    except KeyboardInterrupt:
        ended, message = "interrupted", "stopped by the user (Ctrl-C)"
    finally:
        log.close()
        if video is not None:
            video.close()
            renderer.close()
    wall = time.perf_counter() - wall_start
    sim_time = plant.time_s
    summary = {
        "success": ended == "goal",
        "ended": ended,
        "completion_time_s": completion_time,
        "map": scene.map.name,
        "robots": config.robots,
        "plant": config.plant,
        "user": user.name,
        "seed": config.seed,
        "safety": config.safety,
        "collisions": dict(plant.collisions),
        "leg_spread_m": [float(np.mean(s)) if s else None for s in leg_spreads],
        "legs_reached": progress.leg,
        "min_distance_m": min_distance,
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "realtime_factor": sim_time / wall if wall > 0 else None,
        "control_rate_hz": config.control_rate_hz,
        "physics_timestep_s": config.timestep_s if config.plant == "wheeled" else None,
        "control_ticks": ticks,
        "video": "video.mp4" if video is not None else None,
        "video_frames": video.frames if video is not None else 0,
    }
    if message:
        summary["message"] = message
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    outcome = {"goal": f"reached the goal in {completion_time:.1f} s" if completion_time is not None else "",
               "max_time": f"stopped at the time limit ({max_time:.0f} s) on leg {progress.leg}/4",
               "unstable": message, "interrupted": message}[ended]
    bar.finish(f"{outcome}; {sim_time / max(wall, 1e-9):.1f}x real time; summary in {out / 'summary.json'}")
    return summary
