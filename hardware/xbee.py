"""XBee API frames for the host-side coordinator (REFERENCE.md, "XBee API frames").

A frame on the wire is

    0x7E, length (uint16 big-endian, of the frame data), frame data, checksum

with checksum = 0xFF - (sum of the frame data bytes & 0xFF). In API mode 2 ("escaped"),
every byte after the start byte that is 0x7E, 0x7D, 0x11 or 0x13 (length and checksum
included) is sent as 0x7D followed by the byte XOR 0x20; a bare 0x7E then only ever
starts a frame, which lets a reader resynchronise on it.

Frame data used here:
    0x10 Transmit Request: 0x10, frame id, 8-byte destination, 2-byte 16-bit address
         (0xFFFE = unknown), broadcast radius, options, payload (the 3pi command bytes)
    0x8B Transmit Status: 0x8B, frame id, 16-bit address, retry count, delivery status
         (0x00 = success), discovery status
    0x90 Receive Packet: 0x90, 8-byte source, 16-bit source, options, payload
"""
from __future__ import annotations

from dataclasses import dataclass

START = 0x7E
ESCAPE = 0x7D
XON = 0x11
XOFF = 0x13
ESCAPED_BYTES = frozenset({START, ESCAPE, XON, XOFF})
TRANSMIT_REQUEST = 0x10
TRANSMIT_STATUS = 0x8B
RECEIVE_PACKET = 0x90
BROADCAST64 = 0x000000000000FFFF
UNKNOWN16 = 0xFFFE
MAX_FRAME_DATA = 0xFFFF

DELIVERY_STATUS = {
    0x00: "success", 0x01: "MAC ACK failure", 0x02: "CCA failure", 0x15: "invalid destination endpoint",
    0x21: "network ACK failure", 0x22: "not joined to network", 0x23: "self-addressed",
    0x24: "address not found", 0x25: "route not found", 0x26: "broadcast source failed to hear a neighbour relay",
    0x2B: "invalid binding table index", 0x2C: "resource error", 0x2D: "attempted broadcast with APS transmission",
    0x2E: "attempted unicast with APS transmission, but EE=0", 0x32: "resource error", 0x74: "data payload too large",
}


def checksum(frame_data: bytes) -> int:
    """0xFF minus the low byte of the sum of the frame data."""
    return 0xFF - (sum(frame_data) & 0xFF)


def escape(raw: bytes) -> bytes:
    """API mode 2 escaping of bytes that follow the start byte."""
    out = bytearray()
    for b in raw:
        if b in ESCAPED_BYTES:
            out += bytes([ESCAPE, b ^ 0x20])
        else:
            out.append(b)
    return bytes(out)


def frame(frame_data: bytes, escaped: bool) -> bytes:
    """A whole API frame: start byte, length, frame data, checksum (escaped in mode 2)."""
    data = bytes(frame_data)
    if not 0 < len(data) <= MAX_FRAME_DATA:
        raise ValueError(f"XBee frame data must be 1..{MAX_FRAME_DATA} bytes, got {len(data)}")
    body = len(data).to_bytes(2, "big") + data + bytes([checksum(data)])
    return bytes([START]) + (escape(body) if escaped else body)


def transmit_request(dest64: int, payload: bytes, frame_id: int = 1, dest16: int = UNKNOWN16,
                     radius: int = 0, options: int = 0) -> bytes:
    """Frame data of a 0x10 Transmit Request (frame id 0 asks for no Transmit Status)."""
    if not 0 <= dest64 < 1 << 64:
        raise ValueError(f"64-bit address out of range: {dest64:#x}")
    if not 0 <= frame_id <= 0xFF or not 0 <= dest16 <= 0xFFFF or not 0 <= radius <= 0xFF \
            or not 0 <= options <= 0xFF:
        raise ValueError("frame id, radius and options are bytes and dest16 is 16 bits")
    return (bytes([TRANSMIT_REQUEST, frame_id]) + dest64.to_bytes(8, "big") + dest16.to_bytes(2, "big")
            + bytes([radius, options]) + bytes(payload))


@dataclass(frozen=True)
class TransmitStatus:
    frame_id: int
    dest16: int
    retries: int
    delivery_status: int
    discovery_status: int

    @property
    def ok(self) -> bool:
        return self.delivery_status == 0

    @property
    def description(self) -> str:
        return DELIVERY_STATUS.get(self.delivery_status, f"status {self.delivery_status:#04x}")


