"""Digital twin of the lab: the MuJoCo scene behind the same wires as the real robots.

``bsi-mj twin --map lab --robots 3 --natnet-port P --serial-pty`` runs a
:class:`DigitalTwin`, which plays both halves of the lab's hardware:

* **Motive.** The robots' planar poses are streamed as NatNet frames of data
  (:func:`hardware.natnet.pack_frame`, rigid bodies from
  :func:`hardware.natnet.body_from_planar`, Y-up or Z-up) over UDP to
  ``natnet_host:natnet_port`` (127.0.0.1 by default: unicast to this machine; a multicast
  group address works too) at ``mocap_rate_hz`` (120 Hz). Frame numbers keep counting
  while the stream is cut (:meth:`DigitalTwin.pause_mocap`), as when a network cable is
  pulled; frame k is due at k / mocap_rate_hz s after start and stamped with that time (a
  slot the loop misses leaves a gap in the frame numbers, as a lost frame does); its poses
  are the physics state at that time to within one 2 ms step.
* **The radios and robots.** A pseudo-terminal in raw mode stands for the host XBee
  (``link="xbee-api"``, API mode 1 or 2): the host opens its path as its serial port and
  writes 0x10 Transmit Requests; each one's payload goes, after ``latency_s`` (and unless
  dropped with probability ``loss_rate``), to the robot with that 64-bit address, whose
  3pi "serial slave" program turns 0xC1/0xC2/0xC5/0xC6 + speed byte into motor commands,
  decoded with the robot's :class:`hardware.m3pi.MotorCalibration` back to wheel rad/s
  and written to that robot's velocity servos. Each request with a frame id gets a 0x8B
  Transmit Status (0x00 delivered, 0x21 network ACK failure when dropped, 0x24 address
  not found). With ``link="serial-transparent"`` there is one pty per robot and its bytes
  go straight to that robot's serial slave (a read that is dropped loses all its bytes).
  Bad frames and garbage bytes are counted and never acted on; the 3pi reads a byte with
  bit 7 set as a command, so a stray data byte is skipped and the next command is read.
  Signature (0x81) and battery (0xB1) requests are answered (0x90 Receive Packets in API
  mode), LCD commands are consumed.

Time: physics is paced by the wall clock, stepped (2 ms steps) up to the current wall time
in small slices between pty reads, command deliveries and mocap frames, so a command
takes effect at its delivery time to within a physics step.

Latency: ``DEFAULT_LATENCY_S`` = 15 ms from the host's write to the wheels is an
*unverified* figure for one XBee unicast hop with its MAC acknowledgement plus the
115200-baud serial at both ends (a few ms each); measure it on the real link and pass it.
"""
from __future__ import annotations

import heapq
import itertools
import math
import os
import random
import select
import signal
import socket
import sys
import termios
import threading
import time
import tty
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence, TextIO

import numpy as np

from bsi_mj.errors import UsageError
from hardware import m3pi, natnet, xbee

DEFAULT_ADDRESS_BASE = 0x0013A20040000001  # robot i: base + i (Digi's OUI 0013A200; made-up serials)
DEFAULT_LATENCY_S = 0.015  # unverified, see the module docstring
DEFAULT_MOCAP_RATE_HZ = 120.0
LINK_KINDS = ("xbee-api", "serial-transparent", "none")
SIGNATURE_REPLY = b"3pi1.1"
BATTERY_MILLIVOLTS = 5000
STATUS_DELIVERED = 0x00
STATUS_NO_ACK = 0x21  # network ACK failure: what a host sees when a packet is lost
STATUS_ADDRESS_NOT_FOUND = 0x24
_MAX_SLICE_S = 0.004  # longest wait between physics catch-ups
_RATE_WINDOW_S = 1.0


# ---------------------------------------------------------------------------- the 3pi

