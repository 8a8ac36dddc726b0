"""Off-screen rendering of a scene to frames and MP4 video, with a small text overlay.

Headless by default: ``bsi_mj`` sets MUJOCO_GL=egl when unset, before any renderer is
imported. Shadows and reflections are off and geometry is coarse (the maps'
<visual><quality>): with software GL that is the difference between ~14 ms and ~470 ms
per 128-robot frame.
"""
from __future__ import annotations

from pathlib import Path

import cv2
import mujoco
import numpy as np

from bsi_mj.errors import UsageError

CAMERAS = ("overview", "gopro")
VIDEO_FPS = 30


class FrameRenderer:
    """Renders a named camera of a model to RGB frames (H, W, 3) uint8."""

    def __init__(self, model: mujoco.MjModel, camera: str, width: int = 640, height: int = 480) -> None:
        if camera not in CAMERAS:
            raise UsageError(f"unknown camera '{camera}': choose one of {', '.join(CAMERAS)}")
        try:
            model.camera(camera)
        except KeyError as exc:
            raise UsageError(f"the map has no camera named '{camera}'") from exc
        self.camera = camera
        try:
            self._renderer = mujoco.Renderer(model, height=height, width=width)
        except Exception as exc:  # GL context failures surface as various error types
            raise UsageError(
                f"cannot open an off-screen renderer ({exc}); set MUJOCO_GL=egl or osmesa"
            ) from exc
        self._option = mujoco.MjvOption()
        self._option.sitegroup[5] = 0
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = 0

    def render(self, data: mujoco.MjData) -> np.ndarray:
        self._renderer.update_scene(data, camera=self.camera, scene_option=self._option)
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        return self._renderer.render()

    def close(self) -> None:
        self._renderer.close()


def draw_overlay(frame_rgb: np.ndarray, lines: list[str]) -> np.ndarray:
    """Frame (BGR, for OpenCV) with the given text lines in a dark box at the top left."""
    bgr = cv2.cvtColor(frame_rgb, cv2.COLOR_RGB2BGR)
    scale, thickness, step = 0.5, 1, 18
    width = max(cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, scale, thickness)[0][0] for t in lines)
    box = bgr[4 : 10 + step * len(lines), 4 : 16 + width]
    box[:] = (0.35 * box).astype(np.uint8)
    for k, text in enumerate(lines):
        cv2.putText(bgr, text, (10, 20 + step * k), cv2.FONT_HERSHEY_SIMPLEX, scale,
                    (255, 255, 255), thickness, cv2.LINE_AA)
    return bgr


class VideoFile:
    """An MP4 file written frame by frame (BGR frames); closed files are playable."""

    def __init__(self, path: str | Path, width: int, height: int, fps: int = VIDEO_FPS) -> None:
        self.path = Path(path)
        self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
        if not self._writer.isOpened():
            raise UsageError(f"cannot open video file {self.path} for writing; check the folder is writable")
        self.frames = 0

    def write(self, frame_bgr: np.ndarray) -> None:
        self._writer.write(frame_bgr)
        self.frames += 1

    def close(self) -> None:
        self._writer.release()
