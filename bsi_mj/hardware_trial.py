"""Hardware trials: ``bsi-mj hardware --config trial.toml`` drives real m3pi robots.

The same control loop as the simulator (:func:`bsi_mj.loop.run_loop`) and the same
:class:`~controllers.swarm_controller.SwarmController` (built by
:func:`bsi_mj.mission.build_controller` for the map), with a :class:`HardwarePlant` in
place of MuJoCo: poses come from Motive over NatNet (:class:`hardware.natnet.NatNetClient`),
wheel speeds go out over the radio (:class:`hardware.transports.XBeeApiLink` or
:class:`~hardware.transports.SerialTransparentLink`), and ``advance`` waits for the next
tick of a fixed-rate wall-clock schedule (30 Hz by default). The run leaves the same
``trial.h5``, ``summary.json`` and figures as a simulated run (``meta.plant = 'hardware'``),
so ``bsi-mj report`` and ``bsi-mj render`` work on it.

Safety, every tick, per robot (in this order of precedence):

* **Stale pose.** A command stays in effect at the robot until the next one arrives: one
  control period plus the radio's latency. So that a robot never drives on a pose older
  than ``stale_pose_s`` (0.2 s), a tick stops a robot whose pose is already older than
  ``stale_pose_s - period - RADIO_LATENCY_BUDGET_S`` (0.142 s at 30 Hz; never less than
  half of ``stale_pose_s``). Between ticks a watchdog checks the ages every
  ``WATCHDOG_STEP_S`` and stops such a robot at once, so a lost stream stops the robots
  about ``stop_age + radio latency`` after the last frame whatever the tick phase. The
  controller still sees its last pose; the robot is flagged and reported. Every pose
  stale: every robot stopped.
* **Outside the arena.** A robot whose (last) position is outside the map's
  ``bounds_m`` (the box around its walls) is stopped.
* **Speed limit.** Each robot's wheel pair is scaled down together (curvature kept) so
  that neither wheel exceeds what its calibration allows
  (``max_wheel_rad_s * max_speed_byte / (127 * gain)``).
* **Rigid bodies not streamed.** A robot whose rigid-body id never appears in the NatNet
  stream during the start-up wait is reported, sent stops every tick and left out of the
  swarm (the controller, the route's centroid and the log hold the others).
* **Ending.** Goal, time limit, Ctrl-C, SIGTERM, a link fault or any error: stop commands
  go to every robot, ``STOP_REPEATS`` times ``STOP_REPEAT_GAP_S`` apart, with Ctrl-C
  ignored meanwhile, before anything else is done. Stops are also sent when the link opens.

A serial port that fails mid-run never raises (hardware/transports.py): robots that can
still be reached are stopped, the message is printed and the port is reopened with
backoff; down for more than ``LINK_DOWN_LIMIT_S`` ends the run (:class:`LinkFault`).

``--dry-run`` opens no serial port: each tick prints the bytes it would send per robot
(hex); NatNet poses are still needed.
"""
from __future__ import annotations

import json
import math
import os
import select
import signal
import sys
import termios
import threading
import time
import tty
from dataclasses import replace
from pathlib import Path
from typing import Callable, Sequence, TextIO

import numpy as np

from bsi_mj.errors import UsageError
from bsi_mj.loop import PlantFault
from bsi_mj.mission import Intent, RouteProgress, ScriptedUser
from hardware import m3pi
from hardware.transports import LinkHealth

RADIO_LATENCY_BUDGET_S = 0.025  # unverified: one XBee hop + serial at both ends (the twin uses 15 ms)
STOP_REPEATS = 5
STOP_REPEAT_GAP_S = 0.02
WAIT_FOR_POSES_S = 3.0  # start-up: how long to wait for every rigid body to appear
LINK_DOWN_LIMIT_S = 30.0
HEALTH_EVERY_S = 5.0
WATCHDOG_STEP_S = 0.004  # between ticks, pose ages are checked this often
PLANT_NAME = "hardware"


class LinkFault(PlantFault):
    """The radio link has been down too long (or failed in a way it cannot recover from)."""


def stop_age_s(stale_pose_s: float, period_s: float, radio_latency_s: float = RADIO_LATENCY_BUDGET_S) -> float:
    """Pose age (s) from which a tick stops a robot (see the module docstring)."""
    return max(stale_pose_s - period_s - radio_latency_s, 0.5 * stale_pose_s)


