"""OptiTrack NatNet (Motive streaming): frame-of-data parser, packer and a UDP client.

Wire format (REFERENCE.md, "OptiTrack NatNet"): one UDP datagram = uint16 message id,
uint16 payload size, payload; little-endian. Message 7 is a frame of data:

    int32 frame number
    marker sets      int32 count, [4.1+: int32 bytes], per set: name\\0, int32 n, n * xyz
    legacy markers   int32 count, [4.1+: int32 bytes], count * xyz
    rigid bodies     int32 count, [4.1+: int32 bytes], per body (NatNet >= 3, 38 bytes):
                     int32 id, 3 float32 position, 4 float32 qx qy qz qw,
                     float32 mean marker error, int16 params (bit 0 = tracking valid)
    skeletons        int32 count, [4.1+: int32 bytes], per skeleton: int32 id,
                     int32 rigid body count, that many 38-byte rigid bodies
    assets           [4.1+ only] int32 count, int32 bytes, (skipped by size)
    labelled markers int32 count, [4.1+: int32 bytes], 26 bytes each
                     (int32 id, xyz, float32 size, int16 params, float32 residual)
    force plates     int32 count, [4.1+: int32 bytes], per plate: int32 id,
                     int32 channels, per channel: int32 n, n * float32
    devices          same layout as force plates
    suffix           uint32 timecode, uint32 sub-timecode, float64 timestamp (s),
                     3 * uint64 high-resolution stamps, [4.1+: uint32 precision seconds,
                     uint32 fraction], int16 params

Only NatNet 3.x and 4.x are read (rigid bodies carry no marker data from 3.0 on). From
4.1 on, every section count is followed by the section's byte size; the reader skips the
sections it does not use by that size (and checks the rigid body section's size against
its contents). Every count and size is checked against the bytes actually present: a
truncated, oversized or inconsistent datagram raises ``ValueError`` naming what is wrong,
never another exception and never a partial frame.

The precision-timestamp fields are read for 4.1 and later, as REFERENCE.md states (the
SDK's Python sample is not consistent about 4.0); set ``version`` to what Motive streams.

Planar pose. The testbed's ground frame is the overview camera's: x right, y up on the
screen, z out of the floor, yaw counter-clockwise about +z, a robot's heading = its body
+x axis. Motive's default is Y-up (right-handed; the floor is its x-z plane); seen from
above, Motive's +x points right and its -z points up on the screen, so

    Y-up:  (x, y) = (x_motive, -z_motive),  yaw = heading of the body x axis in that plane
    Z-up:  (x, y) = (x_motive,  y_motive),  yaw = heading of the body x axis

(a pure rotation by theta about Motive's up axis gives yaw = theta in both cases). Create
each rigid body in Motive with the robot facing Motive's +x, or set ``yaw_offset_rad``.

The client keeps the latest pose of each rigid body with its arrival time
(``time.monotonic``); unseen ids read as NaN with infinite age, so the caller's watchdog
decides what "too old" means.
"""
from __future__ import annotations

import logging
import math
import socket
import struct
import threading
import time
from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

import numpy as np

log = logging.getLogger(__name__)

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_MODELDEF = 5
NAT_FRAMEOFDATA = 7
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100
# well-formed messages that are not frames: counted apart from bad packets by the client
OTHER_MESSAGE_IDS = frozenset(range(0, 11)) - {NAT_FRAMEOFDATA} | {NAT_UNRECOGNIZED_REQUEST}

DEFAULT_MULTICAST_GROUP = "239.255.42.99"
DEFAULT_DATA_PORT = 1511
DEFAULT_COMMAND_PORT = 1510
DEFAULT_VERSION = (4, 1)

_HEADER = struct.Struct("<HH")
_I32 = struct.Struct("<i")
_RIGID_BODY = struct.Struct("<i3f4ffh")  # id, xyz, qx qy qz qw, mean error, params
_LABELED_MARKER = struct.Struct("<i3ffhf")  # id, xyz, size, params, residual
_XYZ = struct.Struct("<3f")
RIGID_BODY_BYTES = _RIGID_BODY.size  # 38
LABELED_MARKER_BYTES = _LABELED_MARKER.size  # 26
MAX_PAYLOAD = 0xFFFF


