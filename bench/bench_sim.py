"""Simulation speed: the full campus mission against the bare scene, and video frame rate.

Prints ratios against baselines measured in this same run (no absolute pass/fail):
- the full 128-robot campus run (controller, safety layer, logging, no video) as a share
  of the bare composed scene's step rate (mj_step alone, robots idle): goal >= 0.85;
- the full run's real-time factor on one core: goal >= 2;
- 640x480 frames per wall-clock second of the 128-robot scene with software GL: goal >= 30.

Usage: python bench/bench_sim.py [--robots 128] [--out bench/results_sim.json]
"""
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")  # one core, as the goal is stated

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import bsi_mj  # noqa: F401  (sets MUJOCO_GL=egl before mujoco is imported)
import mujoco

from bsi_mj.render import FrameRenderer, draw_overlay
from bsi_mj.runner import RunConfig, run_mission
from bsi_mj.scene import build_scene


def bare_step_rate(n_robots: int, steps: int) -> float:
    """Steps per second of the composed campus scene under mj_step alone."""
    scene = build_scene("campus", n_robots, seed=0)
    data = mujoco.MjData(scene.model)
    for _ in range(200):  # settle on the wheels
        mujoco.mj_step(scene.model, data)
    start = time.perf_counter()
    for _ in range(steps):
        mujoco.mj_step(scene.model, data)
    return steps / (time.perf_counter() - start)


def render_rate(n_robots: int, frames: int, camera: str) -> float:
    """Frames per second (render + overlay) of the composed campus scene at 640x480."""
    scene = build_scene("campus", n_robots, seed=0)
    data = mujoco.MjData(scene.model)
    mujoco.mj_forward(scene.model, data)
    renderer = FrameRenderer(scene.model, camera, 640, 480)
    renderer.render(data)
    start = time.perf_counter()
    for k in range(frames):
        mujoco.mj_step(scene.model, data)
        draw_overlay(renderer.render(data), [f"frame {k}", "thought disperse", "command right"])
    rate = frames / (time.perf_counter() - start)
    renderer.close()
    return rate


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", type=int, default=128)
    parser.add_argument("--bare-steps", type=int, default=10000)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--out", type=Path, default=None, help="also write the figures as JSON")
    args = parser.parse_args()

    print(f"bare scene: {args.robots} robots, {args.bare_steps} mj_step calls ...", flush=True)
    bare = bare_step_rate(args.robots, args.bare_steps)
    print(f"  {bare:.0f} steps/s", flush=True)

    print("full campus mission (wheeled, scripted, safety on, no video) ...", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        summary = run_mission(RunConfig(map="campus", robots=args.robots, plant="wheeled", seed=0,
                                        out=Path(tmp) / "run", progress=sys.stderr.isatty()))
    plant_steps = summary["sim_time_s"] / summary["physics_timestep_s"]
    full = plant_steps / summary["wall_time_s"]
    print(f"  {full:.0f} steps/s, {summary['realtime_factor']:.2f}x real time, success={summary['success']}",
          flush=True)

    results = {"robots": args.robots, "bare_steps_per_s": bare, "full_run_steps_per_s": full,
               "full_over_bare": full / bare, "realtime_factor": summary["realtime_factor"],
               "mission_success": summary["success"]}
    for camera in ("overview", "gopro"):
        print(f"rendering {args.frames} frames at 640x480, camera {camera} ...", flush=True)
        results[f"render_fps_{camera}"] = render_rate(args.robots, args.frames, camera)
        print(f"  {results[f'render_fps_{camera}']:.1f} frames/s", flush=True)

    print()
    print(f"full run / bare mj_step step rate : {results['full_over_bare']:.3f}   (goal >= 0.85)")
    print(f"full run real-time factor         : {results['realtime_factor']:.2f}    (goal >= 2)")
    for camera in ("overview", "gopro"):
        fps = results[f"render_fps_{camera}"]
        print(f"video frames/s ({camera:8s})        : {fps:.1f}    (goal >= 30; {fps / 30:.2f}x)")
    if args.out:
        args.out.write_text(json.dumps(results, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