def wheel_limits_rad_s(calibrations: Sequence[m3pi.MotorCalibration]) -> np.ndarray:
    """(M,) the largest wheel speed each robot's calibration lets through (rad/s)."""
    return np.array([c.max_wheel_rad_s * c.max_speed_byte / (m3pi.FULL_SPEED_BYTE * max(c.gain, 1e-12))
                     for c in calibrations])


def limit_wheels(wheels: np.ndarray, limits: np.ndarray) -> np.ndarray:
    """Scale each robot's (left, right) pair by one factor so both fit its limit."""
    w = np.asarray(wheels, dtype=float)
    peak = np.abs(w).max(axis=1)
    scale = np.where(peak > limits, limits / np.maximum(peak, 1e-12), 1.0)
    return w * scale[:, None]


# ---------------------------------------------------------------------------- the plant

class HardwarePlant:
    """The real robots behind NatNet and a radio link, fitting run_loop's plant seam.

    ``client``: anything with ``latest_poses(ids) -> (poses, ages)`` (a NatNetClient).
    ``link``: anything with ``send_all((N, 2))``, ``health`` and ``totals()`` (a RobotLink
    or :class:`DryRunLink`), one row per configured robot. ``active``: the link rows the
    loop drives (the others are sent stops every tick); poses() and apply() use those rows.
    """

    def __init__(self, client, link, rigid_body_ids: Sequence[int], *, bounds_m, period_s: float,
                 stale_pose_s: float, limits_rad_s: Sequence[float], active: Sequence[int] | None = None,
                 names: Sequence[str] | None = None, radio_latency_s: float = RADIO_LATENCY_BUDGET_S,
                 link_down_limit_s: float = LINK_DOWN_LIMIT_S, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep, on_message: Callable[[str], None] | None = None):
        self.client, self.link = client, link
        self.ids = [int(i) for i in rigid_body_ids]
        n = len(self.ids)
        self.active = list(range(n)) if active is None else [int(i) for i in active]
        if not self.active:
            raise ValueError("no active robots")
        self.names = list(names) if names is not None else [f"robot{i + 1}" for i in range(n)]
        self.n_configured = n
        self.n_robots = len(self.active)
        self._active_ids = [self.ids[i] for i in self.active]
        low, high = bounds_m
        self.bounds_low, self.bounds_high = np.asarray(low, float), np.asarray(high, float)
        self.period_s = float(period_s)
        self.stale_pose_s = float(stale_pose_s)
        self.stop_age_s = stop_age_s(self.stale_pose_s, self.period_s, radio_latency_s)
        self.limits = np.asarray(limits_rad_s, dtype=float)[self.active]
        self.link_down_limit_s = float(link_down_limit_s)
        self._clock, self._sleep = clock, sleep
        self._report = on_message or (lambda msg: None)
        self._t0 = clock()
        self._next_tick = self._t0
        m = self.n_robots
        self._last = np.full((m, 3), np.nan)
        self._ages = np.full(m, np.inf)
        self._arrival = np.full(m, -np.inf)
        self._new = np.zeros(m, bool)
        self._stale = np.zeros(m, bool)
        self._outside = np.zeros(m, bool)
        self._down_since: float | None = None
        # counters
        self.ticks = 0
        self.late_ticks = 0
        self.skipped_ticks = 0
        self.stale_stops = np.zeros(m, int)  # robot-ticks stopped for a stale pose
        self.outside_stops = np.zeros(m, int)
        self.all_stale_ticks = 0
        self.watchdog_stops = 0  # robots stopped between ticks (as soon as their pose went stale)
        self.latencies_s: list[float] = []  # frame arrival -> link write, per robot and tick with a new frame
        self.last_sent = np.zeros((n, 2))

    def start_clock(self) -> None:
        """Time zero and the first tick slot: now (call just before the loop starts)."""
        self._t0 = self._clock()
        self._next_tick = self._t0

    # -- the seam
    @property
    def time_s(self) -> float:
        return self._clock() - self._t0

    def poses(self) -> np.ndarray:
        """(M, 3) latest poses of the active robots; a stale robot keeps its last pose."""
        now = self._clock()
        poses, ages = self.client.latest_poses(self._active_ids, now_s=now)
        fresh = np.all(np.isfinite(poses), axis=1)
        self._last[fresh] = poses[fresh]
        self._ages = np.where(fresh, ages, np.inf)
        self._new = (now - self._ages) > self._arrival  # a frame came since the last tick
        self._arrival = now - self._ages
        if not np.all(np.isfinite(self._last)):
            # only before a robot's first pose (run_hardware waits for them): hold it at the others' centroid
            known = np.all(np.isfinite(self._last), axis=1)
            fill = self._last[known, :2].mean(axis=0) if known.any() else np.zeros(2)
            self._last[~known] = [fill[0], fill[1], 0.0]
        return self._last.copy()

    def apply(self, command) -> None:
        wheels = np.asarray(command.wheel_speeds_rad_s, dtype=float)
        if wheels.shape != (self.n_robots, 2):
            raise ValueError(f"wheel speeds must be ({self.n_robots}, 2), got {wheels.shape}")
        wheels = limit_wheels(np.where(np.isfinite(wheels), wheels, 0.0), self.limits)
        stale = self._ages > self.stop_age_s
        xy = self._last[:, :2]
        outside = np.any((xy < self.bounds_low) | (xy > self.bounds_high), axis=1)
        if stale.all():
            self.all_stale_ticks += 1
        stop = stale | outside
        wheels[stop] = 0.0
        self.stale_stops += stale
        self.outside_stops += outside & ~stale
        self._flag(stale, outside)
        full = np.zeros((self.n_configured, 2))
        full[self.active] = wheels
        try:
            self.link.send_all(full)
        except (OSError, ValueError) as exc:
            raise LinkFault(f"sending wheel commands failed: {exc}") from exc
        written = self._clock()
        self.last_sent = full
        measured = ~stale & self._new  # commands computed from a pose that is new this tick
        if measured.any():
            self.latencies_s.extend((written - self._arrival[measured]).tolist())
        self._check_link(written)
        self.ticks += 1

    def advance(self, duration_s: float) -> None:
        """Wait until the next tick of the fixed-rate schedule (counting late ticks)."""
        self._next_tick += float(duration_s)
        now = self._clock()
        behind = now - self._next_tick
        if behind > duration_s:  # a whole slot missed: skip it and keep the schedule
            missed = int(behind // duration_s)
            self.skipped_ticks += missed
            self._next_tick += missed * duration_s
            behind -= missed * duration_s
        if behind > 0.5 * duration_s:
            self.late_ticks += 1
        while True:  # sleep in short steps, watching the poses in between
            remaining = self._next_tick - self._clock()
            if remaining <= 0:
                return
            self._sleep(min(remaining, WATCHDOG_STEP_S))
            self._watchdog()

    def _watchdog(self) -> None:
        """Between ticks: stop at once a moving robot whose pose has just gone stale."""
        now = self._clock()
        poses, ages = self.client.latest_poses(self._active_ids, now_s=now)
        ages = np.where(np.all(np.isfinite(poses), axis=1), ages, np.inf)
        moving = np.any(self.last_sent[self.active] != 0.0, axis=1)
        newly = (ages > self.stop_age_s) & ~self._stale & moving
        for k in np.flatnonzero(newly):
            i = self.active[k]
            self.link.send_wheels(i, (0.0, 0.0))
            self.last_sent[i] = 0.0
        if newly.any():
            self.watchdog_stops += int(newly.sum())
            self._ages = np.maximum(self._ages, np.where(newly, ages, 0.0))
            self._flag(self._stale | newly, self._outside)

    def drain_collisions(self) -> list:
        return []  # real robots sense no contacts

    # -- safety bookkeeping
    def _label(self, k: int) -> str:
        i = self.active[k]
        return f"robot {self.names[i]} (rigid body {self.ids[i]})"

    def _flag(self, stale: np.ndarray, outside: np.ndarray) -> None:
        for k in np.flatnonzero(stale & ~self._stale):
            age = self._ages[k]
            shown = "never seen" if not math.isfinite(age) else f"{age * 1000:.0f} ms old"
            self._report(f"{self._label(k)}: pose {shown}; stopped until poses come back")
        for k in np.flatnonzero(~stale & self._stale):
            self._report(f"{self._label(k)}: poses back; moving again")
        for k in np.flatnonzero(outside & ~self._outside):
            x, y = self._last[k, :2]
            self._report(f"{self._label(k)}: at ({x:.2f}, {y:.2f}) m, outside the arena; stopped")
        for k in np.flatnonzero(~outside & self._outside):
            self._report(f"{self._label(k)}: back inside the arena")
        if stale.all() and not self._stale.all():
            self._report("no robot has a fresh pose (NatNet stream lost?): every robot stopped")
        self._stale, self._outside = stale.copy(), outside.copy()

    def _check_link(self, now: float) -> None:
        up = all(h.up for h in self.link.health)
        if up:
            self._down_since = None
            return
        if self._down_since is None:
            self._down_since = now
        elif now - self._down_since > self.link_down_limit_s:
            err = self.link.totals().last_error
            raise LinkFault(f"the radio link has been down for {self.link_down_limit_s:.0f} s ({err}); "
                            "check the serial adapter and rerun")

    @property
    def flags(self) -> dict:
        return {"stale": self._stale.copy(), "outside": self._outside.copy(), "ages_s": self._ages.copy()}

    def latency_ms(self) -> dict:
        lat = np.asarray(self.latencies_s) * 1000.0
        if lat.size == 0:
            return {"n": 0, "median": None, "p95": None, "max": None}
        return {"n": int(lat.size), "median": float(np.median(lat)), "p95": float(np.percentile(lat, 95)),
                "max": float(lat.max())}

    def health(self) -> dict:
        """Loop, NatNet and link counters (plain values)."""
        elapsed = max(self.time_s, 1e-9)
        st = getattr(self.client, "stats", None)
        natnet = {}
        if st is not None:
            natnet = {"frames": st.frames, "frame_rate_hz": st.frames / elapsed, "missed_frames": st.missed_frames,
                      "out_of_order": st.out_of_order, "bad_packets": st.bad_packets,
                      "untracked_bodies": st.untracked_bodies}
        tot = self.link.totals()
        link = {"commands_sent": tot.commands_sent, "bytes_sent": tot.bytes_sent, "write_errors": tot.write_errors,
                "reconnects": tot.reconnects, "reconnect_failures": tot.reconnect_failures,
                "tx_status_failures": tot.tx_status_failures, "tx_status_missing": tot.tx_status_missing,
                "bad_commands": tot.bad_commands, "up": tot.up, "last_error": tot.last_error}
        loop = {"ticks": self.ticks, "command_rate_hz": self.ticks / elapsed, "late_ticks": self.late_ticks,
                "skipped_ticks": self.skipped_ticks, "stale_stops": self.stale_stops.tolist(),
                "outside_stops": self.outside_stops.tolist(), "all_stale_ticks": self.all_stale_ticks,
                "watchdog_stops": self.watchdog_stops,
                "stop_age_s": self.stop_age_s}
        return {"natnet": natnet, "link": link, "loop": loop, "latency_ms": self.latency_ms()}


def health_lines(health: dict) -> list[str]:
    """The link-health lines printed during and after a run."""
    n, lk, lp, lat = health["natnet"], health["link"], health["loop"], health["latency_ms"]
    lines = []
    if n:
        lines.append(f"natnet: {n['frames']} frames, {n['frame_rate_hz']:.1f} Hz, {n['missed_frames']} missed, "
                     f"{n['out_of_order']} out of order, {n['bad_packets']} bad packets")
    lines.append(f"loop: {lp['ticks']} ticks, {lp['command_rate_hz']:.1f} Hz, {lp['late_ticks']} late, "
                 f"{lp['skipped_ticks']} skipped, stale-pose stops {sum(lp['stale_stops'])}, "
                 f"outside-arena stops {sum(lp['outside_stops'])}")
    lines.append(f"serial: {lk['commands_sent']} commands, {lk['write_errors']} write errors, "
                 f"{lk['reconnects']} reconnects ({lk['reconnect_failures']} failed), "
                 f"{lk['tx_status_failures']} delivery failures, {lk['tx_status_missing']} statuses missing"
                 + ("" if lk["up"] else f", DOWN: {lk['last_error']}"))
    if lat["n"]:
        lines.append(f"latency pose -> wheel command: median {lat['median']:.1f} ms, p95 {lat['p95']:.1f} ms, "
                     f"max {lat['max']:.1f} ms")
    return lines


# ---------------------------------------------------------------------------- dry run

class DryRunLink:
    """Stands in for a radio link: prints the bytes each robot would get, opens nothing."""

    def __init__(self, labels: Sequence[str], calibrations: Sequence[m3pi.MotorCalibration],
                 out: TextIO | None = None, clock: Callable[[], float] = time.monotonic):
        self.labels, self.calibrations = list(labels), list(calibrations)
        self.health = [LinkHealth() for _ in self.calibrations]
        self.out = out or sys.stdout
        self._clock, self._t0 = clock, clock()
        self.messages: list[str] = []

    @property
    def n_robots(self) -> int:
        return len(self.calibrations)

    def _bytes(self, robot: int, wheels) -> bytes:
        try:
            return m3pi.wheel_commands(wheels, self.calibrations[robot])
        except ValueError:
            self.health[robot].bad_commands += 1
            return m3pi.stop_command(self.calibrations[robot])

    def _print(self, what: str, data: list[bytes]) -> None:
        for h, d in zip(self.health, data):
            h.commands_sent += 1
            h.bytes_sent += len(d)
        parts = "  ".join(f"{label}: {d.hex(' ').upper()}" for label, d in zip(self.labels, data))
        print(f"dry-run {what} t={self._clock() - self._t0:8.3f}s  {parts}", file=self.out, flush=True)

    def send_all(self, wheel_speeds) -> np.ndarray:
        w = np.asarray(wheel_speeds, dtype=float)
        self._print("send", [self._bytes(i, w[i]) for i in range(self.n_robots)])
        return np.ones(self.n_robots, bool)

    def send_wheels(self, robot_index: int, wheel_rad_s) -> bool:
        data = self._bytes(robot_index, wheel_rad_s)
        self.health[robot_index].commands_sent += 1
        self.health[robot_index].bytes_sent += len(data)
        print(f"dry-run send t={self._clock() - self._t0:8.3f}s  {self.labels[robot_index]}: "
              f"{data.hex(' ').upper()}", file=self.out, flush=True)
        return True

    def stop_all(self, repeat: int = 3) -> None:
        for _ in range(max(1, int(repeat))):
            self._print("stop", [m3pi.stop_command(c) for c in self.calibrations])

    def totals(self) -> LinkHealth:
        out = LinkHealth()
        for name in ("bytes_sent", "commands_sent", "bad_commands"):
            setattr(out, name, sum(getattr(h, name) for h in self.health))
        return out

    def close(self, stop: bool = True) -> None:
        pass


# ---------------------------------------------------------------------------- intent sources

_KEY_COMMANDS = {b"w": "forward", b"s": "backward", b"a": "left", b"d": "right",
                 b"\x1b[A": "forward", b"\x1b[B": "backward", b"\x1b[D": "left", b"\x1b[C": "right",
                 b"\x1bOA": "forward", b"\x1bOB": "backward", b"\x1bOD": "left", b"\x1bOC": "right"}
KEYBOARD_HELP = ("keys: arrows or w/a/s/d = forward/left/backward/right, space = toggle aggregate/disperse, "
                 "q = end the run")


class KeyboardUser:
    """Intents from the terminal: arrows / w a s d set the eye command, space toggles the
    thought, q ends the run. Reads stdin (or ``fd``) in cbreak mode without blocking;
    ``close()`` restores the terminal."""

    name = "keyboard"

    def __init__(self, fd: int | None = None, thought: str = "disperse") -> None:
        self.fd = sys.stdin.fileno() if fd is None else int(fd)
        if not os.isatty(self.fd):
            raise UsageError("intent kind 'keyboard' needs a terminal, but stdin is not one; run bsi-mj hardware "
                             "in an interactive terminal, or set intent.kind = \"scripted\" or \"replay\"")
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd, termios.TCSANOW)
        self.thought, self.command = thought, None
        self._buf = b""
        self.quit = False

    def feed(self, data: bytes) -> None:
        """Parse key bytes (public for tests)."""
        buf = self._buf + data
        while buf:
            if buf[:1] == b"\x1b":
                if len(buf) < 3:
                    if len(buf) == 2 and buf[1:2] not in (b"[", b"O"):
                        buf = buf[1:]  # a lone ESC: ignore it
                        continue
                    break  # wait for the rest of the sequence
                key, buf = buf[:3], buf[3:]
            else:
                key, buf = buf[:1].lower(), buf[1:]
            if key in _KEY_COMMANDS:
                self.command = _KEY_COMMANDS[key]
            elif key == b" ":
                self.thought = "aggregate" if self.thought == "disperse" else "disperse"
            elif key == b"q":
                self.quit = True
        self._buf = buf

    def _read(self) -> None:
        while True:
            ready, _, _ = select.select([self.fd], [], [], 0)
            if not ready:
                return
            try:
                data = os.read(self.fd, 64)
            except (BlockingIOError, InterruptedError):
                return
            if not data:
                return
            self.feed(data)

    def intent(self, time_s: float, poses: np.ndarray, progress: RouteProgress) -> Intent:
        self._read()
        if self.quit:
            raise KeyboardInterrupt  # run_loop ends the run as on Ctrl-C
        return Intent(time_s, self.thought, self.command)

    def close(self) -> None:
        try:
            termios.tcsetattr(self.fd, termios.TCSANOW, self._saved)
        except termios.error:
            pass


