"""NatNet frame parsing/packing, planar poses, and the UDP client on a real socket."""
import math
import socket
import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from hardware import natnet
from hardware.natnet import RigidBody, body_from_planar, pack_frame, parse_frame, planar_pose

VERSIONS = [(3, 0), (3, 1), (4, 0), (4, 1), (4, 2)]


def _bodies():
    return [RigidBody(1, [0.5, 0.1, -0.25], [0.0, math.sin(0.15), 0.0, math.cos(0.15)], True, 0.0012),
            RigidBody(3, [1.0, 0.0, 2.0], [0.0, 0.0, 0.0, 1.0], False, 0.0)]


def _hand_frame_41() -> bytes:
    """NatNet 4.1 frame 1234 with one rigid body, written out field by field."""
    body = struct.pack("<i3f4ffh", 5, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0, 0.5, 1)  # 38 bytes
    payload = (struct.pack("<i", 1234)
               + struct.pack("<ii", 0, 0)  # marker sets: count 0, 0 bytes
               + struct.pack("<ii", 0, 0)  # legacy markers
               + struct.pack("<ii", 1, 38) + body  # rigid bodies: count 1, 38 bytes
               + struct.pack("<ii", 0, 0)  # skeletons
               + struct.pack("<ii", 0, 0)  # assets
               + struct.pack("<ii", 0, 0)  # labelled markers
               + struct.pack("<ii", 0, 0)  # force plates
               + struct.pack("<ii", 0, 0)  # devices
               + struct.pack("<IId3QIIh", 0, 0, 12.5, 0, 0, 0, 0, 0, 0))  # suffix, 50 bytes
    assert len(payload) == 4 + 8 * 8 + 38 + 50
    return struct.pack("<HH", 7, len(payload)) + payload


def test_hand_written_41_frame():
    packet = _hand_frame_41()
    f = parse_frame(packet, (4, 1))
    assert f.frame_number == 1234 and f.timestamp_s == 12.5 and len(f.rigid_bodies) == 1
    b = f.rigid_bodies[0]
    assert b.id == 5 and b.tracking_valid and b.mean_error == 0.5
    np.testing.assert_array_equal(b.position, [1, 2, 3])
    np.testing.assert_array_equal(b.quaternion, [0, 0, 0, 1])
    # the packer writes exactly these bytes
    assert pack_frame(1234, [RigidBody(5, [1, 2, 3], [0, 0, 0, 1], True, 0.5)], (4, 1), 12.5) == packet


@pytest.mark.parametrize("version", VERSIONS)
def test_round_trip_every_version(version):
    packet = pack_frame(77, _bodies(), version, timestamp_s=3.25,
                        marker_sets={"robot1": np.ones((3, 3)), "all": np.zeros((5, 3))},
                        unlabeled_markers=np.full((2, 3), 0.5), labeled_markers=[(9, (1, 2, 3), 0.014)])
    f = parse_frame(packet, version)
    assert f.frame_number == 77 and f.timestamp_s == 3.25
    assert [b.id for b in f.rigid_bodies] == [1, 3]
    assert [b.tracking_valid for b in f.rigid_bodies] == [True, False]
    for got, want in zip(f.rigid_bodies, _bodies()):
        np.testing.assert_allclose(got.position, want.position, atol=1e-6)
        np.testing.assert_allclose(got.quaternion, want.quaternion, atol=1e-6)
    assert f.body(3) is f.rigid_bodies[1] and f.body(42) is None


def test_version_mismatch_and_other_messages_raise():
    p41 = pack_frame(1, _bodies(), (4, 1))
    p30 = pack_frame(1, _bodies(), (3, 0))
    for packet, version in ((p41, (3, 0)), (p30, (4, 1)), (p41, (4, 0))):
        with pytest.raises(ValueError):
            parse_frame(packet, version)
    with pytest.raises(ValueError, match="message id 1 "):
        parse_frame(natnet.pack_message(natnet.NAT_SERVERINFO, b"x" * 10))
    with pytest.raises(ValueError, match="not supported"):
        parse_frame(p41, (2, 9))


@pytest.mark.parametrize("version", [(3, 0), (4, 1)])
def test_truncated_and_oversized_raise(version):
    packet = pack_frame(5, _bodies(), version, marker_sets={"m": np.ones((2, 3))})
    for n in range(len(packet)):
        with pytest.raises(ValueError):
            parse_frame(packet[:n], version)
    with pytest.raises(ValueError, match="oversized"):
        parse_frame(packet + b"\0", version)
    # fix the header size too: now the extra byte is after the suffix
    longer = struct.pack("<HH", 7, len(packet) - 3) + packet[4:] + b"\0"
    with pytest.raises(ValueError, match="after the frame suffix"):
        parse_frame(longer, version)