@dataclass(frozen=True, eq=False)
class RigidBody:
    """One rigid body of a frame: Motive's id, position (m), quaternion qx qy qz qw."""

    id: int
    position: np.ndarray  # (3,)
    quaternion: np.ndarray  # (4,) qx, qy, qz, qw
    tracking_valid: bool = True
    mean_error: float = 0.0

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", np.asarray(self.position, dtype=float).reshape(3))
        object.__setattr__(self, "quaternion", np.asarray(self.quaternion, dtype=float).reshape(4))


@dataclass(frozen=True, eq=False)
class Frame:
    """A parsed frame of data: frame number, rigid bodies, Motive's timestamp (s)."""

    frame_number: int
    rigid_bodies: tuple[RigidBody, ...]
    timestamp_s: float = 0.0

    def body(self, body_id: int) -> RigidBody | None:
        for b in self.rigid_bodies:
            if b.id == body_id:
                return b
        return None


# ---------------------------------------------------------------------------- versions

def _version(version: Sequence[int]) -> tuple[int, int]:
    try:
        major, minor = int(version[0]), int(version[1])
    except (TypeError, ValueError, IndexError) as exc:
        raise ValueError(f"NatNet version must be (major, minor), got {version!r}") from exc
    if major < 3:
        raise ValueError(f"NatNet {major}.{minor} is not supported (only 3.x and 4.x)")
    return major, minor


def _sized(major: int, minor: int) -> bool:
    """Section byte sizes follow every count from NatNet 4.1 on."""
    return (major, minor) >= (4, 1)


def _suffix_struct(major: int, minor: int) -> struct.Struct:
    # timecode, sub-timecode, timestamp, 3 hi-res stamps, [precision s, fraction], params
    return struct.Struct("<IId3Q" + ("II" if _sized(major, minor) else "") + "h")


# ---------------------------------------------------------------------------- parser

class _Reader:
    """Bounds-checked little-endian reader over one payload; every failure is ValueError."""

    def __init__(self, data: memoryview, start: int, end: int, where: str):
        self.data, self.pos, self.end, self.where = data, start, end, where

    @property
    def left(self) -> int:
        return self.end - self.pos

    def need(self, n: int, what: str) -> None:
        if n > self.left:
            raise ValueError(f"truncated NatNet frame ({self.where}): {what} needs {n} bytes "
                             f"at offset {self.pos}, only {self.left} left")

    def unpack(self, st: struct.Struct, what: str) -> tuple:
        self.need(st.size, what)
        out = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return out

    def i32(self, what: str) -> int:
        return self.unpack(_I32, what)[0]

    def skip(self, n: int, what: str) -> None:
        self.need(n, what)
        self.pos += n

    def count(self, what: str, min_item_bytes: int) -> int:
        n = self.i32(f"{what} count")
        if n < 0:
            raise ValueError(f"malformed NatNet frame ({self.where}): negative {what} count {n}")
        if n * min_item_bytes > self.left:
            raise ValueError(f"malformed NatNet frame ({self.where}): {n} {what} need at least "
                             f"{n * min_item_bytes} bytes, only {self.left} left")
        return n

    def cstring(self, what: str) -> bytes:
        stop = bytes(self.data[self.pos:self.end]).find(b"\0")
        if stop < 0:
            raise ValueError(f"truncated NatNet frame ({self.where}): {what} has no NUL terminator")
        out = bytes(self.data[self.pos:self.pos + stop])
        self.pos += stop + 1
        return out


def _section(r: _Reader, name: str, min_item_bytes: int, sized: bool, parse_items, skip: bool):
    """Read one section: count, [byte size], items. Returns what parse_items returns."""
    n = r.count(name, min_item_bytes)
    if not sized:
        return parse_items(r, n)
    size = r.i32(f"{name} byte size")
    if size < 0 or size > r.left:
        raise ValueError(f"malformed NatNet frame ({r.where}): {name} section declares {size} "
                         f"bytes, {r.left} left")
    if n * min_item_bytes > size:
        raise ValueError(f"malformed NatNet frame ({r.where}): {n} {name} do not fit in the "
                         f"declared {size} bytes")
    if skip:
        r.pos += size
        return None
    sub = _Reader(r.data, r.pos, r.pos + size, r.where)
    out = parse_items(sub, n)
    if sub.left:
        raise ValueError(f"malformed NatNet frame ({r.where}): {name} section declares {size} "
                         f"bytes, its contents take {size - sub.left}")
    r.pos += size
    return out


