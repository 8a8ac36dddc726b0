"""One mission run: scene, plant, controller and user in the control loop, with outputs.

The loop is the one the hardware runner will share: poses -> intent -> controller ->
plant. In simulation the plant's clock drives everything, so a run is deterministic and
as fast as the machine allows. Outputs land in the run folder: the trial log
``trial.h5`` (written as the run goes), ``summary.json`` (computed from the log and the
plant), the figures ``fig_*.png`` and ``video.mp4``; a run that stops early (goal, time
limit, instability, Ctrl-C) still leaves them readable, and a killed one keeps its log.
"""
from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import mujoco
import numpy as np
from scipy.spatial import cKDTree

from bsi_mj.errors import UsageError
from bsi_mj.maps import MAP_NAMES, map_path
from bsi_mj.mission import RouteProgress, make_user
from bsi_mj.plants import RobotIndex, SimulationUnstable, WheeledPlant, make_plant
from bsi_mj.progress import ProgressBar
from bsi_mj.report import FIGURES, draw_report
from bsi_mj.render import VIDEO_FPS, FrameRenderer, VideoFile, draw_overlay
from bsi_mj.scene import ROBOT_BODY, Scene, build_scene, robot_prefix
from bsi_mj.trial_log import LOG_NAME, TrialLogWriter, code, read_log, standard_streams, summarize
from controllers.safety import segments_from_boxes
from controllers.swarm_controller import ControllerConfig, SwarmController

RUN_FILES = ("summary.json", LOG_NAME, "video.mp4", "scene.xml", *FIGURES)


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
    report: bool = True
    person: object | None = None  # PersonParams for --user simulated (None: defaults)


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


def _run_meta(config: RunConfig, scene: Scene, controller: SwarmController, user) -> dict:
    """What the log records about the run's settings (read back by report and render)."""
    cfg = controller.config
    meta = {
        # a map name where it is a shipped map, else the file's path: what load_map reads back
        "map": scene.map.name if scene.map.name in MAP_NAMES and map_path(scene.map.name) == scene.map.path
        else str(scene.map.path),
        "robots": scene.n_robots,
        "plant": config.plant, "user": user.name, "seed": config.seed, "safety": config.safety,
        "control_rate_hz": config.control_rate_hz,
        "physics_timestep_s": config.timestep_s if config.plant == "wheeled" else None,
        "gain_preset": cfg.preset, "formation_gain": cfg.formation_gain,
        "drift_speed_m_s": cfg.drift_speed_m_s, "max_speed_m_s": cfg.max_speed_m_s,
        "offset_m": cfg.offset_m, "robot": asdict(scene.robot),
    }
    params = getattr(user, "params", None)
    if params is not None:
        meta["person"] = asdict(params)
    return meta


class _TickRecorder:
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