class ReplayUser:
    """The decoded thought and command of an earlier run's trial log, replayed by time
    (the value of the last logged tick at or before the asked time; the first tick's
    before it, the last tick's after the recording ends)."""

    name = "replay"

    def __init__(self, path: str | Path) -> None:
        from bsi_mj.trial_log import LOG_NAME, read_log

        path = Path(path)
        if path.is_dir():
            path = path / LOG_NAME
        log = read_log(path)  # LogError is a UsageError
        if not log.has("ticks"):
            raise UsageError(f"{path}: the replay log holds no control ticks; give the trial.h5 of a run")
        ticks = log.ticks
        self.path = path
        self.times = np.asarray(ticks["time_s"], dtype=float)
        thoughts, commands = list(log.codes["thoughts"]), list(log.codes["commands"])
        self.thoughts = [thoughts[c] if 0 <= c < len(thoughts) else "disperse"
                         for c in ticks["thought_decoded"].astype(int).tolist()]
        self.commands = [commands[c] if 0 <= c < len(commands) else None
                         for c in ticks["command_decoded"].astype(int).tolist()]

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    def intent(self, time_s: float, poses: np.ndarray, progress: RouteProgress) -> Intent:
        k = max(0, int(np.searchsorted(self.times, time_s, side="right")) - 1)
        return Intent(time_s, self.thoughts[k], self.commands[k])