def _parse_marker_sets(r: _Reader, n: int):
    for _ in range(n):
        r.cstring("marker set name")
        m = r.count("markers", _XYZ.size)
        r.skip(m * _XYZ.size, "marker positions")
    return None


def _parse_xyz_list(r: _Reader, n: int):
    r.skip(n * _XYZ.size, "marker positions")
    return None


def _parse_rigid_bodies(r: _Reader, n: int) -> list[RigidBody]:
    bodies = []
    for _ in range(n):
        bid, x, y, z, qx, qy, qz, qw, err, params = r.unpack(_RIGID_BODY, "rigid body")
        bodies.append(RigidBody(bid, np.array([x, y, z]), np.array([qx, qy, qz, qw]),
                                bool(params & 0x01), float(err)))
    return bodies


def _parse_skeletons(r: _Reader, n: int):
    for _ in range(n):
        r.i32("skeleton id")
        m = r.count("skeleton rigid bodies", RIGID_BODY_BYTES)
        r.skip(m * RIGID_BODY_BYTES, "skeleton rigid bodies")
    return None


def _parse_labeled(r: _Reader, n: int):
    r.skip(n * LABELED_MARKER_BYTES, "labelled markers")
    return None


def _parse_channels(r: _Reader, n: int):
    """Force plates and devices: per item int32 id, int32 channels, per channel n floats."""
    for _ in range(n):
        r.i32("id")
        channels = r.count("channels", 4)
        for _ in range(channels):
            frames = r.count("channel frames", 4)
            r.skip(4 * frames, "channel values")
    return None


def parse_frame(packet: bytes, version: Sequence[int] = DEFAULT_VERSION) -> Frame:
    """Parse one whole NatNet datagram (message header included) into a :class:`Frame`.

    Raises ``ValueError`` for anything but a complete, self-consistent frame of data
    (message id 7) of the given NatNet ``version`` (major, minor).
    """
    major, minor = _version(version)
    where = f"NatNet {major}.{minor}"
    if not isinstance(packet, (bytes, bytearray, memoryview)):
        raise TypeError(f"parse_frame needs bytes, got {type(packet).__name__}")
    data = memoryview(packet).cast("B")
    if data.nbytes < _HEADER.size:
        raise ValueError(f"NatNet packet too short: {data.nbytes} bytes, the header alone is 4")
    message_id, size = _HEADER.unpack_from(data, 0)
    if message_id != NAT_FRAMEOFDATA:
        raise ValueError(f"NatNet message id {message_id} is not a frame of data "
                         f"(id {NAT_FRAMEOFDATA})")
    if size != data.nbytes - _HEADER.size:
        kind = "truncated" if size > data.nbytes - _HEADER.size else "oversized"
        raise ValueError(f"{kind} NatNet packet: header declares a {size}-byte payload, the "
                         f"datagram carries {data.nbytes - _HEADER.size}")
    sized = _sized(major, minor)
    r = _Reader(data, _HEADER.size, data.nbytes, where)
    frame_number = r.i32("frame number")
    _section(r, "marker sets", 5, sized, _parse_marker_sets, skip=sized)
    _section(r, "legacy markers", _XYZ.size, sized, _parse_xyz_list, skip=sized)
    bodies = _section(r, "rigid bodies", RIGID_BODY_BYTES, sized, _parse_rigid_bodies,
                      skip=False)
    _section(r, "skeletons", 8, sized, _parse_skeletons, skip=sized)
    if sized:
        _section(r, "assets", 0, True, None, skip=True)
    _section(r, "labelled markers", LABELED_MARKER_BYTES, sized, _parse_labeled, skip=sized)
    _section(r, "force plates", 8, sized, _parse_channels, skip=sized)
    _section(r, "devices", 8, sized, _parse_channels, skip=sized)
    suffix = r.unpack(_suffix_struct(major, minor), "frame suffix")
    if r.left:
        raise ValueError(f"malformed NatNet frame ({where}): {r.left} unexpected bytes after "
                         f"the frame suffix (is the stream really NatNet {major}.{minor}?)")
    timestamp = float(suffix[2])
    return Frame(int(frame_number), tuple(bodies), timestamp)


# ---------------------------------------------------------------------------- packer

def _pack_section(count: int, body: bytes, sized: bool) -> bytes:
    return _I32.pack(count) + (_I32.pack(len(body)) if sized else b"") + body


