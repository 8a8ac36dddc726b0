"""Re-render a logged run without simulating it again (``bsi-mj render DIR``)."""
from __future__ import annotations

from pathlib import Path

import mujoco

from bsi_mj.errors import UsageError
from bsi_mj.plants import RobotIndex
from bsi_mj.progress import ProgressBar
from bsi_mj.render import VIDEO_FPS, FrameRenderer, VideoFile, draw_overlay
from bsi_mj.scene import ROBOT_BODY, build_scene, robot_prefix
from bsi_mj.trial_log import LOG_NAME, LogError, names, read_log
from controllers.gains import command_for_drift


def render_run(run_dir: Path, camera: str, out: Path, force: bool = False, progress: bool = True,
               size: tuple[int, int] = (640, 480)) -> Path:
    """Write a 30 fps video of the logged poses of ``run_dir`` as seen by ``camera``."""
    run_dir, out = Path(run_dir), Path(out)
    try:
        log = read_log(run_dir / LOG_NAME)
    except LogError as exc:
        raise UsageError(str(exc)) from exc
    if out.exists() and not force:
        raise UsageError(f"{out} already exists; choose another --out or add --force")
    if not log.has("ticks"):
        raise UsageError(f"{log.path} holds no control ticks; nothing to render")
    meta = log.meta
    ticks = log.streams["ticks"]
    scene = build_scene(meta["map"], int(meta["robots"]), seed=int(meta.get("seed", 0)))
    index = RobotIndex(scene.model, scene.n_robots)
    data = mujoco.MjData(scene.model)
    axle_height_m = float(scene.spec.body(robot_prefix(0) + ROBOT_BODY).pos[2])
    renderer = FrameRenderer(scene.model, camera, *size)
    times = ticks["time_s"]
    out.parent.mkdir(parents=True, exist_ok=True)
    video = VideoFile(out, *size)
    bar = ProgressBar(f"render {run_dir.name}", enabled=progress)
    next_frame_s = 0.0
    period = float(times[1] - times[0]) if len(times) > 1 else 1.0 / VIDEO_FPS
    try:
        for k, t in enumerate(times):
            if t < next_frame_s - 0.5 * period:
                continue
            index.set_poses(data.qpos, ticks["poses"][k], axle_height_m)
            mujoco.mj_kinematics(scene.model, data)
            mujoco.mj_camlight(scene.model, data)
            frame = draw_overlay(renderer.render(data), [
                f"t {t:6.1f} s   leg {int(ticks['leg'][k])}/4",
                f"thought {names('thoughts', ticks['thought_decoded'][k:k + 1])[0] or '-'}",
                f"command {command_for_drift(ticks['drift_m_s'][k]) or '-'}",
            ])
            while t >= next_frame_s - 0.5 * period:
                video.write(frame)
                next_frame_s += 1.0 / VIDEO_FPS
            bar.update((k + 1) / len(times), f"frame {video.frames}")
    finally:
        video.close()
        renderer.close()
    bar.finish(f"{video.frames} frames written to {out}")
    return out