class SerialSlave:
    """The 3pi "serial slave" program's command reader for one robot (a byte stream).

    ``feed(bytes) -> (motor events, reply bytes)``; a motor event is (motor 1|2,
    forward: bool, speed byte 0..127). Counts ``motor_commands``, ``garbage_bytes``
    (data bytes where a command was due, and commands cut short by a new command byte)
    and ``unknown_commands``.
    """

    _MOTORS = {m3pi.MOTOR1_FORWARD: (1, True), m3pi.MOTOR1_BACKWARD: (1, False),
               m3pi.MOTOR2_FORWARD: (2, True), m3pi.MOTOR2_BACKWARD: (2, False)}

    def __init__(self) -> None:
        self._pending: int | None = None  # command byte waiting for its data byte
        self._print_left: int | None = None  # 0xB8: None = waiting for the length byte
        self._printing = False
        self.motor_commands = 0
        self.garbage_bytes = 0
        self.unknown_commands = 0
        self.lcd = ""

    def feed(self, data: bytes) -> tuple[list[tuple[int, bool, int]], bytes]:
        events: list[tuple[int, bool, int]] = []
        replies = bytearray()
        for b in bytes(data):
            if self._printing:
                if b & 0x80:  # a command byte cuts the print short
                    self._printing = False
                    self.garbage_bytes += 1
                elif self._print_left is None:
                    self._print_left = b
                    self.lcd = ""
                    self._printing = b > 0
                    continue
                else:
                    self.lcd += chr(b)
                    self._print_left -= 1
                    self._printing = self._print_left > 0
                    continue
            if self._pending is not None:
                if not b & 0x80:
                    motor, forward = self._MOTORS[self._pending]
                    events.append((motor, forward, b))
                    self.motor_commands += 1
                    self._pending = None
                    continue
                self.garbage_bytes += 1  # the speed byte never came; read b as a command
                self._pending = None
            if not b & 0x80:
                self.garbage_bytes += 1
            elif b in self._MOTORS:
                self._pending = b
            elif b == m3pi.SIGNATURE:
                replies += SIGNATURE_REPLY
            elif b == m3pi.BATTERY_MILLIVOLTS:
                replies += BATTERY_MILLIVOLTS.to_bytes(2, "little")
            elif b == m3pi.CLEAR_LCD:
                self.lcd = ""
            elif b == m3pi.PRINT:
                self._printing, self._print_left = True, None
            else:
                self.unknown_commands += 1
        return events, bytes(replies)


def wheel_from_motor_byte(speed_byte: int, forward_command: bool, forward_is_forward: bool,
                          calibration: m3pi.MotorCalibration) -> float:
    """The wheel speed (rad/s, + = robot forward) a motor command asks for: the inverse of
    :func:`hardware.m3pi.speed_byte` (gain and full-PWM speed of the calibration)."""
    c = calibration
    if c.gain <= 0 or speed_byte <= 0:
        return 0.0
    magnitude = min(speed_byte, m3pi.FULL_SPEED_BYTE) * c.max_wheel_rad_s / (m3pi.FULL_SPEED_BYTE * c.gain)
    magnitude = min(magnitude, c.max_wheel_rad_s)
    return magnitude if forward_command == forward_is_forward else -magnitude


@dataclass
class _Robot:
    index: int
    address64: int
    address16: int
    rigid_body_id: int
    calibration: m3pi.MotorCalibration
    slave: SerialSlave = field(default_factory=SerialSlave)
    motors: dict = field(default_factory=lambda: {1: (True, 0), 2: (True, 0)})

    def wheels(self) -> tuple[float, float]:
        c = self.calibration
        right_motor = 3 - c.left_motor
        lf, lb = self.motors[c.left_motor]
        rf, rb = self.motors[right_motor]
        return (wheel_from_motor_byte(lb, lf, c.left_forward, c),
                wheel_from_motor_byte(rb, rf, c.right_forward, c))


# ---------------------------------------------------------------------------- ptys