def test_declared_sizes_beyond_packet_raise():
    packet = bytearray(pack_frame(5, _bodies(), (4, 1)))
    # rigid body count at 4 + 4 + 8 + 8 = 24, its byte size at 28
    assert struct.unpack_from("<ii", packet, 24) == (2, 76)
    for count, size in ((2, 10_000), (1000, 76), (2, 75), (2, -1), (-1, 76), (1, 76)):
        bad = bytearray(packet)
        struct.pack_into("<ii", bad, 24, count, size)
        with pytest.raises(ValueError):
            parse_frame(bytes(bad))
    bad = bytearray(packet)
    struct.pack_into("<i", bad, 8, 1 << 30)  # marker set count absurdly large
    with pytest.raises(ValueError, match="marker sets"):
        parse_frame(bytes(bad))


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=400), st.sampled_from(VERSIONS))
def test_fuzz_random_datagrams_only_value_error(data, version):
    for packet in (data, struct.pack("<HH", 7, len(data)) + data):
        try:
            parse_frame(packet, version)
        except ValueError:
            pass


@settings(max_examples=300, deadline=None)
@given(st.sampled_from([(3, 0), (4, 0), (4, 1)]), st.integers(0, 5), st.data())
def test_fuzz_mutated_frames_only_value_error(version, n_bodies, data):
    bodies = [body_from_planar(i, 0.1 * i, -0.2 * i, 0.3 * i) for i in range(n_bodies)]
    packet = bytearray(pack_frame(data.draw(st.integers(0, 2**31 - 1)), bodies, version,
                                  marker_sets={"a": np.ones((2, 3))}))
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(packet) - 1))
        packet[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(packet) + 64))
    packet = bytes(packet[:cut]) + bytes(max(0, cut - len(packet)))  # truncated or padded
    try:
        frame = parse_frame(packet, version)
    except ValueError:
        return
    assert len(frame.rigid_bodies) <= 64


def test_planar_pose_y_up_and_z_up():
    th = 0.7
    # a pure rotation by th about Motive's up axis gives yaw th; Y-up floor (x, -z)
    b = RigidBody(1, [0.3, 0.05, -0.4], [0, math.sin(th / 2), 0, math.cos(th / 2)])
    assert planar_pose(b, "y") == pytest.approx((0.3, 0.4, th))
    bz = RigidBody(1, [0.3, 0.4, 0.05], [0, 0, math.sin(th / 2), math.cos(th / 2)])
    assert planar_pose(bz, "z") == pytest.approx((0.3, 0.4, th))
    # Y-up: a robot facing Motive's -z faces "up" on the overview screen (yaw +pi/2)
    q = [0, math.sin(math.pi / 4), 0, math.cos(math.pi / 4)]  # body x -> Motive -z
    assert planar_pose(RigidBody(1, [0, 0, 0], q), "y")[2] == pytest.approx(math.pi / 2)
    # unnormalised quaternion, yaw offset, round trip of the helper
    b2 = RigidBody(1, [0, 0, 0], 3 * np.array([0, math.sin(th / 2), 0, math.cos(th / 2)]))
    assert planar_pose(b2, "y", yaw_offset_rad=0.1)[2] == pytest.approx(th + 0.1)
    for axis in ("y", "z"):
        assert planar_pose(body_from_planar(2, 1.5, -0.5, -2.5, axis), axis) == pytest.approx((1.5, -0.5, -2.5))
    assert np.isnan(planar_pose(RigidBody(1, [0, 0, 0], [0, 0, 0, 0]))).all()
    with pytest.raises(ValueError):
        planar_pose(b, "x")


def test_tilted_body_yaw_is_heading():
    # robot tilted 10 degrees about its own x (roll) and then yawed: yaw unchanged by roll
    th, roll = 1.2, math.radians(10)
    qyaw = np.array([0, math.sin(th / 2), 0, math.cos(th / 2)])
    qroll = np.array([math.sin(roll / 2), 0, 0, math.cos(roll / 2)])

    def mul(a, b):  # Hamilton product, (x, y, z, w)
        ax, ay, az, aw = a
        bx, by, bz, bw = b
        return np.array([aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
                         aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz])
    assert planar_pose(RigidBody(1, [0, 0, 0], mul(qyaw, qroll)), "y")[2] == pytest.approx(th)


# --- client on a real UDP socket --------------------------------------------------------

def _send(sock, addr, packet):
    sock.sendto(packet, addr)


@pytest.fixture
def sender():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    yield s
    s.close()


def _drain(client, n_expected, timeout=2.0):
    t0 = time.monotonic()
    while client.stats.packets < n_expected and time.monotonic() - t0 < timeout:
        client.poll()
        time.sleep(0.002)


