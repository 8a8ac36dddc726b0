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
from dataclasses import asdict, dataclass
from pathlib import Path

import mujoco
import numpy as np

from bsi_mj.errors import UsageError
from bsi_mj.maps import MAP_NAMES, map_path
from bsi_mj.mission import RouteProgress, build_controller, make_user
from bsi_mj.loop import TickRecorder, controller_meta, mission_summary, run_loop
from bsi_mj.plants import RobotIndex, WheeledPlant, make_plant
from bsi_mj.progress import ProgressBar
from bsi_mj.report import FIGURES, draw_report
from bsi_mj.render import VIDEO_FPS, FrameRenderer, VideoFile, draw_overlay
from bsi_mj.scene import ROBOT_BODY, Scene, build_scene, robot_prefix
from bsi_mj.trial_log import LOG_NAME, TrialLogWriter, json_default, read_log, standard_streams, summarize
from controllers.swarm_controller import SwarmController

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
    meta = {
        # a map name where it is a shipped map, else the file's path: what load_map reads back
        "map": scene.map.name if scene.map.name in MAP_NAMES and map_path(scene.map.name) == scene.map.path
        else str(scene.map.path),
        "robots": scene.n_robots,
        "plant": config.plant, "user": user.name, "seed": config.seed, "safety": config.safety,
        "control_rate_hz": config.control_rate_hz,
        "physics_timestep_s": config.timestep_s if config.plant == "wheeled" else None,
        **controller_meta(controller, scene.robot),
    }
    params = getattr(user, "params", None)
    if params is not None:
        meta["person"] = asdict(params)
    return meta


class _VideoObserver:
    """Writes a 30 fps video of the run as it goes, with time, leg, thought and command."""

    def __init__(self, scene: Scene, plant, controller: SwarmController, config: RunConfig, path: Path,
                 period_s: float) -> None:
        width, height = config.video_size
        self.scene, self.plant, self.controller, self.period_s = scene, plant, controller, period_s
        self.renderer = FrameRenderer(scene.model, config.camera, width, height)
        self.file = VideoFile(path, width, height)
        # The wheeled plant is drawn from its live data; point robots are posed into a copy.
        self.live = isinstance(plant, WheeledPlant)
        self.display = plant.data if self.live else mujoco.MjData(scene.model)
        self.index = RobotIndex(scene.model, scene.n_robots)
        self.axle_height_m = float(scene.spec.body(robot_prefix(0) + ROBOT_BODY).pos[2])
        self.next_frame_s = 0.0

    def on_tick(self, t, leg, intent, command, poses) -> None:
        if t < self.next_frame_s - 0.5 * self.period_s:
            return
        if not self.live:
            self.index.set_poses(self.display.qpos, poses, self.axle_height_m)
            mujoco.mj_kinematics(self.scene.model, self.display)
            mujoco.mj_camlight(self.scene.model, self.display)  # cameras follow the kinematics
        frame = draw_overlay(self.renderer.render(self.display), [
            f"t {t:6.1f} s   leg {leg}/4",
            f"thought {intent.thought}",
            f"command {self.controller.drift.command or '-'}",
        ])
        while t >= self.next_frame_s - 0.5 * self.period_s:  # slower control rates repeat frames
            self.file.write(frame)
            self.next_frame_s += 1.0 / VIDEO_FPS

    def close(self) -> None:
        self.file.close()
        self.renderer.close()


def run_mission(config: RunConfig) -> dict:
    """Run one mission and write its outputs; returns the summary (also in summary.json)."""
    _validate(config)
    scene = build_scene(config.map, config.robots, seed=config.seed)
    controller = build_controller(scene.map, scene.robot, config.safety, config.control_rate_hz)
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

    video = _VideoObserver(scene, plant, controller, config, out / "video.mp4", dt) if config.video else None

    log = TrialLogWriter(out / LOG_NAME, _run_meta(config, scene, controller, user),
                         standard_streams(scene.n_robots))
    recorder = TickRecorder(log)
    recorder.calibration(user)
    observers = () if video is None else (video,)
    try:
        outcome = run_loop(plant, controller, user, progress, recorder, dt, max_time, observers, bar)
    except BaseException as exc:  # a bug: keep what was logged, say so in the log, re-raise
        log.close(final={"ended": "error", "message": f"{type(exc).__name__}: {exc}"})
        raise
    finally:
        if video is not None:
            video.close()
    log.close(final={"ended": outcome.ended, "completion_time_s": outcome.completion_time_s,
                     "message": outcome.message})
    sim_time = plant.time_s
    logged_run = read_log(out / LOG_NAME)
    summary = {
        **mission_summary(outcome, outcome.ended, progress, logged_run),
        "map": scene.map.name,
        "robots": config.robots,
        "plant": config.plant,
        "user": user.name,
        "seed": config.seed,
        "safety": config.safety,
        "collisions": dict(plant.collisions),
        "sim_time_s": sim_time,
        "realtime_factor": sim_time / outcome.wall_time_s if outcome.wall_time_s > 0 else None,
        "control_rate_hz": config.control_rate_hz,
        "physics_timestep_s": config.timestep_s if config.plant == "wheeled" else None,
        "video": "video.mp4" if video is not None else None,
        "video_frames": video.file.frames if video is not None else 0,
    }
    if hasattr(user, "stats"):
        stats = user.stats()
        summary["thought_accuracy"] = summarize(logged_run)["thought_accuracy"]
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
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default) + "\n")
    figures = draw_report(logged_run, scene.map, out) if config.report else []
    done = {"goal": f"reached the goal in {outcome.completion_time_s or 0:.1f} s",
            "max_time": f"stopped at the time limit ({max_time:.0f} s) on leg {progress.leg}/4",
            "unstable": outcome.message, "interrupted": outcome.message}[outcome.ended]
    bar.finish(f"{done}; {sim_time / max(outcome.wall_time_s, 1e-9):.1f}x real time; summary in "
               f"{out / 'summary.json'}" + (f", {len(figures)} figures" if figures else ""))
    return summary