def pack_frame(frame_number: int, bodies: Iterable[RigidBody], version: Sequence[int] = DEFAULT_VERSION,
               timestamp_s: float = 0.0, *, marker_sets: Mapping[str, np.ndarray] | None = None,
               unlabeled_markers: np.ndarray | None = None,
               labeled_markers: Sequence[tuple[int, Sequence[float], float]] | None = None) -> bytes:
    """One NatNet frame-of-data datagram (header included) that :func:`parse_frame` reads.

    Skeleton, asset (4.1+), force plate and device sections are written empty; marker
    sets (name -> (N, 3)), legacy markers (N, 3) and labelled markers (id, xyz, size)
    are optional, so tests can make the parser skip real content.
    """
    major, minor = _version(version)
    sized = _sized(major, minor)
    parts = [_I32.pack(int(frame_number))]
    sets = b""
    for name, xyz in (marker_sets or {}).items():
        xyz = np.asarray(xyz, dtype="<f4").reshape(-1, 3)
        sets += name.encode() + b"\0" + _I32.pack(len(xyz)) + xyz.tobytes()
    parts.append(_pack_section(len(marker_sets or {}), sets, sized))
    legacy = np.asarray(unlabeled_markers if unlabeled_markers is not None else np.zeros((0, 3)),
                        dtype="<f4").reshape(-1, 3)
    parts.append(_pack_section(len(legacy), legacy.tobytes(), sized))
    bodies = list(bodies)
    rb = b"".join(_RIGID_BODY.pack(int(b.id), *map(float, b.position), *map(float, b.quaternion),
                                   float(b.mean_error), 1 if b.tracking_valid else 0) for b in bodies)
    parts.append(_pack_section(len(bodies), rb, sized))
    parts.append(_pack_section(0, b"", sized))  # skeletons
    if sized:
        parts.append(_pack_section(0, b"", sized))  # assets
    labeled = list(labeled_markers or [])
    lm = b"".join(_LABELED_MARKER.pack(int(i), *map(float, xyz), float(s), 0, 0.0) for i, xyz, s in labeled)
    parts.append(_pack_section(len(labeled), lm, sized))
    parts.append(_pack_section(0, b"", sized))  # force plates
    parts.append(_pack_section(0, b"", sized))  # devices
    suffix = _suffix_struct(major, minor)
    parts.append(suffix.pack(0, 0, float(timestamp_s), *([0] * (5 if sized else 3)), 0))
    payload = b"".join(parts)
    if len(payload) > MAX_PAYLOAD:
        raise ValueError(f"NatNet payload of {len(payload)} bytes exceeds {MAX_PAYLOAD}")
    return _HEADER.pack(NAT_FRAMEOFDATA, len(payload)) + payload


def pack_message(message_id: int, payload: bytes = b"") -> bytes:
    """Any NatNet message: uint16 id, uint16 size, payload (connect, keep-alive, ...)."""
    return _HEADER.pack(int(message_id), len(payload)) + bytes(payload)


# ---------------------------------------------------------------------------- poses

