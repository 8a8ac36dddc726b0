"""The digital twin (bsi_mj/twin.py) over real UDP sockets on 127.0.0.1 and real ptys."""
from __future__ import annotations

import io
import os
import socket
import time

import bsi_mj  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import numpy as np
import pytest

from bsi_mj.errors import UsageError
from bsi_mj.twin import DigitalTwin, SerialSlave, twin_command, wheel_from_motor_byte
from hardware import m3pi, natnet, xbee
from hardware.config import load_trial_config
from hardware.natnet import NatNetClient
from hardware.transports import SerialTransparentLink, XBeeApiLink
from waiting import wait_for




def _quantum(twin: DigitalTwin, robot: int = 0) -> float:
    return twin.calibrations[robot].max_wheel_rad_s / m3pi.FULL_SPEED_BYTE


def _client(twin: DigitalTwin, **kw) -> NatNetClient:
    return NatNetClient(data_port=twin.natnet_port, interface="127.0.0.1", unicast=True, **kw)


@pytest.fixture
def twin():
    with DigitalTwin("lab", 3, natnet_port=0, latency_s=0.015) as t:
        yield t


# ---------------------------------------------------------------------------- 3pi parser

def test_serial_slave_reads_commands_and_skips_garbage():
    s = SerialSlave()
    events, replies = s.feed(bytes([0xC1, 40, 0xC6, 127]))
    assert events == [(1, True, 40), (2, False, 127)] and replies == b""
    events, _ = s.feed(bytes([0x05, 0xC1, 0xC5, 10, 0x99]))  # data where a command is due; cut short
    assert events == [(2, True, 10)] and s.garbage_bytes == 2 and s.unknown_commands == 1
    events, replies = s.feed(bytes([0xC2]))  # split across reads
    events2, _ = s.feed(bytes([7]))
    assert events == [] and events2 == [(1, False, 7)]
    _, replies = s.feed(m3pi.signature_request() + m3pi.battery_request() + m3pi.lcd_print("hi") + m3pi.clear_lcd())
    assert replies[:6] == b"3pi1.1" and m3pi.parse_battery_millivolts(replies[6:]) == 5000
    events, _ = s.feed(m3pi.lcd_print("\x41\x42") + bytes([0xC5, 3]))  # LCD text is not read as commands
    assert events == [(2, True, 3)]


@pytest.mark.parametrize("cal", [
    m3pi.MotorCalibration(max_wheel_rad_s=73.3),
    m3pi.MotorCalibration(max_wheel_rad_s=50.0, gain=1.2, left_motor=2, left_forward=False),
    m3pi.MotorCalibration(max_wheel_rad_s=60.0, gain=0.8, right_forward=False, dead_band=3),
])
def test_decode_inverts_wheel_commands(cal):
    rng = np.random.default_rng(1)
    for w in rng.uniform(-40, 40, size=(50, 2)):
        s = SerialSlave()
        events, _ = s.feed(m3pi.wheel_commands(w, cal))
        motors = {m: (f, b) for m, f, b in events}
        left = wheel_from_motor_byte(motors[cal.left_motor][1], motors[cal.left_motor][0], cal.left_forward, cal)
        right = wheel_from_motor_byte(motors[3 - cal.left_motor][1], motors[3 - cal.left_motor][0],
                                      cal.right_forward, cal)
        step = cal.max_wheel_rad_s / (127 * cal.gain)
        tol = step * max(0.5, cal.dead_band) + 1e-9
        expect = np.clip(w, -cal.max_wheel_rad_s / cal.gain, cal.max_wheel_rad_s / cal.gain)
        assert abs(left - expect[0]) <= tol and abs(right - expect[1]) <= tol


# ---------------------------------------------------------------------------- NatNet

def test_natnet_frames_at_120hz_match_poses(twin):
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    raw.bind(("127.0.0.1", twin.natnet_port))
    raw.settimeout(0.5)
    frames = [natnet.parse_frame(raw.recv(65536), (4, 1)) for _ in range(20)]
    raw.close()
    numbers = np.array([f.frame_number for f in frames])
    stamps = np.array([f.timestamp_s for f in frames])
    assert np.all(np.diff(numbers) >= 1) and np.mean(np.diff(numbers) == 1) > 0.8
    assert np.allclose(stamps, (numbers - 1) / 120, atol=1e-9)
    assert sorted(b.id for b in frames[-1].rigid_bodies) == [1, 2, 3]

    with _client(twin) as client:
        assert wait_for(lambda: client.stats.frames > 5) is not None
        f0, t0 = client.stats.frames, time.monotonic()
        time.sleep(1.0)
        rate = (client.stats.frames - f0) / (time.monotonic() - t0)
        poses, ages = client.latest_poses(twin.rigid_body_ids)
        truth = twin.poses()
    assert 110 <= rate <= 125, rate
    assert np.all(ages < 0.05)
    assert np.abs(poses[:, :2] - truth[:, :2]).max() < 1e-3
    assert np.abs(np.angle(np.exp(1j * (poses[:, 2] - truth[:, 2])))).max() < 1e-3
    assert client.stats.bad_packets == 0 and client.stats.out_of_order == 0
    assert twin.stats.late_frames <= 2 and twin.error is None
    assert 110 <= twin.mocap_rate_hz_measured() <= 125


