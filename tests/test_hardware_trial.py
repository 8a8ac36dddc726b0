"""``bsi-mj hardware`` (bsi_mj/hardware_trial.py) against the digital twin: real UDP on
127.0.0.1, a real pty for the host XBee, the real SwarmController at 30 Hz."""
from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import bsi_mj  # noqa: F401  (sets MUJOCO_GL before mujoco is imported)
import numpy as np
import pytest
import serial

from bsi_mj.cli import main
from bsi_mj.errors import UsageError
from bsi_mj.hardware_trial import (DryRunLink, HardwarePlant, KeyboardUser, LinkFault, ReplayUser, limit_wheels,
                                   run_hardware, stop_age_s, wheel_limits_rad_s)
from bsi_mj.loop import PlantFault
from bsi_mj.trial_log import TrialLogWriter, code, read_log, standard_streams
from bsi_mj.twin import DigitalTwin
from hardware import m3pi
from hardware.transports import XBeeApiLink
from waiting import wait_for

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 1.0 / 30.0




@pytest.fixture
def twin(tmp_path):
    with DigitalTwin("lab", 3, natnet_port=0, link="xbee-api", latency_s=0.015) as t:
        (tmp_path / "trial.toml").write_text(t.trial_config_text())
        yield t


def _moving(twin) -> bool:
    return bool(np.any(twin.wheel_speeds() != 0.0))


def _stopped(twin) -> bool:
    return bool(np.all(twin.wheel_speeds() == 0.0))


# ---------------------------------------------------------------------------- end to end

def test_lab_mission_on_the_twin_with_mocap_loss(twin, tmp_path):
    """The scripted lab mission through NatNet and XBee: success, no contacts in the twin,
    30 Hz +/- 10 % at the twin; cutting the NatNet stream stops every robot within 200 ms."""
    rates, found = [], {}
    done = threading.Event()

    def monitor():
        if wait_for(lambda: _moving(twin) or done.is_set(), 30.0, 0.005) is None or done.is_set():
            return
        start = time.monotonic()
        while not done.wait(0.5):
            if time.monotonic() - start >= 2.0:
                rates.append((time.monotonic() - start, twin.command_rate_hz(), sum(twin.stats.commands_received)))
            if "pause_s" not in found and time.monotonic() - start >= 8.0:
                twin.pause_mocap()
                t_pause = time.monotonic()
                found["pause_s"] = wait_for(lambda: _stopped(twin), 2.0)
                time.sleep(0.4)
                found["stayed_stopped"] = _stopped(twin)
                twin.resume_mocap()
                found["pause_len_s"] = time.monotonic() - t_pause

    thread = threading.Thread(target=monitor, daemon=True)
    thread.start()
    err = io.StringIO()
    try:
        summary = run_hardware(tmp_path / "trial.toml", tmp_path / "run", progress=False, err=err)
    finally:
        done.set()
        thread.join(5.0)
    messages = err.getvalue()
    assert summary["success"], (summary, messages)
    assert summary["plant"] == "hardware" and summary["robots"] == 3
    assert twin.plant.collisions == {"robot_robot": 0, "robot_wall": 0}
    # the stream cut: stopped within 200 ms of the pause, and kept stopped
    assert found.get("pause_s") is not None and found["pause_s"] <= 0.200, found
    assert found["stayed_stopped"]
    assert "no robot has a fresh pose" in messages and "poses back" in messages
    # command rate at the twin: 30 Hz +/- 10 %, overall and in (almost) every 1 s window
    inside = [r for r in rates if r[0] <= summary["wall_time_s"] - 1.5]  # windows within the loop's run
    samples = np.array([r[1] for r in inside]).ravel()
    assert samples.size >= 60
    assert 27.0 <= np.median(samples) <= 33.0
    assert np.mean((samples >= 27.0) & (samples <= 33.0)) >= 0.9, samples
    overall_hz = (inside[-1][2] - inside[0][2]) / 3 / (inside[-1][0] - inside[0][0])
    assert 27.0 <= overall_hz <= 33.0
    assert 27.0 <= summary["command_rate_hz"] <= 33.0
    # pose -> wheel command latency, under one control period
    lat = summary["latency_ms"]
    assert lat["n"] > 1000 and lat["p95"] < 1000 * PERIOD
    # outputs like a simulated run; report works on them
    run = tmp_path / "run"
    assert json.loads((run / "summary.json").read_text())["success"]
    log = read_log(run / "trial.h5")
    assert log.complete and log.meta["plant"] == "hardware" and log.rows("ticks") > 900
    assert main(["report", str(run)]) == 0
    assert all((run / f).is_file() for f in ("fig_paths.png", "fig_spread.png"))
    assert _stopped(twin)  # the end stops everyone


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_stops_every_robot(twin, tmp_path, signum):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "bsi_mj.cli", "hardware", "--config", str(tmp_path / "trial.toml"),
                             "--out", str(tmp_path / "run"), "--quiet"], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert wait_for(lambda: _moving(twin) or proc.poll() is not None, 60.0, 0.01) is not None
        assert proc.poll() is None, proc.communicate()
        time.sleep(1.0)
        assert _moving(twin)
        proc.send_signal(signum)
        out, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert wait_for(lambda: _stopped(twin), 0.5) is not None  # the last stop is in the radio's 15 ms
    time.sleep(0.1)
    assert _stopped(twin)
    assert json.loads(out.strip().splitlines()[-1])["ended"] == "interrupted"
    assert read_log(tmp_path / "run" / "trial.h5").final["ended"] == "interrupted"