def planar_poses(positions: np.ndarray, quaternions: np.ndarray, up_axis: str = "y",
                 yaw_offset_rad: float = 0.0) -> np.ndarray:
    """(N, 3) x, y, yaw on the testbed's ground frame from positions (N, 3) and quaternions
    (N, 4, qx qy qz qw); see the module docstring for the axis mapping. A zero or
    non-finite quaternion gives a NaN pose."""
    p = np.asarray(positions, dtype=float).reshape(-1, 3)
    q = np.asarray(quaternions, dtype=float).reshape(-1, 4)
    qx, qy, qz, qw = q.T
    n2 = np.sum(q * q, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        s = 2.0 / n2
        r00 = 1.0 - s * (qy * qy + qz * qz)  # body x axis in Motive's frame
        r10 = s * (qx * qy + qw * qz)
        r20 = s * (qx * qz - qw * qy)
    axis = up_axis.lower()
    if axis == "y":
        x, y, yaw = p[:, 0], -p[:, 2], np.arctan2(-r20, r00)
    elif axis == "z":
        x, y, yaw = p[:, 0], p[:, 1], np.arctan2(r10, r00)
    else:
        raise ValueError(f"up_axis must be 'y' (Motive's default) or 'z', got {up_axis!r}")
    yaw = np.mod(yaw + yaw_offset_rad + np.pi, 2 * np.pi) - np.pi
    out = np.column_stack([x, y, yaw])
    bad = ~(np.isfinite(n2) & (n2 > 1e-12)) | ~np.all(np.isfinite(p), axis=1)
    out[bad] = np.nan
    return out


def planar_pose(body: RigidBody, up_axis: str = "y", yaw_offset_rad: float = 0.0) -> tuple[float, float, float]:
    """(x, y, yaw) of one rigid body on the testbed's ground frame."""
    x, y, yaw = planar_poses(body.position, body.quaternion, up_axis, yaw_offset_rad)[0]
    return float(x), float(y), float(yaw)


def body_from_planar(body_id: int, x: float, y: float, yaw: float, up_axis: str = "y",
                     height_m: float = 0.0, tracking_valid: bool = True) -> RigidBody:
    """Inverse of :func:`planar_pose` (for the twin and tests): a rigid body at (x, y, yaw)."""
    c, s = math.cos(yaw / 2), math.sin(yaw / 2)
    if up_axis.lower() == "y":
        return RigidBody(body_id, np.array([x, height_m, -y]), np.array([0.0, s, 0.0, c]), tracking_valid)
    if up_axis.lower() == "z":
        return RigidBody(body_id, np.array([x, y, height_m]), np.array([0.0, 0.0, s, c]), tracking_valid)
    raise ValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}")


# ---------------------------------------------------------------------------- client

@dataclass
class NatNetStats:
    """Counters of a client (all since it started)."""

    packets: int = 0
    frames: int = 0
    bad_packets: int = 0
    other_messages: int = 0
    out_of_order: int = 0
    missed_frames: int = 0
    untracked_bodies: int = 0
    last_error: str = ""
    last_frame_number: int | None = None