def test_z_up_and_pause(tmp_path):
    with DigitalTwin("lab", 2, seed=3, natnet_port=0, up_axis="z", rigid_body_ids=[11, 12],
                     natnet_version="3.1", link="none") as twin:
        with _client(twin, up_axis="z", version=(3, 1)) as client:
            assert wait_for(lambda: client.stats.frames > 3) is not None
            poses, _ = client.latest_poses([11, 12])
            assert np.abs(poses - twin.poses()).max() < 1e-3
            twin.pause_mocap()
            time.sleep(0.05)
            n = client.stats.frames
            time.sleep(0.2)
            assert client.stats.frames == n and twin.stats.frames_paused >= 20
            _, ages = client.latest_poses([11, 12])
            assert np.all(ages > 0.18)
            twin.resume_mocap()
            assert wait_for(lambda: client.stats.frames > n + 3) is not None
            assert client.stats.missed_frames >= 20 and client.stats.out_of_order == 0


# ---------------------------------------------------------------------------- XBee API

@pytest.mark.parametrize("api_mode", [2, 1])
def test_xbee_commands_drive_the_robot(api_mode):
    latency = 0.015
    with DigitalTwin("lab", 3, natnet_port=0, api_mode=api_mode, latency_s=latency) as twin:
        link = XBeeApiLink(twin.pty_paths[0], twin.addresses64, twin.calibrations, api_mode=api_mode)
        try:
            time.sleep(0.2)  # let the robots settle on their wheels
            start = twin.poses()
            w = np.array([12.0, 12.0])
            t_send = time.monotonic()
            link.send_wheels(1, w)
            delay = wait_for(lambda: np.allclose(twin.wheel_speeds()[1], w, atol=_quantum(twin, 1)), 0.5)
            assert delay is not None, twin.wheel_speeds()
            assert latency - 0.002 <= delay <= latency + 0.03, delay
            print(f"command latency (API mode {api_mode}): {delay * 1e3:.1f} ms (set {latency * 1e3:.0f} ms)")
            assert twin.last_command_s[1] - t_send >= latency - 0.002
            t_end = time.monotonic() + 1.0
            while time.monotonic() < t_end:  # the 30 Hz control loop
                link.send_wheels(1, w)
                time.sleep(1 / 30)
            end = twin.poses()
            assert np.abs(twin.wheel_speeds()[[0, 2]]).max() == 0.0
            heading = np.array([np.cos(start[1, 2]), np.sin(start[1, 2])])
            assert (end[1, :2] - start[1, :2]) @ heading > 0.10  # ~0.19 m/s for 1 s
            assert np.abs(end[[0, 2], :2] - start[[0, 2], :2]).max() < 0.002
            assert wait_for(lambda: (link.poll(), link.statuses_ok)[1] == link.health[1].commands_sent, 0.5)
            assert link.totals().tx_status_failures == 0 and link.unknown_frames == 0
            assert twin.stats.commands_received[0] == twin.stats.commands_received[2] == 0
            assert twin.stats.commands_received[1] == link.health[1].commands_sent
            assert 20 <= twin.command_rate_hz()[1] <= 35
            assert twin.stats.bad_frames == 0 and twin.stats.garbage_bytes == 0
            link.send_raw(1, m3pi.signature_request())  # replies come back as 0x90 Receive Packets
            assert wait_for(lambda: link.replies[1] or link.poll() and False, 0.5) is not None
            assert link.read_replies(1) == b"3pi1.1"
        finally:
            link.close()
        assert twin.error is None


def _raw(path: str) -> int:
    return os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)