class _Pty:
    """A raw pseudo-terminal; the twin keeps the slave open so the host may come and go."""

    def __init__(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave, termios.TCSANOW)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.dropped_bytes = 0

    def read(self) -> bytes:
        try:
            return os.read(self.master, 4096)
        except (BlockingIOError, InterruptedError):
            return b""
        except OSError:  # EIO: nobody on the slave side (cannot happen while we hold it)
            return b""

    def write(self, data: bytes) -> int:
        """Write what fits; returns the bytes dropped (a host that never reads fills the buffer)."""
        try:
            n = os.write(self.master, data)
        except (BlockingIOError, InterruptedError, OSError):
            n = 0
        self.dropped_bytes += len(data) - n
        return len(data) - n

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass


# ---------------------------------------------------------------------------- stats

@dataclass
class TwinStats:
    """What the twin saw and did (all counts since it was made)."""

    n_robots: int
    frames_sent: int = 0  # NatNet datagrams sent
    frames_paused: int = 0  # frames not sent while the stream was cut
    late_frames: int = 0  # frame slots the loop missed (it resynchronised)
    send_errors: int = 0
    requests: int = 0  # Transmit Requests (API) or reads (transparent) received
    commands_received: list[int] = field(default_factory=list)  # payloads delivered, per robot
    motor_commands: list[int] = field(default_factory=list)  # 0xC1..0xC6 commands acted on, per robot
    dropped: list[int] = field(default_factory=list)  # payloads lost (loss_rate), per robot
    bad_frames: int = 0  # XBee frames with a bad checksum, length or escape
    garbage_bytes: int = 0  # bytes outside frames, and bytes the 3pi could not read
    unknown_destinations: int = 0
    unsupported_frames: int = 0  # API frames other than Transmit Requests
    statuses_sent: int = 0
    status_failures: int = 0
    output_dropped_bytes: int = 0  # statuses/replies the host never read (its pty buffer was full)
    max_physics_lag_s: float = 0.0

    def __post_init__(self) -> None:
        for name in ("commands_received", "motor_commands", "dropped"):
            if not getattr(self, name):
                setattr(self, name, [0] * self.n_robots)


# ---------------------------------------------------------------------------- the twin

def _free_udp_port(host: str) -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        bind_host = host
        try:
            if socket.inet_aton(host)[0] & 0xF0 == 0xE0:  # multicast: pick on all interfaces
                bind_host = ""
        except OSError:
            bind_host = ""
        s.bind((bind_host, 0))
        return s.getsockname()[1]
    finally:
        s.close()