@dataclass(frozen=True)
class ReceivePacket:
    source64: int
    source16: int
    options: int
    payload: bytes


def parse_transmit_status(frame_data: bytes) -> TransmitStatus:
    """A 0x8B Transmit Status from its frame data (7 bytes)."""
    d = bytes(frame_data)
    if len(d) != 7 or d[0] != TRANSMIT_STATUS:
        raise ValueError(f"not a Transmit Status (0x8B, 7 bytes): {d.hex(' ')}")
    return TransmitStatus(d[1], int.from_bytes(d[2:4], "big"), d[4], d[5], d[6])


def parse_receive_packet(frame_data: bytes) -> ReceivePacket:
    """A 0x90 Receive Packet from its frame data (12 bytes + payload)."""
    d = bytes(frame_data)
    if len(d) < 12 or d[0] != RECEIVE_PACKET:
        raise ValueError(f"not a Receive Packet (0x90, >= 12 bytes): {d.hex(' ')}")
    return ReceivePacket(int.from_bytes(d[1:9], "big"), int.from_bytes(d[9:11], "big"), d[11], d[12:])


class FrameReader:
    """Incremental API frame parser: ``feed(bytes) -> [frame data, ...]``.

    Only frames with a correct checksum come out. Garbage between frames is skipped
    (``garbage_bytes``); a frame with a bad checksum, an impossible length or (mode 2) an
    invalid escape or a new start byte inside it is dropped and counted (``bad_frames``).
    Mode 1 cannot tell a data 0x7E from a start byte, so after a bad frame it rescans from
    the byte after that frame's start; mode 2 restarts at the next bare 0x7E.
    """

    def __init__(self, escaped: bool, max_frame_data: int = 1024):
        self.escaped = bool(escaped)
        self.max_frame_data = int(max_frame_data)
        self._buf = bytearray()  # mode 1: raw bytes from a start; mode 2: unescaped frame bytes
        self._in_frame = False
        self._pending_escape = False
        self.frames = 0
        self.bad_frames = 0
        self.garbage_bytes = 0

    def feed(self, data: bytes) -> list[bytes]:
        return self._feed_escaped(bytes(data)) if self.escaped else self._feed_plain(bytes(data))

    def reset(self) -> None:
        self._buf.clear()
        self._in_frame = self._pending_escape = False

    # -- API mode 1
    def _feed_plain(self, data: bytes) -> list[bytes]:
        buf = self._buf
        buf += data
        out = []
        while True:
            start = buf.find(START)
            if start < 0:
                self.garbage_bytes += len(buf)
                buf.clear()
                return out
            if start:
                self.garbage_bytes += start
                del buf[:start]
            if len(buf) < 3:
                return out
            length = int.from_bytes(buf[1:3], "big")
            if not 0 < length <= self.max_frame_data:
                self.bad_frames += 1
                del buf[:1]
                continue
            if len(buf) < length + 4:
                return out
            data_ = bytes(buf[3:3 + length])
            if buf[3 + length] == checksum(data_):
                out.append(data_)
                self.frames += 1
                del buf[:length + 4]
            else:
                self.bad_frames += 1
                del buf[:1]

    # -- API mode 2
    def _feed_escaped(self, data: bytes) -> list[bytes]:
        out = []
        buf = self._buf
        for b in data:
            if b == START:
                if self._in_frame and buf:
                    self.bad_frames += 1  # a new frame began before this one was complete
                buf.clear()
                self._in_frame, self._pending_escape = True, False
                continue
            if not self._in_frame:
                self.garbage_bytes += 1
                continue
            if self._pending_escape:
                self._pending_escape = False
                b ^= 0x20
                if b not in ESCAPED_BYTES:
                    self._drop()
                    continue
            elif b == ESCAPE:
                self._pending_escape = True
                continue
            buf.append(b)
            if len(buf) >= 2:
                length = int.from_bytes(buf[0:2], "big")
                if not 0 < length <= self.max_frame_data:
                    self._drop()
                    continue
                if len(buf) == length + 3:
                    data_ = bytes(buf[2:2 + length])
                    if buf[-1] == checksum(data_):
                        out.append(data_)
                        self.frames += 1
                    else:
                        self.bad_frames += 1
                    buf.clear()
                    self._in_frame = False
        return out

    def _drop(self) -> None:
        self.bad_frames += 1
        self._buf.clear()
        self._in_frame = self._pending_escape = False