def _read_frames(fd: int, reader: xbee.FrameReader, n: int, timeout_s: float = 0.5) -> list[bytes]:
    out: list[bytes] = []
    t0 = time.monotonic()
    while len(out) < n and time.monotonic() - t0 < timeout_s:
        try:
            out += reader.feed(os.read(fd, 4096))
        except BlockingIOError:
            time.sleep(0.002)
    return out


def test_garbage_and_bad_frames_change_nothing(twin):
    fd = _raw(twin.pty_paths[0])
    try:
        time.sleep(0.15)
        start = twin.poses()
        rng = np.random.default_rng(7)
        junk = bytes(rng.integers(0, 256, 3000, dtype=np.uint8))
        good = xbee.frame(xbee.transmit_request(twin.addresses64[0], m3pi.wheel_commands([30, 30], twin.calibrations[0]), 5),
                          True)
        bad = bytearray(good)
        bad[-1] ^= 0xFF  # wrong checksum
        os.write(fd, junk[:1500] + bytes(bad) + junk[1500:])
        os.write(fd, bytes([0x7E, 0x00, 0x06]) + bytes([0xC1, 100, 0xC5, 100]))  # a frame cut short
        time.sleep(0.2)
        assert np.abs(twin.wheel_speeds()).max() == 0.0
        assert np.abs(twin.poses()[:, :2] - start[:, :2]).max() < 0.002
        assert twin.stats.garbage_bytes + twin.stats.bad_frames > 100
        # an AT command frame, an unknown address and a broadcast: each answered, nothing guessed
        reader = xbee.FrameReader(escaped=True)
        _read_frames(fd, reader, 99, 0.05)  # whatever junk decoded into statuses
        os.write(fd, xbee.frame(bytes([0x08, 1]) + b"AP", True))
        os.write(fd, xbee.frame(xbee.transmit_request(0x0013A200DEADBEEF, m3pi.wheel_commands([9, 9], twin.calibrations[0]), 9), True))
        statuses = [xbee.parse_transmit_status(f) for f in _read_frames(fd, reader, 1)]
        assert [(s.frame_id, s.delivery_status) for s in statuses] == [(9, 0x24)]
        assert twin.stats.unknown_destinations >= 1 and twin.stats.unsupported_frames >= 1
        os.write(fd, xbee.frame(xbee.transmit_request(xbee.BROADCAST64, m3pi.wheel_commands([10, -10], twin.calibrations[0]), 0), True))
        assert wait_for(lambda: np.allclose(twin.wheel_speeds(), [[10, -10]] * 3, atol=_quantum(twin)), 0.5) is not None
        # the good frame after all that garbage still works
        os.write(fd, good)
        assert wait_for(lambda: np.allclose(twin.wheel_speeds()[0], [30, 30], atol=_quantum(twin)), 0.5) is not None
        statuses = [xbee.parse_transmit_status(f) for f in _read_frames(fd, reader, 1)]
        assert [(s.frame_id, s.ok) for s in statuses] == [(5, True)]
    finally:
        os.close(fd)
    assert twin.error is None


def test_loss_rate_one_drops_everything():
    with DigitalTwin("lab", 3, natnet_port=0, loss_rate=1.0, latency_s=0.005) as twin:
        link = XBeeApiLink(twin.pty_paths[0], twin.addresses64, twin.calibrations, api_mode=2)
        try:
            time.sleep(0.15)
            start = twin.poses()
            for _ in range(10):
                link.send_all(np.full((3, 2), 25.0))
                time.sleep(1 / 30)
            assert wait_for(lambda: (link.poll(), link.totals().tx_status_failures)[1] == 30, 0.5) is not None
            assert link.statuses_ok == 0 and "network ACK failure" in link.health[0].last_error
            assert np.abs(twin.wheel_speeds()).max() == 0.0
            assert np.abs(twin.poses()[:, :2] - start[:, :2]).max() < 0.002
            assert twin.stats.dropped == [10, 10, 10] and twin.stats.commands_received == [0, 0, 0]
        finally:
            link.close()


def test_partial_loss_is_seeded():
    def run() -> list[int]:
        with DigitalTwin("lab", 1, natnet_port=0, loss_rate=0.3, latency_s=0.0, seed=5) as twin:
            fd = _raw(twin.pty_paths[0])
            try:
                for k in range(100):
                    os.write(fd, xbee.frame(xbee.transmit_request(twin.addresses64[0], m3pi.stop_command(), k % 255 + 1), True))
                wait_for(lambda: twin.stats.requests == 100, 1.0)
            finally:
                os.close(fd)
            return list(twin.stats.dropped)
    first = run()
    assert 15 <= first[0] <= 45 and run() == first