def make_intent_source(intent_config, fd: int | None = None):
    """The intent source of a trial config's [intent] table."""
    if intent_config.kind == "scripted":
        return ScriptedUser()
    if intent_config.kind == "keyboard":
        return KeyboardUser(fd)
    if intent_config.kind == "replay":
        return ReplayUser(intent_config.replay_file)
    raise UsageError(f"unknown intent kind '{intent_config.kind}': choose scripted, keyboard or replay")


# ---------------------------------------------------------------------------- the run

class _HealthPrinter:
    """Tick observer: a link-health line every ``every_s`` of run time."""

    def __init__(self, plant: HardwarePlant, out: TextIO, every_s: float = HEALTH_EVERY_S) -> None:
        self.plant, self.out, self.every_s, self.next_s = plant, out, every_s, every_s

    def on_tick(self, t, leg, intent, command, poses) -> None:
        if t < self.next_s:
            return
        self.next_s += self.every_s
        h = self.plant.health()
        n, lk, lp = h["natnet"], h["link"], h["loop"]
        print(f"\nhealth t={t:.0f}s: natnet {n.get('frame_rate_hz', 0):.0f} Hz ({n.get('missed_frames', 0)} missed), "
              f"loop {lp['command_rate_hz']:.1f} Hz ({lp['late_ticks']} late), serial errors {lk['write_errors']}, "
              f"link {'up' if lk['up'] else 'DOWN'}", file=self.out, flush=True)