def test_client_unicast_poll(sender):
    with natnet.NatNetClient(interface="127.0.0.1", data_port=0, unicast=True, start=False) as c:
        addr = c.address
        _send(sender, addr, pack_frame(10, [body_from_planar(1, 0.5, 0.25, 0.1),
                                            body_from_planar(2, -1, 1, 3.0, tracking_valid=False)]))
        _send(sender, addr, b"\x07\x00\xff\xff garbage")  # declared size beyond the packet
        _send(sender, addr, b"")
        _send(sender, addr, b"\x42\x41" + bytes(range(256)) * 250)  # 64 kB of nonsense
        _send(sender, addr, natnet.pack_message(natnet.NAT_SERVERINFO, b"Motive\0"))
        _send(sender, addr, pack_frame(9, [body_from_planar(1, 9, 9, 0)]))  # late: dropped
        _send(sender, addr, pack_frame(13, [body_from_planar(1, 0.6, 0.25, 0.2)]))
        _drain(c, 7)
        st_ = c.stats
        assert (st_.packets, st_.frames, st_.bad_packets, st_.other_messages, st_.out_of_order) == (7, 2, 3, 1, 1)
        assert st_.missed_frames == 2 and st_.last_frame_number == 13 and st_.untracked_bodies == 1
        assert st_.last_error
        poses, ages = c.latest_poses([1, 2, 99])
        np.testing.assert_allclose(poses[0], [0.6, 0.25, 0.2], atol=1e-6)
        assert np.isnan(poses[1:]).all() and np.isinf(ages[1:]).all()  # untracked / unknown id
        assert 0 <= ages[0] < 1.0
        assert c.seen_ids() == [1]


def test_client_thread_and_restart(sender):
    with natnet.NatNetClient(interface="127.0.0.1", data_port=0, unicast=True, up_axis="z",
                             restart_window=50) as c:
        addr = c.address
        for fn in range(100, 110):
            _send(sender, addr, pack_frame(fn, [body_from_planar(4, 0.01 * fn, 0, 0, "z")]))
        _send(sender, addr, pack_frame(3, [body_from_planar(4, -5, 0, 0, "z")]))  # Motive restarted
        t0 = time.monotonic()
        while c.stats.packets < 11 and time.monotonic() - t0 < 2:
            time.sleep(0.005)
        assert c.stats.frames == 11 and c.stats.last_frame_number == 3
        poses, _ = c.latest_poses([4])
        assert poses[0, 0] == pytest.approx(-5)
        with pytest.raises(RuntimeError):
            c.poll()


def test_client_multicast_loopback(sender):
    try:
        c = natnet.NatNetClient(interface="127.0.0.1", data_port=0, start=False)
    except OSError as exc:
        pytest.skip(f"no multicast here: {exc}")
    with c:
        sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_IF, socket.inet_aton("127.0.0.1"))
        sender.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_LOOP, 1)
        try:
            _send(sender, (natnet.DEFAULT_MULTICAST_GROUP, c.address[1]), pack_frame(1, [body_from_planar(7, 1, 2, 0)]))
        except OSError as exc:
            pytest.skip(f"cannot send multicast here: {exc}")
        _drain(c, 1, timeout=1.0)
        if c.stats.packets == 0:
            pytest.skip("multicast loopback not delivered in this sandbox")
        assert c.latest_poses([7])[0][0, :2] == pytest.approx([1, 2])


def test_client_unicast_sends_connect_to_server():
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    server.settimeout(1.0)
    try:
        with natnet.NatNetClient(interface="127.0.0.1", data_port=0, unicast=True, start=False,
                                 server_address="127.0.0.1", command_port=server.getsockname()[1]) as c:
            msg, src = server.recvfrom(100)
            assert struct.unpack_from("<H", msg)[0] == natnet.NAT_CONNECT and src == c.address
            server.sendto(pack_frame(1, [body_from_planar(2, 0, 0, 0)]), src)  # data back to that socket
            _drain(c, 1)
            assert c.stats.frames == 1
    finally:
        server.close()


def test_bad_listen_address_is_clear():
    with pytest.raises(OSError, match="NatNet client cannot listen"):
        natnet.NatNetClient(interface="203.0.113.1", data_port=0, unicast=True, start=False)


finite = st.floats(-100, 100, allow_nan=False, width=32)


@settings(max_examples=150, deadline=None)
@given(st.sampled_from(VERSIONS), st.integers(-2**31, 2**31 - 1),
       st.lists(st.tuples(st.integers(-2**31, 2**31 - 1), st.tuples(finite, finite, finite),
                          st.tuples(finite, finite, finite, finite), st.booleans()), max_size=12),
       st.dictionaries(st.text("abcxyz_", max_size=8), st.integers(0, 4), max_size=3),
       st.integers(0, 4), st.floats(0, 1e6, allow_nan=False))
def test_fuzz_round_trip(version, frame_number, rows, sets, n_legacy, stamp):
    bodies = [RigidBody(i, p, q, v) for i, p, q, v in rows]
    packet = pack_frame(frame_number, bodies, version, stamp,
                        marker_sets={k: np.ones((n, 3)) for k, n in sets.items()},
                        unlabeled_markers=np.zeros((n_legacy, 3)))
    f = parse_frame(packet, version)
    assert f.frame_number == frame_number and f.timestamp_s == stamp
    assert [(b.id, b.tracking_valid) for b in f.rigid_bodies] == [(b.id, b.tracking_valid) for b in bodies]
    for got, want in zip(f.rigid_bodies, bodies):
        np.testing.assert_array_equal(got.position, want.position.astype(np.float32))
        np.testing.assert_array_equal(got.quaternion, want.quaternion.astype(np.float32))
