"""Benchmark of the hardware loop against the digital twin: pose-to-wheel-command latency.

Runs ``run_hardware`` (bsi_mj/hardware_trial.py) on the lab map with 3 robots and the
scripted user for about 10 s against an in-process DigitalTwin (NatNet over UDP on
127.0.0.1 at 120 Hz, XBee API mode 2 on a pty, 15 ms radio latency). Measured:

* latency from a NatNet frame's arrival in the client to the link's write of the wheel
  command computed from it (every robot with a fresh pose, every tick): median, p95, max,
  and the ratio of p95 to the 33.3 ms control period (must be < 1);
* the command rate each twin robot sees (1 s windows);
* the time from cutting the NatNet stream (twin.pause_mocap) to every twin wheel at zero,
  three times (the radio's 15 ms included).

Prints figures, not pass/fail: absolute times depend on the machine.
Run: python bench/bench_hardware_latency.py [--seconds 10]
"""
from __future__ import annotations

import argparse
import io
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

try:
    import bsi_mj  # noqa: F401  (before mujoco: headless rendering)
except ImportError:  # run from a checkout without the package installed
    sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), os.pardir))
    import bsi_mj  # noqa: F401

import numpy as np

from bsi_mj.hardware_trial import run_hardware
from bsi_mj.twin import DigitalTwin

PERIOD_MS = 1000.0 / 30.0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    args = parser.parse_args()
    rates, stops = [], []
    with DigitalTwin("lab", 3, natnet_port=0, link="xbee-api", latency_s=0.015) as twin, \
            tempfile.TemporaryDirectory() as tmp:
        config = Path(tmp) / "trial.toml"
        config.write_text(twin.trial_config_text())
        done = threading.Event()

        def monitor():
            while not done.is_set() and not np.any(twin.wheel_speeds() != 0):
                time.sleep(0.005)
            start = time.monotonic()
            pauses = [0.45 * args.seconds, 0.65 * args.seconds, 0.85 * args.seconds]
            while not done.wait(0.25):
                elapsed = time.monotonic() - start
                if elapsed > 1.5:
                    rates.append((elapsed, twin.command_rate_hz()))
                if pauses and elapsed >= pauses[0]:
                    pauses.pop(0)
                    if not np.any(twin.wheel_speeds() != 0):
                        continue  # already still: nothing to measure
                    twin.pause_mocap()
                    t0 = time.monotonic()
                    while np.any(twin.wheel_speeds() != 0) and time.monotonic() - t0 < 2.0:
                        time.sleep(0.0005)
                    stops.append(time.monotonic() - t0)
                    time.sleep(0.3)
                    twin.resume_mocap()

        thread = threading.Thread(target=monitor, daemon=True)
        thread.start()
        try:
            summary = run_hardware(config, Path(tmp) / "run", progress=False, max_time_s=args.seconds,
                                   err=io.StringIO())
        finally:
            done.set()
            thread.join(5.0)
    lat = summary["latency_ms"]
    window = np.array([r for t, r in rates if t < summary["wall_time_s"] - 1.5]).ravel()  # inside the loop
    print(f"hardware loop vs twin, lab x3, {summary['control_ticks']} ticks in {summary['wall_time_s']:.1f} s")
    print(f"  pose arrival -> wheel command write: median {lat['median']:.2f} ms, p95 {lat['p95']:.2f} ms, "
          f"max {lat['max']:.2f} ms over {lat['n']} robot-ticks")
    print(f"  p95 / control period ({PERIOD_MS:.1f} ms): {lat['p95'] / PERIOD_MS:.3f}"
          f"   median / period: {lat['median'] / PERIOD_MS:.3f}")
    if window.size:
        print(f"  command rate at the twin: median {np.median(window):.1f} Hz, min {window.min():.0f}, "
              f"max {window.max():.0f} (1 s windows); loop {summary['command_rate_hz']:.2f} Hz")
    if stops:
        print(f"  NatNet cut -> all wheels at zero: {', '.join(f'{1000 * s:.0f}' for s in stops)} ms "
              f"(stop age {1000 * summary['health']['loop']['stop_age_s']:.0f} ms + watchdog step + 15 ms radio)")
    h = summary["health"]
    print(f"  late ticks {h['loop']['late_ticks']}, skipped {h['loop']['skipped_ticks']}, "
          f"NatNet {h['natnet']['frame_rate_hz']:.0f} Hz with {h['natnet']['missed_frames']} missed")
    return 0


if __name__ == "__main__":
    sys.exit(main())