class DigitalTwin:
    """The lab as a MuJoCo scene behind NatNet over UDP and XBee/serial over ptys.

    See the module docstring. ``start()`` runs it on a background thread, ``stop()``
    ends it (also as a context manager); ``run_forever()`` is the CLI's foreground loop.
    """

    def __init__(self, map_name: str = "lab", robots: int = 3, seed: int = 0, *,
                 natnet_port: int = natnet.DEFAULT_DATA_PORT, natnet_host: str = "127.0.0.1",
                 natnet_version: Sequence[int] | str = natnet.DEFAULT_VERSION, up_axis: str = "y",
                 mocap_rate_hz: float = DEFAULT_MOCAP_RATE_HZ, link: str = "xbee-api", api_mode: int = 2,
                 latency_s: float = DEFAULT_LATENCY_S, loss_rate: float = 0.0,
                 addresses64: Sequence[int | str] | None = None, rigid_body_ids: Sequence[int] | None = None,
                 calibrations: Sequence[m3pi.MotorCalibration] | None = None, timestep_s: float = 0.002):
        from bsi_mj.plants import WheeledPlant
        from bsi_mj.scene import build_scene

        if link not in LINK_KINDS:
            raise UsageError(f"unknown twin link '{link}': choose one of {', '.join(LINK_KINDS)}")
        if api_mode not in (1, 2):
            raise UsageError(f"--api-mode must be 1 or 2 (got {api_mode})")
        if not (math.isfinite(latency_s) and 0.0 <= latency_s <= 5.0):
            raise UsageError(f"--latency must be from 0 to 5 s (got {latency_s})")
        if not (math.isfinite(loss_rate) and 0.0 <= loss_rate <= 1.0):
            raise UsageError(f"--loss-rate must be from 0 to 1 (got {loss_rate})")
        if not (math.isfinite(mocap_rate_hz) and 1.0 <= mocap_rate_hz <= 1000.0):
            raise UsageError(f"--mocap-rate must be from 1 to 1000 Hz (got {mocap_rate_hz})")
        if up_axis.lower() not in ("y", "z"):
            raise UsageError(f"--up-axis must be y or z (got {up_axis!r})")
        if not 0 <= int(natnet_port) <= 65535:
            raise UsageError(f"--natnet-port must be from 0 to 65535 (got {natnet_port})")
        if isinstance(natnet_version, str):
            try:
                natnet_version = tuple(int(p) for p in natnet_version.split("."))[:2]
            except ValueError:
                raise UsageError(f"--natnet-version must be major.minor such as 4.1 "
                                 f"(got {natnet_version!r})") from None
        try:
            natnet.pack_frame(0, [], natnet_version)
        except ValueError as exc:
            raise UsageError(f"--natnet-version: {exc}") from None
        self.natnet_version = (int(natnet_version[0]), int(natnet_version[1]))
        self.up_axis = up_axis.lower()
        self.link = link
        self.api_mode = int(api_mode)
        self.latency_s = float(latency_s)
        self.loss_rate = float(loss_rate)
        self.mocap_rate_hz = float(mocap_rate_hz)
        self.natnet_host = natnet_host

        self.scene = build_scene(map_name, robots, seed)
        self.plant = WheeledPlant(self.scene, timestep_s)
        self.n_robots = n = self.scene.n_robots
        self._max_wheel = float(self.scene.robot.max_wheel_rad_s)
        addresses = [DEFAULT_ADDRESS_BASE + i for i in range(n)] if addresses64 is None else \
            [int(a, 16) if isinstance(a, str) else int(a) for a in addresses64]
        ids = list(range(1, n + 1)) if rigid_body_ids is None else [int(i) for i in rigid_body_ids]
        cals = [m3pi.MotorCalibration(max_wheel_rad_s=self._max_wheel) for _ in range(n)] \
            if calibrations is None else list(calibrations)
        for what, values in (("XBee addresses", addresses), ("rigid-body ids", ids), ("calibrations", cals)):
            if len(values) != n:
                raise UsageError(f"the twin has {n} robots but {len(values)} {what}; give one per robot")
        if len(set(addresses)) != n or len(set(ids)) != n:
            raise UsageError("the twin's XBee addresses and rigid-body ids must each be distinct")
        self._robots = [_Robot(i, addresses[i], 0x0001 + i, ids[i], cals[i]) for i in range(n)]
        self._by_address = {r.address64: r for r in self._robots}

        self.stats = TwinStats(n)
        self._rng = random.Random(seed)
        self._lock = threading.RLock()
        self._events: list = []  # heap of (due_s, seq, kind, args)
        self._seq = itertools.count()
        self._sim_target_s = 0.0
        self._arrivals = [deque() for _ in range(n)]
        self._frame_times: deque = deque()
        self._frame_number = 0
        self._paused = False
        self._stop_event = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0: float | None = None
        self.error: BaseException | None = None
        self.last_command_s = [math.nan] * n  # monotonic time a motor command last reached each robot

        self._ptys: list[_Pty] = []
        self._reader = xbee.FrameReader(escaped=self.api_mode == 2)
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            if link == "xbee-api":
                self._ptys.append(_Pty())
            elif link == "serial-transparent":
                self._ptys.extend(_Pty() for _ in range(n))
            self.natnet_port = int(natnet_port) or _free_udp_port(natnet_host)
            self._dest = (natnet_host, self.natnet_port)
            self._sock.setblocking(False)
        except OSError as exc:
            self._close_io()
            raise UsageError(f"the twin cannot open its pty or socket: {exc}") from exc

    # -- what tests and the CLI read
    @property
    def pty_paths(self) -> list[str]:
        return [p.path for p in self._ptys]

    @property
    def addresses64(self) -> list[int]:
        return [r.address64 for r in self._robots]

    @property
    def rigid_body_ids(self) -> list[int]:
        return [r.rigid_body_id for r in self._robots]

    @property
    def calibrations(self) -> list[m3pi.MotorCalibration]:
        return [r.calibration for r in self._robots]

    @property
    def time_s(self) -> float:
        with self._lock:
            return self.plant.time_s

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def poses(self) -> np.ndarray:
        """(M, 3) x, y, yaw of every robot in the twin's world now."""
        with self._lock:
            return self.plant.poses().copy()

    def wheel_speeds(self) -> np.ndarray:
        """(M, 2) left/right wheel targets (rad/s) the velocity servos receive now."""
        with self._lock:
            return np.array(self.plant.data.ctrl[self.plant.index.actuator_index], dtype=float)

    def command_rate_hz(self) -> list[float]:
        """Payloads delivered per second to each robot over the last second."""
        now = time.monotonic()
        with self._lock:
            return [sum(1 for t in q if now - t <= _RATE_WINDOW_S) / _RATE_WINDOW_S for q in self._arrivals]

    def snapshot(self) -> dict:
        """The counters and rates as plain values (for a log line or JSON)."""
        from dataclasses import asdict

        out = asdict(self.stats)
        out.update(time_s=self.time_s, command_rate_hz=self.command_rate_hz(), collisions=dict(self.plant.collisions),
                   mocap_rate_hz=self.mocap_rate_hz_measured(), mocap_paused=self._paused,
                   error=None if self.error is None else str(self.error))
        return out

    def mocap_rate_hz_measured(self) -> float:
        """NatNet frames sent per second over the last second."""
        now = time.monotonic()
        with self._lock:
            return sum(1 for t in self._frame_times if now - t <= _RATE_WINDOW_S) / _RATE_WINDOW_S

    # -- hooks
    def pause_mocap(self) -> None:
        """Cut the NatNet stream (frame numbers keep counting, as on a pulled cable)."""
        self._paused = True

    def resume_mocap(self) -> None:
        self._paused = False

    @property
    def mocap_paused(self) -> bool:
        return self._paused

    def set_loss_rate(self, loss_rate: float) -> None:
        if not 0.0 <= loss_rate <= 1.0:
            raise ValueError(f"loss_rate must be in [0, 1], got {loss_rate}")
        self.loss_rate = float(loss_rate)

    # -- running
    def start(self) -> "DigitalTwin":
        if self._thread is not None:
            return self
        self._t0 = time.monotonic()
        self._thread = threading.Thread(target=self._loop, name="digital-twin", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop_event.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close_io()

    def __enter__(self) -> "DigitalTwin":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    def _close_io(self) -> None:
        if getattr(self, "_io_closed", False):  # closing a reused fd number twice would hit another file
            return
        self._io_closed = True
        for p in self._ptys:
            p.close()
        try:
            self._sock.close()
        except OSError:
            pass

    def banner(self) -> list[str]:
        """The lines the CLI prints: the pty path(s) and the UDP port it serves."""
        lines = []
        if self.link == "xbee-api":
            addrs = ", ".join(f"{a:016X}" for a in self.addresses64)
            lines.append(f"twin: xbee-api pty {self._ptys[0].path} (API mode {self.api_mode}; "
                         f"robot addresses {addrs})")
        elif self.link == "serial-transparent":
            for r, p in zip(self._robots, self._ptys):
                lines.append(f"twin: serial-transparent pty {p.path} (robot {r.index}, rigid body {r.rigid_body_id})")
        v = ".".join(map(str, self.natnet_version))
        lines.append(f"twin: natnet udp {self.natnet_host}:{self.natnet_port} (NatNet {v}, "
                     f"{self.up_axis.upper()}-up, {self.mocap_rate_hz:g} Hz, rigid bodies "
                     f"{', '.join(map(str, self.rigid_body_ids))})")
        return lines

    def trial_config_text(self, log_dir: str | None = None) -> str:
        """A trial config (hardware/config.py) that drives this twin as the lab."""
        from hardware.config import trial_config_toml

        robots = []
        for r in self._robots:
            d = {"name": f"r{r.index + 1}", "rigid_body_id": r.rigid_body_id}
            if self.link == "serial-transparent":
                d["serial_port"] = self._ptys[r.index].path
            else:
                d["xbee_address"] = r.address64
            c = r.calibration
            d["calibration"] = {"gain": c.gain, "dead_band": c.dead_band, "left_motor": c.left_motor,
                                "left_forward": c.left_forward, "right_forward": c.right_forward,
                                "max_speed_byte": c.max_speed_byte}
            robots.append(d)
        link = {"kind": "serial-transparent"} if self.link == "serial-transparent" else \
            {"kind": "xbee-api", "port": self._ptys[0].path if self._ptys else "/dev/null",
             "api_mode": self.api_mode}
        return trial_config_toml(
            map_name=str(self.scene.map.path) if self.scene.map.name not in ("lab", "campus")
            else self.scene.map.name,
            robots=robots,
            natnet={"mode": "unicast", "server_address": "127.0.0.1", "local_interface": "127.0.0.1",
                    "data_port": self.natnet_port, "version": self.natnet_version, "up_axis": self.up_axis},
            link=link, log_dir=log_dir,
            comment="Written by the digital twin (bsi-mj twin): drives the twin as the lab.")

    def run_forever(self, duration_s: float | None = None, out: TextIO | None = None,
                    status_every_s: float = 0.0) -> None:
        """Print the banner, run until Ctrl-C or SIGTERM (or ``duration_s``), stop, print a summary.
        Raises UsageError if the physics loop died (``error``)."""
        out = out or sys.stdout
        for line in self.banner():
            print(line, file=out, flush=True)
        ending = threading.Event()
        previous = None
        if threading.current_thread() is threading.main_thread():  # SIGTERM ends it cleanly too
            previous = signal.signal(signal.SIGTERM, lambda *_: ending.set())
        self.start()
        end = math.inf if duration_s is None else time.monotonic() + float(duration_s)
        next_status = time.monotonic() + status_every_s if status_every_s > 0 else math.inf
        try:
            while self.running and time.monotonic() < end and not ending.is_set():
                time.sleep(min(0.1, max(0.0, end - time.monotonic())))
                if time.monotonic() >= next_status:
                    next_status += status_every_s
                    print(self.summary(), file=out, flush=True)
        except KeyboardInterrupt:  # Ctrl-C is how the twin is meant to end
            pass
        finally:
            if previous is not None:
                signal.signal(signal.SIGTERM, previous)
            self.stop()
            print(self.summary(), file=out, flush=True)
        if self.error is not None:
            raise UsageError(f"the twin stopped: {self.error}")

    def summary(self) -> str:
        s = self.stats
        return (f"twin: t={self.time_s:.1f} s, {s.frames_sent} NatNet frames, commands per robot "
                f"{s.commands_received}, dropped {s.dropped}, bad frames {s.bad_frames}, garbage bytes "
                f"{s.garbage_bytes}, statuses {s.statuses_sent} ({s.status_failures} failures)")

    # -- the loop
    def _now(self) -> float:
        return time.monotonic() - self._t0

    def _loop(self) -> None:
        period = 1.0 / self.mocap_rate_hz
        slot = 0  # frame k is due at k * period (wall time since start)
        next_frame = 0.0
        fds = [p.master for p in self._ptys]
        try:
            while not self._stop_event.is_set():
                now = self._now()
                for p in self._ptys:
                    data = p.read()
                    if data:
                        self._on_bytes(p, data, now)
                self._run_until(now)
                if now >= slot * period:
                    self._mocap_frame(slot, slot * period)
                    slot += 1
                    if slot * period < now:  # the loop fell behind: skip the slots it missed
                        missed = int((now - slot * period) / period) + 1
                        self.stats.late_frames += missed
                        slot += missed
                next_frame = slot * period
                now = self._now()
                wake = min(next_frame, self._events[0][0] if self._events else math.inf, now + _MAX_SLICE_S)
                timeout = max(0.0, wake - now)
                if fds:
                    try:
                        select.select(fds, [], [], timeout)
                    except (OSError, ValueError):
                        time.sleep(timeout)
                else:
                    time.sleep(timeout)
        except BaseException as exc:  # noqa: BLE001 - recorded for the owner, the thread must end
            self.error = exc

    def _advance_to(self, t: float) -> None:
        if t > self._sim_target_s:
            self.plant.advance(t - self._sim_target_s)
            self._sim_target_s = t

    def _run_until(self, now: float) -> None:
        with self._lock:
            while self._events and self._events[0][0] <= now:
                due, _, kind, args = heapq.heappop(self._events)
                self._advance_to(due)
                if kind == "deliver":
                    self._deliver(*args)
                elif kind == "write":
                    self.stats.output_dropped_bytes += args[0].write(args[1])
            self._advance_to(now)
            drain = getattr(self.plant, "drain_collisions", None)
            if drain is not None:  # nobody logs them here; keep the plant's list from growing
                drain()
            self.stats.max_physics_lag_s = max(self.stats.max_physics_lag_s, self._now() - self.plant.time_s)

    def _schedule(self, due: float, kind: str, *args) -> None:
        heapq.heappush(self._events, (due, next(self._seq), kind, args))

    def _mocap_frame(self, slot: int, slot_time_s: float) -> None:
        """Frame number slot + 1 (missed slots leave gaps, as lost frames do), stamped with
        its capture time: the slot's wall time since start, in seconds."""
        self._frame_number = slot + 1
        if self._paused:
            self.stats.frames_paused += 1
            return
        with self._lock:
            poses = self.plant.poses()
            z = self.plant.data.qpos[self.plant.index.qpos_index[:, 2]]
        bodies = [natnet.body_from_planar(r.rigid_body_id, float(x), float(y), float(yaw), self.up_axis,
                                          height_m=float(h))
                  for r, (x, y, yaw), h in zip(self._robots, poses, z)]
        packet = natnet.pack_frame(self._frame_number, bodies, self.natnet_version, timestamp_s=slot_time_s)
        try:
            self._sock.sendto(packet, self._dest)
        except OSError:
            self.stats.send_errors += 1
            return
        self.stats.frames_sent += 1
        now = time.monotonic()
        self._frame_times.append(now)
        while self._frame_times and now - self._frame_times[0] > _RATE_WINDOW_S:
            self._frame_times.popleft()

    # -- bytes in
    def _on_bytes(self, pty: _Pty, data: bytes, now: float) -> None:
        if self.link == "serial-transparent":
            robot = self._robots[self._ptys.index(pty)]
            self.stats.requests += 1
            if self._rng.random() < self.loss_rate:
                self.stats.dropped[robot.index] += 1
                return
            self._schedule(now + self.latency_s, "deliver", robot, data, pty)
            return
        reader = self._reader
        bad, garbage = reader.bad_frames, reader.garbage_bytes
        frames = reader.feed(data)
        self.stats.bad_frames += reader.bad_frames - bad
        self.stats.garbage_bytes += reader.garbage_bytes - garbage
        for fd in frames:
            self._on_api_frame(pty, fd, now)

    def _on_api_frame(self, pty: _Pty, fd: bytes, now: float) -> None:
        if fd[0] != xbee.TRANSMIT_REQUEST or len(fd) < 14:
            self.stats.unsupported_frames += 1
            return
        self.stats.requests += 1
        frame_id = fd[1]
        dest64 = int.from_bytes(fd[2:10], "big")
        payload = fd[14:]
        if dest64 == xbee.BROADCAST64:
            targets = list(self._robots)
        else:
            robot = self._by_address.get(dest64)
            targets = [robot] if robot is not None else []
        status, address16 = STATUS_DELIVERED, xbee.UNKNOWN16
        if not targets:
            self.stats.unknown_destinations += 1
            status = STATUS_ADDRESS_NOT_FOUND
        for robot in targets:
            address16 = robot.address16 if dest64 != xbee.BROADCAST64 else xbee.UNKNOWN16
            if self._rng.random() < self.loss_rate:
                self.stats.dropped[robot.index] += 1
                if dest64 != xbee.BROADCAST64:  # broadcasts are not acknowledged
                    status = STATUS_NO_ACK
                continue
            self._schedule(now + self.latency_s, "deliver", robot, payload, pty)
        if frame_id:
            retries = 2 if status == STATUS_NO_ACK else 0
            st = bytes([xbee.TRANSMIT_STATUS, frame_id]) + address16.to_bytes(2, "big") + \
                bytes([retries, status, 0x00])
            self._schedule(now + self.latency_s, "write", pty, xbee.frame(st, self.api_mode == 2))
            self.stats.statuses_sent += 1
            self.stats.status_failures += status != STATUS_DELIVERED

    def _deliver(self, robot: _Robot, payload: bytes, pty: _Pty) -> None:
        """A payload reaches the robot's 3pi (physics is at the delivery time)."""
        garbage = robot.slave.garbage_bytes
        events, replies = robot.slave.feed(payload)
        self.stats.garbage_bytes += robot.slave.garbage_bytes - garbage
        self.stats.commands_received[robot.index] += 1
        t = time.monotonic()
        q = self._arrivals[robot.index]
        q.append(t)
        while q and t - q[0] > _RATE_WINDOW_S:
            q.popleft()
        if events:
            for motor, forward, speed in events:
                robot.motors[motor] = (forward, speed)
            self.stats.motor_commands[robot.index] += len(events)
            wheels = np.clip(robot.wheels(), -self._max_wheel, self._max_wheel)
            self.plant.data.ctrl[self.plant.index.actuator_index[robot.index]] = wheels
            self.last_command_s[robot.index] = t
        if replies:
            if self.link == "xbee-api":
                rx = bytes([xbee.RECEIVE_PACKET]) + robot.address64.to_bytes(8, "big") + \
                    robot.address16.to_bytes(2, "big") + bytes([0x01]) + replies
                replies = xbee.frame(rx, self.api_mode == 2)
            self._schedule(self._now() + self.latency_s, "write", pty, replies)


# ---------------------------------------------------------------------------- the CLI

def twin_command(map_name: str = "lab", robots: int = 3, seed: int = 0, natnet_port: int = 1511,
                 natnet_host: str = "127.0.0.1", natnet_version: str = "4.1", up_axis: str = "y",
                 mocap_rate_hz: float = DEFAULT_MOCAP_RATE_HZ, serial_pty: bool = True,
                 link: str = "xbee-api", api_mode: int = 2, latency_s: float = DEFAULT_LATENCY_S,
                 loss_rate: float = 0.0, duration_s: float | None = None,
                 write_config: str | Path | None = None, status_every_s: float = 0.0,
                 out: TextIO | None = None) -> int:
    """``bsi-mj twin``: run the twin in the foreground until Ctrl-C; returns the exit code.

    ``serial_pty=False`` serves NatNet only (no radio: the robots never move).
    ``write_config``: also write a trial .toml that drives this twin (``bsi-mj hardware
    --config`` that file)."""
    twin = DigitalTwin(map_name, robots, seed, natnet_port=natnet_port, natnet_host=natnet_host,
                       natnet_version=natnet_version, up_axis=up_axis, mocap_rate_hz=mocap_rate_hz,
                       link=link if serial_pty else "none", api_mode=api_mode, latency_s=latency_s,
                       loss_rate=loss_rate)
    if write_config is not None:
        path = Path(write_config)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(twin.trial_config_text())
        except OSError as exc:
            twin.stop()
            raise UsageError(f"cannot write {path}: {exc.strerror}; choose a writable path") from exc
        print(f"twin: trial config {path}", file=out or sys.stdout, flush=True)
    twin.run_forever(duration_s=duration_s, out=out, status_every_s=status_every_s)
    return 0