def test_unknown_rigid_body_is_stopped_and_reported(twin, tmp_path):
    text = (tmp_path / "trial.toml").read_text().replace("rigid_body_id = 3", "rigid_body_id = 9")
    (tmp_path / "bad_id.toml").write_text(text)
    err = io.StringIO()
    summary = run_hardware(tmp_path / "bad_id.toml", tmp_path / "run", progress=False, max_time_s=2.0,
                           wait_for_poses_s=0.5, err=err)
    assert summary["excluded_robots"] == [{"name": "r3", "rigid_body_id": 9}]
    assert summary["robots"] == 2 and summary["ended"] == "max_time"
    assert "rigid body 9 is not in the NatNet stream" in err.getvalue()
    assert twin.stats.commands_received[2] > 30  # it got stops every tick
    assert np.all(twin.wheel_speeds()[2] == 0.0)
    assert read_log(tmp_path / "run" / "trial.h5").meta["hardware"]["excluded_robots"] == ["r3"]


def test_dry_run_opens_no_port_and_prints_bytes(twin, tmp_path):
    out = io.StringIO()
    summary = run_hardware(tmp_path / "trial.toml", tmp_path / "run", dry_run=True, progress=False,
                           max_time_s=1.0, out=out, err=io.StringIO())
    lines = [ln for ln in out.getvalue().splitlines() if ln.startswith("dry-run send")]
    assert len(lines) >= 25 and summary["dry_run"]
    assert "r1[0013A20040000001]: C" in lines[-1]
    assert twin.stats.requests == 0  # nothing reached the twin's XBee
    assert "dry-run stop" in out.getvalue()