def _open_client(cfg):
    from hardware.natnet import NatNetClient

    n = cfg.natnet
    try:
        return NatNetClient(multicast_group=n.multicast_group, data_port=n.data_port, interface=n.local_interface,
                            unicast=n.unicast, version=n.version, up_axis=n.up_axis,
                            server_address=n.server_address)
    except OSError as exc:
        raise UsageError(f"{exc}; check [natnet] in {cfg.path.name}") from None


def _open_link(cfg, calibrations, on_message):
    from hardware.transports import LinkOpenError, SerialTransparentLink, XBeeApiLink

    lk = cfg.link
    try:
        if lk.kind == "xbee-api":
            return XBeeApiLink(lk.port, cfg.addresses64, calibrations, api_mode=lk.api_mode, baudrate=lk.baudrate,
                               on_message=on_message)
        return SerialTransparentLink(cfg.serial_ports, calibrations, baudrate=lk.baudrate, on_message=on_message)
    except LinkOpenError as exc:
        raise UsageError(f"{exc}; check [link] / serial_port in {cfg.path.name}") from None


def _wait_for_bodies(client, ids: Sequence[int], wait_s: float) -> np.ndarray:
    """Which rigid bodies appear within ``wait_s`` (bool per id); returns early when all do."""
    end = time.monotonic() + wait_s
    while True:
        poses, _ = client.latest_poses(ids)
        seen = np.all(np.isfinite(poses), axis=1)
        if seen.all() or time.monotonic() >= end:
            return seen
        time.sleep(0.01)