# ---------------------------------------------------------------------------- transparent

def test_transparent_links():
    base = m3pi.MotorCalibration(max_wheel_rad_s=73.3)
    cals = [base, base, base.with_(left_motor=2, left_forward=False, gain=1.1)]  # robot 2 mounted the other way
    with DigitalTwin("lab", 3, natnet_port=0, link="serial-transparent", latency_s=0.01,
                     calibrations=cals) as twin:
        assert len(twin.pty_paths) == 3 and len(set(twin.pty_paths)) == 3
        link = SerialTransparentLink(twin.pty_paths, twin.calibrations)
        try:
            time.sleep(0.15)
            start = twin.poses()
            for _ in range(15):
                link.send_wheels(2, [-15.0, 15.0])  # spin in place
                time.sleep(1 / 30)
            assert np.allclose(twin.wheel_speeds()[2], [-15, 15], atol=_quantum(twin, 2))
            assert np.abs(twin.wheel_speeds()[:2]).max() == 0.0
            end = twin.poses()
            assert np.angle(np.exp(1j * (end[2, 2] - start[2, 2]))) > 0.5  # counter-clockwise
            assert np.linalg.norm(end[2, :2] - start[2, :2]) < 0.02
            link.send_raw(0, m3pi.battery_request())
            got = bytearray()
            assert wait_for(lambda: got.extend(link.read_replies(0)) or len(got) >= 2, 0.5) is not None
            assert m3pi.parse_battery_millivolts(bytes(got)) == 5000
            assert twin.stats.motor_commands[2] == 30 and twin.stats.garbage_bytes == 0
            snap = twin.snapshot()
            assert snap["motor_commands"][2] == 30 and snap["command_rate_hz"][2] > 10 and snap["error"] is None
        finally:
            link.close()


# ---------------------------------------------------------------------------- CLI entry

def test_twin_command_prints_and_writes_config(tmp_path):
    out = io.StringIO()
    cfg_path = tmp_path / "twin.toml"
    assert twin_command(robots=2, natnet_port=0, duration_s=0.3, write_config=cfg_path, out=out) == 0
    lines = out.getvalue().splitlines()
    assert lines[0] == f"twin: trial config {cfg_path}"
    assert lines[1].startswith("twin: xbee-api pty /dev/") and "0013A20040000001, 0013A20040000002" in lines[1]
    assert lines[2].startswith("twin: natnet udp 127.0.0.1:") and "120 Hz" in lines[2]
    cfg = load_trial_config(cfg_path)
    port = int(lines[2].split(":")[2].split()[0])
    assert cfg.natnet.data_port == port and cfg.natnet.unicast and cfg.n_robots == 2
    assert cfg.link.port == lines[1].split()[3] and cfg.addresses64 == [0x0013A20040000001, 0x0013A20040000002]
    assert "NatNet frames" in lines[-1]


def test_stop_twice_is_harmless():
    twin = DigitalTwin("lab", 1, natnet_port=0).start()
    path = twin.pty_paths[0]
    twin.stop()
    fd = os.open("/dev/null", os.O_RDONLY)  # may reuse a closed pty's fd number
    try:
        twin.stop()
        os.fstat(fd)
    finally:
        os.close(fd)
    assert twin.error is None and not twin.running and path


def test_bad_parameters():
    with pytest.raises(UsageError, match="--loss-rate"):
        DigitalTwin(loss_rate=1.5)
    with pytest.raises(UsageError, match="--natnet-version"):
        DigitalTwin(natnet_version="2.9")
    with pytest.raises(UsageError, match="unknown twin link"):
        DigitalTwin(link="wifi")
    with pytest.raises(UsageError, match="2 XBee addresses"):
        DigitalTwin(robots=3, addresses64=[1, 2])


def test_multicast_stream():
    group = natnet.DEFAULT_MULTICAST_GROUP
    with DigitalTwin("lab", 1, natnet_port=0, natnet_host=group, link="none") as twin:
        try:
            client = NatNetClient(multicast_group=group, data_port=twin.natnet_port)
        except OSError as exc:  # pragma: no cover - depends on the machine's network
            pytest.skip(f"no multicast here: {exc}")
        with client:
            got = wait_for(lambda: client.stats.frames >= 10, 1.0)
            if got is None and twin.stats.send_errors:  # pragma: no cover
                pytest.skip("no multicast route on this machine")
            assert got is not None
            poses, _ = client.latest_poses(twin.rigid_body_ids)
            assert np.abs(poses[:, :2] - twin.poses()[:, :2]).max() < 1e-3