def run_mission(config: RunConfig) -> dict:
    """Run one mission and write its outputs; returns the summary (also in summary.json)."""
    _validate(config)
    scene = build_scene(config.map, config.robots, seed=config.seed)
    controller = build_controller(scene, config.safety, config.control_rate_hz)
    user = make_user(config.user, scene.map, config.seed, config.person)
    plant = make_plant(config.plant, scene, config.timestep_s)
    out = prepare_output_dir(config.out, config.force)
    scene.write(out / "scene.xml")
    progress = RouteProgress(scene.map)
    max_time = scene.map.max_time_s if config.max_time_s is None else config.max_time_s
    dt = 1.0 / config.control_rate_hz
    bar = ProgressBar(f"{scene.map.name} x{config.robots} {config.plant}", enabled=config.progress)

    calibration = None
    if hasattr(user, "calibrate"):
        bar.finish("calibrating the thought decoder (60 s of cued thoughts) ...")
        calibration = user.calibrate()
        bar.finish(f"calibration: {calibration.n_iter} iterations ({calibration.stop_reason}), "
                   f"log-likelihood {calibration.log_likelihood:.1f}, match score {calibration.match_score:.3f}")

    video = renderer = display = None
    if config.video:
        width, height = config.video_size
        renderer = FrameRenderer(scene.model, config.camera, width, height)
        video = VideoFile(out / "video.mp4", width, height)
        # The wheeled plant is drawn from its live data; point robots are posed into a copy.
        display = plant.data if isinstance(plant, WheeledPlant) else mujoco.MjData(scene.model)
        display_index = RobotIndex(scene.model, scene.n_robots)
        axle_height_m = float(scene.spec.body(robot_prefix(0) + ROBOT_BODY).pos[2])

    log = TrialLogWriter(out / LOG_NAME, _run_meta(config, scene, controller, user),
                         standard_streams(scene.n_robots))
    recorder = _TickRecorder(log)
    recorder.calibration(user)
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
            recorder.tick(t, leg, intent, getattr(user, "last_tick", None), command, poses)
            if video is not None and t >= next_frame_s - 0.5 * dt:
                if not isinstance(plant, WheeledPlant):
                    display_index.set_poses(display.qpos, poses, axle_height_m)
                    mujoco.mj_kinematics(scene.model, display)
                    mujoco.mj_camlight(scene.model, display)  # cameras follow the kinematics
                frame = draw_overlay(renderer.render(display), [
                    f"t {t:6.1f} s   leg {leg}/4",
                    f"thought {intent.thought}",
                    f"command {controller.drift.command or '-'}",
                ])
                while t >= next_frame_s - 0.5 * dt:  # slower control rates repeat frames
                    video.write(frame)
                    next_frame_s += 1.0 / VIDEO_FPS
            plant.apply(command)
            plant.advance(dt)
            recorder.collisions(plant.drain_collisions())
            ticks += 1
            bar.update(progress.fraction(centroid),
                       f"t={t:6.1f}s leg {leg}/4 spread {spread:4.2f} m")
    except SimulationUnstable as exc:
        ended, message = "unstable", str(exc)
    except KeyboardInterrupt:
        ended, message = "interrupted", "stopped by the user (Ctrl-C)"
    finally:
        wall = time.perf_counter() - wall_start
        log.close(final={"ended": ended, "completion_time_s": completion_time, "message": message})
        if video is not None:
            video.close()
            renderer.close()
    sim_time = plant.time_s
    logged = summarize(read_log(out / LOG_NAME))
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
        "leg_spread_m": logged["leg_spread_m"],
        "legs_reached": progress.leg,
        "min_distance_m": min_distance,
        "final_max_distance_m": float(np.linalg.norm(poses[:, :2] - poses[:, :2].mean(axis=0), axis=1).max()),
        "sim_time_s": sim_time,
        "wall_time_s": wall,
        "realtime_factor": sim_time / wall if wall > 0 else None,
        "control_rate_hz": config.control_rate_hz,
        "physics_timestep_s": config.timestep_s if config.plant == "wheeled" else None,
        "control_ticks": ticks,
        "video": "video.mp4" if video is not None else None,
        "video_frames": video.frames if video is not None else 0,
    }
    if hasattr(user, "stats"):
        stats = user.stats()
        summary["thought_accuracy"] = logged["thought_accuracy"]
        for key in ("eye_precision", "eye_recall", "eye_f1", "commands_issued", "commands_decoded",
                    "unintended_movements", "blinks", "blink_false_commands"):
            summary[key] = stats.get(key)
        summary["person_mean_tick_ms"] = stats.get("mean_tick_ms")
    if calibration is not None:
        summary["calibration"] = {"iterations": calibration.n_iter, "converged": calibration.converged,
                                  "stop_reason": calibration.stop_reason,
                                  "log_likelihood": calibration.log_likelihood,
                                  "assignment": list(calibration.state_thoughts),
                                  "assignment_score": calibration.match_score}
    if message:
        summary["message"] = message
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=_jsonable) + "\n")
    figures = draw_report(read_log(out / LOG_NAME), scene.map, out) if config.report else []
    outcome = {"goal": f"reached the goal in {completion_time:.1f} s" if completion_time is not None else "",
               "max_time": f"stopped at the time limit ({max_time:.0f} s) on leg {progress.leg}/4",
               "unstable": message, "interrupted": message}[ended]
    bar.finish(f"{outcome}; {sim_time / max(wall, 1e-9):.1f}x real time; summary in {out / 'summary.json'}"
               + (f", {len(figures)} figures" if figures else ""))
    return summary


def _jsonable(value):
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")