class NatNetClient:
    """Receives NatNet frames over UDP and keeps the latest planar pose per rigid body.

    Multicast (Motive's default): joins ``multicast_group`` on ``interface`` and listens on
    ``data_port``. Unicast: binds ``(interface, data_port)``; when ``server_address`` is
    given it also sends a connect request and keep-alives to the server's command port
    from the same socket (unverified against a live Motive; frames arriving on the socket
    are read either way). ``data_port=0`` picks a free port (tests; see ``address``).

    ``start=True`` runs a daemon receive thread; ``start=False`` leaves the socket
    non-blocking and the caller drains it with :meth:`poll`. Bad packets are counted
    (``stats.bad_packets``, ``stats.last_error``) and skipped, never raised. A frame whose
    number is not newer than the last one (within ``restart_window`` frames) is counted
    as out of order and dropped; a bigger jump back is taken as a Motive restart.
    Bodies whose tracking is not valid keep their previous pose (and its age).
    """

    def __init__(self, multicast_group: str = DEFAULT_MULTICAST_GROUP, data_port: int = DEFAULT_DATA_PORT,
                 interface: str = "0.0.0.0", unicast: bool = False, version: Sequence[int] = DEFAULT_VERSION,
                 *, up_axis: str = "y", yaw_offset_rad: float = 0.0, server_address: str | None = None,
                 command_port: int = DEFAULT_COMMAND_PORT, start: bool = True, restart_window: int = 1000,
                 keepalive_s: float = 1.0):
        self.version = _version(version)
        if up_axis.lower() not in ("y", "z"):
            raise ValueError(f"up_axis must be 'y' or 'z', got {up_axis!r}")
        self.up_axis, self.yaw_offset_rad = up_axis.lower(), float(yaw_offset_rad)
        self.unicast, self.multicast_group = bool(unicast), multicast_group
        self.restart_window = int(restart_window)
        self.stats = NatNetStats()
        self._lock = threading.Lock()
        self._latest: dict[int, tuple[np.ndarray, float]] = {}
        self._closed = False
        self._server = (server_address, int(command_port)) if server_address else None
        self._keepalive_s, self._last_keepalive = float(keepalive_s), -math.inf
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
        try:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            except OSError:
                pass
            if self.unicast:
                self._sock.bind((interface, int(data_port)))
            else:
                self._sock.bind(("", int(data_port)))
                iface = socket.INADDR_ANY if interface in ("", "0.0.0.0") else None
                mreq = socket.inet_aton(multicast_group) + (
                    struct.pack("!I", iface) if iface is not None else socket.inet_aton(interface))
                self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
        except OSError as exc:
            self._sock.close()
            mode = "unicast" if self.unicast else f"multicast group {multicast_group}"
            raise OSError(f"NatNet client cannot listen on {interface}:{data_port} ({mode}): {exc}") from exc
        self._thread: threading.Thread | None = None
        self._keepalive()  # unicast with a server: the connect request
        if start:
            self._sock.settimeout(0.05)
            self._thread = threading.Thread(target=self._run, name="natnet-receive", daemon=True)
            self._thread.start()
        else:
            self._sock.setblocking(False)

    @property
    def address(self) -> tuple[str, int]:
        """The (host, port) the data socket is bound to."""
        return self._sock.getsockname()

    # -- receiving
    def _keepalive(self) -> None:
        if self._server is None:
            return
        now = time.monotonic()
        if now - self._last_keepalive < self._keepalive_s:
            return
        first = self._last_keepalive == -math.inf
        self._last_keepalive = now
        msg = pack_message(NAT_CONNECT, b"Ping\0") if first else pack_message(NAT_KEEPALIVE)
        try:
            self._sock.sendto(msg, self._server)
        except OSError as exc:
            self.stats.last_error = f"NatNet keep-alive to {self._server[0]}:{self._server[1]} failed: {exc}"

    def _run(self) -> None:
        while not self._closed:
            try:
                packet, _ = self._sock.recvfrom(65536)
            except (socket.timeout, BlockingIOError):
                self._keepalive()
                continue
            except OSError:
                if self._closed:
                    return
                time.sleep(0.01)
                continue
            self.handle_packet(packet, time.monotonic())
            self._keepalive()

    def poll(self, max_packets: int = 1000) -> int:
        """Drain waiting datagrams (when no thread runs); returns how many were read."""
        if self._thread is not None:
            raise RuntimeError("poll() is for a client made with start=False")
        n = 0
        while n < max_packets:
            try:
                packet, _ = self._sock.recvfrom(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                self.stats.last_error = f"NatNet receive failed: {exc}"
                break
            self.handle_packet(packet, time.monotonic())
            n += 1
        self._keepalive()
        return n

    def handle_packet(self, packet: bytes, arrival_s: float) -> Frame | None:
        """Process one datagram (public so a twin can inject frames without a socket)."""
        with self._lock:
            st = self.stats
            st.packets += 1
            if len(packet) >= 4:
                message_id, size = _HEADER.unpack_from(packet, 0)
                if message_id in OTHER_MESSAGE_IDS and size == len(packet) - _HEADER.size:
                    st.other_messages += 1  # server info, model definitions, replies: not ours
                    return None
            try:
                frame = parse_frame(packet, self.version)
            except ValueError as exc:
                st.bad_packets += 1
                st.last_error = str(exc)
                return None
            last = st.last_frame_number
            if last is not None and last - self.restart_window < frame.frame_number <= last:
                st.out_of_order += 1
                return None
            if last is not None and last < frame.frame_number <= last + self.restart_window:
                st.missed_frames += frame.frame_number - last - 1
            st.last_frame_number = frame.frame_number
            st.frames += 1
            for body in frame.rigid_bodies:
                if not body.tracking_valid:
                    st.untracked_bodies += 1
                    continue
                pose = planar_poses(body.position, body.quaternion, self.up_axis, self.yaw_offset_rad)[0]
                if np.all(np.isfinite(pose)):
                    self._latest[body.id] = (pose, arrival_s)
                else:
                    st.untracked_bodies += 1
            return frame

    # -- reading
    def latest_poses(self, ids: Sequence[int], now_s: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Poses (M, 3) x, y, yaw and ages (M,) in seconds of the given rigid body ids.
        An id never seen (or never tracked) gives a NaN row and an infinite age."""
        now = time.monotonic() if now_s is None else now_s
        poses = np.full((len(ids), 3), np.nan)
        ages = np.full(len(ids), np.inf)
        with self._lock:
            for k, i in enumerate(ids):
                entry = self._latest.get(int(i))
                if entry is not None:
                    poses[k], ages[k] = entry[0], max(0.0, now - entry[1])
        return poses, ages

    def seen_ids(self) -> list[int]:
        with self._lock:
            return sorted(self._latest)

    def close(self) -> None:
        self._closed = True
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self._sock.close()

    def __enter__(self) -> "NatNetClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()