def _stop_everyone(link) -> None:
    """Stop commands to every robot, repeated; Ctrl-C and SIGTERM cannot cut it short (main thread)."""
    previous = {}
    if threading.current_thread() is threading.main_thread():
        previous = {s: signal.signal(s, signal.SIG_IGN) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        for k in range(STOP_REPEATS):
            try:
                link.stop_all(repeat=1)
            except Exception:  # noqa: BLE001 - keep trying the remaining repeats
                pass
            if k + 1 < STOP_REPEATS:
                time.sleep(STOP_REPEAT_GAP_S)
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt


def run_hardware(config_path: str | Path, out_dir: str | Path | None = None, dry_run: bool = False,
                 force: bool = False, progress: bool = True, max_time_s: float | None = None, *,
                 wait_for_poses_s: float = WAIT_FOR_POSES_S, out: TextIO | None = None,
                 err: TextIO | None = None, keyboard_fd: int | None = None) -> dict:
    """Run one hardware trial from a trial config; returns the summary (also in summary.json).

    ``out_dir``: the run folder (default: the config's ``log_dir``). ``max_time_s``:
    default the map's mission time. ``out``/``err``: where dry-run commands and
    messages/health go (stdout/stderr)."""
    from bsi_mj.loop import TickRecorder, controller_meta, mission_summary, run_loop
    from bsi_mj.maps import load_map
    from bsi_mj.progress import ProgressBar
    from bsi_mj.report import draw_report
    from bsi_mj.mission import build_controller
    from bsi_mj.runner import prepare_output_dir
    from bsi_mj.scene import ROBOT_MODEL
    from bsi_mj.trial_log import LOG_NAME, TrialLogWriter, json_default, read_log, standard_streams
    from controllers.robot_spec import read_robot_geometry
    from hardware.config import ConfigError, load_trial_config

    out = out or sys.stdout
    err = err or sys.stderr
    try:
        cfg = load_trial_config(config_path)
    except ConfigError as exc:
        raise UsageError(str(exc)) from None
    if out_dir is None:
        if cfg.log_dir is None:
            raise UsageError(f"{cfg.path.name} sets no log_dir; give --out DIR or add log_dir to the config")
        out_dir = cfg.log_dir
    map_spec = load_map(cfg.map)
    if cfg.gain_preset is not None:
        map_spec = replace(map_spec, gain_preset=cfg.gain_preset)
    max_time = map_spec.max_time_s if max_time_s is None else float(max_time_s)
    if not (math.isfinite(max_time) and max_time > 0):
        raise UsageError(f"--max-time must be a positive number (got {max_time_s})")
    try:
        geometry = read_robot_geometry(ROBOT_MODEL)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    calibrations = cfg.calibrations(geometry.max_wheel_rad_s)
    period = 1.0 / cfg.control_rate_hz
    controller = build_controller(map_spec, geometry, True, cfg.control_rate_hz)
    run_dir = prepare_output_dir(Path(out_dir), force)
    names = [r.name for r in cfg.robots]

    def message(text: str) -> None:
        print(f"\nbsi-mj hardware: {text}", file=err, flush=True)

    user = make_intent_source(cfg.intent, keyboard_fd)
    client = link = log = None
    previous_term = None
    if threading.current_thread() is threading.main_thread():
        previous_term = signal.signal(signal.SIGTERM, _raise_interrupt)  # SIGTERM ends it like Ctrl-C
    outcome = plant = None
    try:
        if dry_run:
            labels = [f"{r.name}[{r.xbee_address_hex or r.serial_port}]" for r in cfg.robots]
            link = DryRunLink(labels, calibrations, out)
        else:
            link = _open_link(cfg, calibrations, message)
        _stop_everyone(link)  # whatever a previous session left them doing
        client = _open_client(cfg)
        seen = _wait_for_bodies(client, cfg.rigid_body_ids, wait_for_poses_s)
        if not seen.any():
            streamed = client.seen_ids()
            if client.stats.frames == 0:
                raise UsageError(f"no NatNet frames on {cfg.natnet.local_interface}:{cfg.natnet.data_port} "
                                 f"({cfg.natnet.mode}) within {wait_for_poses_s:.0f} s; check Motive's streaming "
                                 f"settings and [natnet] in {cfg.path.name}")
            raise UsageError(f"none of the configured rigid bodies ({', '.join(map(str, cfg.rigid_body_ids))}) is in "
                             f"the NatNet stream (it has {', '.join(map(str, streamed)) or 'none'}); fix "
                             f"rigid_body_id in {cfg.path.name}")
        excluded = [i for i in range(cfg.n_robots) if not seen[i]]
        for i in excluded:
            message(f"robot {names[i]}: rigid body {cfg.robots[i].rigid_body_id} is not in the NatNet stream "
                    f"(it has {', '.join(map(str, client.seen_ids()))}); it is stopped and left out of this run")
        active = [i for i in range(cfg.n_robots) if seen[i]]
        plant = HardwarePlant(client, link, cfg.rigid_body_ids, bounds_m=map_spec.bounds_m, period_s=period,
                              stale_pose_s=cfg.stale_pose_s, limits_rad_s=wheel_limits_rad_s(calibrations),
                              active=active, names=names, on_message=message)
        meta = {
            "map": cfg.map, "robots": plant.n_robots, "plant": PLANT_NAME, "user": user.name, "seed": 0,
            "safety": True, "control_rate_hz": cfg.control_rate_hz, "physics_timestep_s": None,
            **controller_meta(controller, geometry),
            "hardware": {"config": str(cfg.path), "dry_run": bool(dry_run), "link": cfg.link.kind,
                         "natnet": {"mode": cfg.natnet.mode, "data_port": cfg.natnet.data_port,
                                    "version": ".".join(map(str, cfg.natnet.version))},
                         "robot_names": [names[i] for i in active],
                         "rigid_body_ids": [cfg.robots[i].rigid_body_id for i in active],
                         "excluded_robots": [names[i] for i in excluded],
                         "stale_pose_s": cfg.stale_pose_s, "stop_age_s": plant.stop_age_s},
        }
        log = TrialLogWriter(run_dir / LOG_NAME, meta, standard_streams(plant.n_robots))
        recorder = TickRecorder(log)
        route = RouteProgress(map_spec)
        bar = ProgressBar(f"hardware {map_spec.name} x{plant.n_robots}{' dry-run' if dry_run else ''}",
                          stream=err, enabled=progress)
        if isinstance(user, KeyboardUser):
            print(KEYBOARD_HELP, file=err, flush=True)
        observers = (_HealthPrinter(plant, err),) if progress else ()
        plant.start_clock()
        outcome = run_loop(plant, controller, user, route, recorder, period, max_time, observers, bar)
        _stop_everyone(link)
    except BaseException as exc:
        if link is not None:
            _stop_everyone(link)
        if log is not None:
            log.close(final={"ended": "error", "message": f"{type(exc).__name__}: {exc}"})
        raise
    finally:
        if link is not None:
            link.close(stop=False)  # stopped above, on every path
        if client is not None:
            client.close()
        if hasattr(user, "close"):
            user.close()
        if previous_term is not None:
            signal.signal(signal.SIGTERM, previous_term)

    ended = "link_fault" if outcome.ended == "unstable" else outcome.ended
    log.close(final={"ended": ended, "completion_time_s": outcome.completion_time_s, "message": outcome.message})
    health = plant.health()
    logged_run = read_log(run_dir / LOG_NAME)
    summary = {
        **mission_summary(outcome, ended, route, logged_run),
        "map": map_spec.name,
        "robots": plant.n_robots,
        "robots_configured": cfg.n_robots,
        "excluded_robots": [{"name": names[i], "rigid_body_id": cfg.robots[i].rigid_body_id} for i in excluded],
        "plant": PLANT_NAME,
        "user": user.name,
        "dry_run": bool(dry_run),
        "collisions": None,  # not sensed on real robots
        "control_rate_hz": cfg.control_rate_hz,
        "command_rate_hz": health["loop"]["command_rate_hz"],
        "latency_ms": health["latency_ms"],
        "health": health,
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, default=json_default) + "\n")
    figures = draw_report(logged_run, map_spec, run_dir)
    for line in health_lines(health):
        print(f"bsi-mj hardware: {line}", file=err, flush=True)
    done = {"goal": f"reached the goal in {outcome.completion_time_s or 0:.1f} s",
            "max_time": f"stopped at the time limit ({max_time:.0f} s) on leg {route.leg}/4",
            "unstable": f"stopped: {outcome.message}", "interrupted": outcome.message}[outcome.ended]
    print(f"bsi-mj hardware: {done}; every robot sent stop; summary in {run_dir / 'summary.json'}, "
          f"{len(figures)} figures", file=err, flush=True)
    return summary