def test_config_missing_robot_field_is_one_line_exit_2(tmp_path, capsys):
    from hardware.config import trial_config_toml

    toml = trial_config_toml(map_name="lab", robots=[{"name": "r1", "xbee_address": 0x0013A20040000001}],
                             natnet={"mode": "unicast", "server_address": "127.0.0.1"},
                             link={"kind": "xbee-api", "port": "/dev/null"})
    (tmp_path / "t.toml").write_text(toml)
    assert main(["hardware", "--config", str(tmp_path / "t.toml"), "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "rigid_body_id" in err and "robots[0]" in err
    assert not (tmp_path / "run").exists()


def test_no_natnet_stream_is_a_usage_error(tmp_path):
    with DigitalTwin("lab", 3, natnet_port=0) as t:
        t.pause_mocap()
        (tmp_path / "t.toml").write_text(t.trial_config_text())
        with pytest.raises(UsageError, match="no NatNet frames"):
            run_hardware(tmp_path / "t.toml", tmp_path / "run", progress=False, wait_for_poses_s=0.3,
                         err=io.StringIO())
        assert np.all(t.wheel_speeds() == 0.0)


# ---------------------------------------------------------------------------- the plant

class FakeClient:
    def __init__(self, poses):
        self.poses = np.asarray(poses, float)
        self.arrival = np.zeros(len(self.poses))

    def latest_poses(self, ids, now_s=None):
        return self.poses[ids].copy(), now_s - self.arrival[ids]


class FakeLink:
    def __init__(self, n):
        self.health = [SimpleNamespace(up=True) for _ in range(n)]
        self.sent = []

    def send_all(self, w):
        self.sent.append(np.array(w))

    def send_wheels(self, i, w):
        row = self.sent[-1].copy() if self.sent else np.zeros((len(self.health), 2))
        row[i] = w
        self.sent.append(row)

    def totals(self):
        return SimpleNamespace(last_error="gone", commands_sent=0)


class Clock:
    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.t += s


def _plant(client, link, clock, **kw):
    cal = m3pi.MotorCalibration(max_wheel_rad_s=50.0)
    args = dict(bounds_m=(np.array([-2.0, -1.5]), np.array([2.0, 1.5])), period_s=PERIOD, stale_pose_s=0.2,
                limits_rad_s=wheel_limits_rad_s([cal] * 3), clock=clock, sleep=clock.sleep)
    args.update(kw)
    return HardwarePlant(client, link, [0, 1, 2], **args)


def _cmd(w):
    return SimpleNamespace(wheel_speeds_rad_s=np.asarray(w, float))


def test_stale_outside_and_speed_limit():
    clock, msgs = Clock(), []
    client = FakeClient([[0, 0, 0], [0.5, 0, 0], [1, 0, 0]])
    link = FakeLink(3)
    plant = _plant(client, link, clock, on_message=msgs.append)
    assert plant.stop_age_s == pytest.approx(0.2 - PERIOD - 0.025)
    clock.t = 0.01
    plant.poses()
    plant.apply(_cmd([[10, 20], [100, 50], [-5, 5]]))
    assert np.allclose(link.sent[-1], [[10, 20], [50, 25], [-5, 5]])  # scaled together, curvature kept
    clock.t = 0.01 + plant.stop_age_s + 0.001  # robot 0 goes stale; others are fresh
    client.arrival[1:] = clock.t
    plant.poses()
    plant.apply(_cmd([[10, 20]] * 3))
    assert np.allclose(link.sent[-1][0], 0) and np.allclose(link.sent[-1][1:], [[10, 20]] * 2)
    assert "pose" in msgs[-1] and "rigid body 0" in msgs[-1]
    client.poses[2, 0] = 2.5  # robot 2 leaves the arena
    plant.poses()
    plant.apply(_cmd([[10, 20]] * 3))
    assert np.allclose(link.sent[-1][[0, 2]], 0) and "outside the arena" in msgs[-1]
    clock.t += 1.0  # everyone stale
    plant.poses()
    plant.apply(_cmd([[10, 20]] * 3))
    assert np.allclose(link.sent[-1], 0) and plant.all_stale_ticks == 1
    assert "every robot stopped" in msgs[-1]
    p = plant.poses()  # the controller still sees the last poses
    assert np.allclose(p[:, 0], [0, 0.5, 2.5])


def test_fixed_rate_schedule_counts_late_ticks():
    clock = Clock()
    plant = _plant(FakeClient(np.zeros((3, 3))), FakeLink(3), clock)
    for k in range(1, 31):
        clock.t += 0.005  # work
        plant.advance(PERIOD)
        assert clock.t == pytest.approx(k * PERIOD)
    clock.t += 0.025 + PERIOD  # this tick ran 25 ms past its slot: late
    plant.advance(PERIOD)
    assert plant.skipped_ticks == 0 and plant.late_ticks == 1
    clock.t = 33 * PERIOD + 0.005  # the slot at 32 periods missed entirely: skipped
    plant.advance(PERIOD)
    assert plant.skipped_ticks == 1 and plant.late_ticks == 1
    clock.t += 0.005
    plant.advance(PERIOD)
    assert clock.t == pytest.approx(34 * PERIOD)


def test_inactive_rows_get_stops_and_limits():
    clock, link = Clock(), FakeLink(3)
    client = FakeClient(np.zeros((3, 3)))
    plant = _plant(client, link, clock, active=[0, 2])
    plant.poses()
    plant.apply(_cmd([[1, 1], [2, 2]]))
    assert np.allclose(link.sent[-1], [[1, 1], [0, 0], [2, 2]]) and plant.n_robots == 2
    assert stop_age_s(0.05, PERIOD) == 0.025  # never below half the stale age
    cal = m3pi.MotorCalibration(max_wheel_rad_s=50.0, max_speed_byte=64, gain=2.0)
    lim = wheel_limits_rad_s([cal])
    assert lim[0] == pytest.approx(50.0 * 64 / 127 / 2)
    assert np.abs(m3pi.wheel_commands(limit_wheels(np.array([[100.0, 10.0]]), lim)[0], cal)[1]) == 64


class FlakySerial:
    broken = False

    def __init__(self):
        self.in_waiting = 0

    def write(self, data):
        if FlakySerial.broken:
            raise serial.SerialException("device disappeared")
        return len(data)

    def read(self, n):
        return b""

    def close(self):
        pass


def test_serial_port_disappears_mid_run():
    clock, msgs = Clock(), []
    FlakySerial.broken = False

    def opener(url, baud):
        if FlakySerial.broken:
            raise serial.SerialException("no such device")
        return FlakySerial()

    cal = m3pi.MotorCalibration(max_wheel_rad_s=50.0)
    link = XBeeApiLink("/dev/ttyUSB9", [1, 2, 3], [cal] * 3, opener=opener, clock=clock, backoff_s=(0.2, 1.0),
                       on_message=msgs.append)
    client = FakeClient(np.zeros((3, 3)))
    plant = _plant(client, link, clock, link_down_limit_s=3.0)
    for _ in range(3):
        client.arrival[:] = clock.t
        plant.poses()
        plant.apply(_cmd([[5, 5]] * 3))
        plant.advance(PERIOD)
    FlakySerial.broken = True
    with pytest.raises(LinkFault, match="down for 3 s"):
        for _ in range(200):
            client.arrival[:] = clock.t
            plant.poses()
            plant.apply(_cmd([[5, 5]] * 3))  # never raises until the limit
            plant.advance(PERIOD)
    assert isinstance(LinkFault("x"), PlantFault)
    assert any("failed while writing" in m and "/dev/ttyUSB9" in m for m in msgs)
    assert link.totals().reconnect_failures >= 2  # it kept trying
    FlakySerial.broken = False


# ---------------------------------------------------------------------------- intent sources

def test_keyboard_user_on_a_pty():
    master, slave = os.openpty()
    try:
        user = KeyboardUser(fd=slave)
        intent = user.intent(0.0, np.zeros((3, 3)), None)
        assert intent.thought == "disperse" and intent.eye_command is None
        os.write(master, b"w")
        time.sleep(0.05)
        assert user.intent(0.1, None, None).eye_command == "forward"
        os.write(master, b"\x1b[")  # an arrow split across reads
        time.sleep(0.05)
        assert user.intent(0.2, None, None).eye_command == "forward"
        os.write(master, b"D ")
        time.sleep(0.05)
        i = user.intent(0.3, None, None)
        assert i.eye_command == "left" and i.thought == "aggregate"
        user.feed(b"S\x1b[C")
        assert user.command == "right"
        os.write(master, b"q")
        time.sleep(0.05)
        with pytest.raises(KeyboardInterrupt):
            user.intent(0.4, None, None)
        user.close()
    finally:
        os.close(master)
        os.close(slave)
    r, w = os.pipe()
    try:
        with pytest.raises(UsageError, match="needs a terminal"):
            KeyboardUser(fd=r)
    finally:
        os.close(r)
        os.close(w)


def test_replay_user_follows_the_log(tmp_path):
    log = TrialLogWriter(tmp_path / "trial.h5", {"map": "lab", "robots": 3}, standard_streams(3))
    for k, (thought, command) in enumerate([("disperse", None), ("disperse", "right"), ("aggregate", "backward")]):
        log.append("ticks", time_s=float(k), thought_decoded=code("thoughts", thought),
                   command_decoded=code("commands", command))
    log.close(final={"ended": "goal"})
    user = ReplayUser(tmp_path)
    got = [(i.thought, i.eye_command) for i in (user.intent(t, None, None) for t in (-1.0, 0.5, 1.0, 2.7, 9.0))]
    assert got == [("disperse", None), ("disperse", None), ("disperse", "right"), ("aggregate", "backward"),
                   ("aggregate", "backward")]
    with pytest.raises(UsageError):
        ReplayUser(tmp_path / "missing.h5")


def test_dry_run_link_prints_hex():
    out = io.StringIO()
    cal = m3pi.MotorCalibration(max_wheel_rad_s=50.0)
    link = DryRunLink(["a", "b"], [cal, cal], out)
    link.send_all([[50.0, -25.0], [0.0, 0.0]])
    assert "a: C1 7F C6 40  b: C1 00 C5 00" in out.getvalue()


def test_watchdog_stops_between_ticks():
    clock, msgs, link = Clock(), [], FakeLink(3)
    client = FakeClient(np.zeros((3, 3)))
    plant = _plant(client, link, clock, on_message=msgs.append)
    client.arrival[:] = -0.11  # 110 ms after the last frame: still fresh at this tick
    plant.poses()
    plant.apply(_cmd([[10, 20]] * 3))
    assert np.allclose(link.sent[-1], [[10, 20]] * 3)
    plant.advance(PERIOD)  # during the wait the poses pass the stop age (142 ms)
    assert plant.watchdog_stops == 3 and np.allclose(link.sent[-1], 0)
    assert len(link.sent) == 4 and "every robot stopped" in msgs[-1]
    assert clock.t == pytest.approx(PERIOD)  # the schedule is kept
    plant.advance(PERIOD)
    assert len(link.sent) == 4  # stopped robots are not stopped again between ticks
