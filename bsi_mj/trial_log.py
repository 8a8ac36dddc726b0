"""The trial log: one HDF5 file per run, appended every control tick, read by report/render.

Format (``DIR/trial.h5``, format ``bsi-mj-trial-log`` version 1):

* root attributes: ``format``, ``version``, ``meta`` (JSON: map, robots, user, plant,
  seed, rates...), ``codes`` (JSON: the code tables below), and after a clean close
  ``final`` (JSON: how the run ended). A log without ``final`` was cut off (killed).
* one group per *stream*; a stream is a set of datasets ("columns") of equal length,
  the first axis being rows, chunked and resizable. Every stream has ``time_s`` (f8).
  Integer columns that hold codes carry a ``codes`` attribute naming them.

The writer buffers rows in memory and writes them in chunks at least once per second of
run time (and of wall time), then flushes the file. It writes in HDF5's SWMR mode
(single writer, multiple readers): the file on disk is consistent after every flush, so a
reader can follow a live run, and a run killed with SIGKILL keeps every row up to its last
flush. Such a file still carries HDF5's "open for writing" flag: :func:`read_log` opens it
anyway (SWMR read); for other tools clear the flag with :func:`clear_open_flag` or
``h5clear -s trial.h5`` (``hdf5-tools``). Open a log with h5py, h5dump, HDFView, or
``read_log``.
"""
from __future__ import annotations

import json
import math
import struct
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bsi_mj.errors import UsageError

FORMAT = "bsi-mj-trial-log"
VERSION = 1
LOG_NAME = "trial.h5"
_SIGNATURE = b"\x89HDF\r\n\x1a\n"
# HDF5 1.10 object formats: the oldest that allows SWMR, readable by HDF5 >= 1.10 tools.
_LIBVER = ("v110", "v110")

#: Code tables: integer code = index in the tuple; -1 = none / not known.
CODES: dict[str, tuple[str, ...]] = {
    "thoughts": ("aggregate", "disperse"),
    "commands": ("forward", "backward", "left", "right"),
    "directions": ("left", "right", "up", "down"),
    "eye_kinds": ("saccade", "blink", "unintended"),
    "collision_kinds": ("robot-robot", "robot-wall"),
}
#: Which code table each coded column uses (by column name, in any stream).
CODED_COLUMNS = {
    "thought_decoded": "thoughts", "thought_true": "thoughts", "cue": "thoughts",
    "command_decoded": "commands", "command_true": "commands",
    "direction": "directions", "kind": None,  # ``kind`` depends on the stream
}
_STREAM_KIND_CODES = {"eye_truth": "eye_kinds", "collisions": "collision_kinds"}


def code(table: str, name: str | None) -> int:
    """The integer code of ``name`` in a code table (-1 for None / empty)."""
    if name is None or name == "":
        return -1
    return CODES[table].index(name)


def names(table: str, codes: np.ndarray) -> list[str | None]:
    """Names for an array of codes (None where the code is -1 or out of range)."""
    labels = CODES[table]
    return [labels[c] if 0 <= c < len(labels) else None for c in np.asarray(codes).tolist()]


class LogError(UsageError, ValueError):
    """A trial log that is missing, not a log, or damaged: one line naming problem and fix."""


ColumnSpec = tuple[tuple[int, ...], str]


def standard_streams(n_robots: int, n_channels: int = 14, n_metrics: int = 3) -> dict[str, dict[str, ColumnSpec]]:
    """The streams a mission run writes (simulation and hardware alike)."""
    m = int(n_robots)
    return {
        "ticks": {
            "time_s": ((), "f8"),
            "leg": ((), "i1"),
            "thought_decoded": ((), "i1"),
            "p_aggregate": ((), "f4"),  # NaN where no posterior (scripted user)
            "command_decoded": ((), "i1"),
            "thought_true": ((), "i1"),
            "command_true": ((), "i1"),
            "a_m2_s": ((), "f8"),
            "b_m3_s": ((), "f8"),
            "drift_m_s": ((2,), "f4"),
            "safety_active": ((), "i4"),
            "poses": ((m, 3), "f4"),  # x, y (m), yaw (rad)
            "wheel_speeds_rad_s": ((m, 2), "f4"),  # left, right
        },
        "eeg": {"time_s": ((), "f8"), "uV": ((n_channels,), "f4")},
        "metrics": {"time_s": ((), "f8"), "values": ((n_metrics,), "f4")},  # NaN = null
        "eye_truth": {"time_s": ((), "f8"), "kind": ((), "i1"), "direction": ((), "i1")},
        "eye_decoded": {"time_s": ((), "f8"), "direction": ((), "i1")},
        "calibration_metrics": {"time_s": ((), "f8"), "values": ((n_metrics,), "f4"), "cue": ((), "i1")},
        "collisions": {"time_s": ((), "f8"), "kind": ((), "i1"), "a": ((), "i4"), "b": ((), "i4")},
    }


def _fill_value(dtype: np.dtype):
    return np.nan if dtype.kind == "f" else -1


class _StreamBuffer:
    """Rows of one stream waiting to be written: one preallocated array per column."""

    __slots__ = ("name", "columns", "tails", "arrays", "n", "written")

    def __init__(self, name: str, columns: Mapping[str, ColumnSpec], capacity: int) -> None:
        self.name = name
        self.columns = list(columns)
        self.tails = {c: tuple(int(s) for s in spec[0]) for c, spec in columns.items()}
        self.arrays = {c: np.empty((capacity,) + self.tails[c], dtype=np.dtype(spec[1]))
                       for c, spec in columns.items()}
        self.n = 0
        self.written = 0

    def grow(self, needed: int) -> None:
        capacity = len(next(iter(self.arrays.values())))
        new = max(needed, 2 * capacity)
        for c, old in self.arrays.items():
            arr = np.empty((new,) + old.shape[1:], dtype=old.dtype)
            arr[: self.n] = old[: self.n]
            self.arrays[c] = arr


class TrialLogWriter:
    """Write a trial log as the run goes.

    ``streams`` maps stream name -> column name -> (shape of one row, dtype); every stream
    needs a ``time_s`` column. ``append(stream, **columns)`` takes n rows of each column
    (n may be 0) or a single row without the leading axis (a scalar for a ``()`` column);
    columns left out are filled with NaN (floats) or -1 (ints). Rows are written and the
    file flushed once ``flush_every_s`` of run time (the largest ``time_s`` appended) or
    of wall time has passed since the last flush, on :meth:`flush` and on :meth:`close`.
    """

    def __init__(self, path: str | Path, meta: Mapping, streams: Mapping[str, Mapping[str, ColumnSpec]],
                 *, flush_every_s: float = 1.0, flush_every_wall_s: float = 1.0,
                 compression: str | None = None) -> None:
        import h5py

        self.path = Path(path)
        for name, columns in streams.items():
            if "time_s" not in columns:
                raise ValueError(f"stream '{name}' needs a 'time_s' column")
        self._flush_every_s = float(flush_every_s)
        self._flush_every_wall_s = float(flush_every_wall_s)
        self._file = h5py.File(self.path, "w", libver=_LIBVER)
        f = self._file
        f.attrs["format"] = FORMAT
        f.attrs["version"] = VERSION
        f.attrs["meta"] = json.dumps(dict(meta), default=json_default)
        f.attrs["codes"] = json.dumps({k: list(v) for k, v in CODES.items()})
        self._datasets: dict[str, dict[str, object]] = {}
        self._buffers: dict[str, _StreamBuffer] = {}
        for name, columns in streams.items():
            group = f.create_group(name)
            # time_s last: a reader that sees a row's time sees the rest of the row too.
            order = [c for c in columns if c != "time_s"] + ["time_s"]
            ordered = {c: columns[c] for c in order}
            self._datasets[name] = {}
            max_rows = 1
            for col, (tail, dtype) in ordered.items():
                tail = tuple(int(s) for s in tail)
                dt = np.dtype(dtype)
                row_bytes = max(1, dt.itemsize * math.prod(tail))
                rows = int(min(4096, max(16, (64 * 1024) // row_bytes)))
                max_rows = max(max_rows, rows)
                ds = group.create_dataset(col, shape=(0,) + tail, maxshape=(None,) + tail, chunks=(rows,) + tail,
                                          dtype=dt, compression=compression,
                                          shuffle=compression is not None, fillvalue=_fill_value(dt))
                table = _STREAM_KIND_CODES.get(name) if col == "kind" else CODED_COLUMNS.get(col)
                if table:
                    ds.attrs["codes"] = ",".join(CODES[table])
                self._datasets[name][col] = ds
            self._buffers[name] = _StreamBuffer(name, ordered, capacity=64)
        f.swmr_mode = True  # from here on the file is consistent on disk after each flush
        self._last_flush_time_s = -math.inf
        self._last_flush_wall = time.monotonic()
        self._max_time_s = -math.inf
        self._closed = False

    # -- writing ---------------------------------------------------------------------------------

    def append(self, stream: str, **columns) -> None:
        """Append rows to a stream (see the class docstring)."""
        buf = self._buffers[stream]
        first = columns.get("time_s")
        if first is None:
            raise ValueError(f"append to '{stream}' needs time_s")
        t = np.asarray(first, dtype=np.float64)
        n = 1 if t.ndim == 0 else len(t)
        if n == 0:
            return
        if buf.n + n > len(buf.arrays["time_s"]):
            buf.grow(buf.n + n)
        i, j = buf.n, buf.n + n
        tails = buf.tails
        for col, value in columns.items():
            arr = buf.arrays.get(col)
            if arr is None:
                raise ValueError(f"stream '{stream}' has no column '{col}' (has {', '.join(buf.columns)})")
            value = np.asarray(value)
            if value.ndim == len(tails[col]):
                arr[i:j] = value  # one row (or the same value for every row)
            else:
                if len(value) != n:
                    raise ValueError(f"stream '{stream}': column '{col}' has {len(value)} rows, time_s has {n}")
                arr[i:j] = value
        if len(columns) < len(buf.columns):
            for col in buf.columns:
                if col not in columns:
                    arr = buf.arrays[col]
                    arr[i:j] = _fill_value(arr.dtype)
        buf.n = j
        last = float(t) if t.ndim == 0 else float(t[-1])
        if last > self._max_time_s:
            self._max_time_s = last
        if (self._max_time_s - self._last_flush_time_s >= self._flush_every_s
                or time.monotonic() - self._last_flush_wall >= self._flush_every_wall_s):
            self.flush()

    def flush(self) -> None:
        """Write all buffered rows and flush the file (consistent on disk afterwards)."""
        if self._closed:
            return
        for name, buf in self._buffers.items():
            n = buf.n
            if n == 0:
                continue
            start = buf.written
            for col, ds in self._datasets[name].items():
                _write_rows(ds, start, buf.arrays[col][:n])
            buf.written = start + n
            buf.n = 0
        self._file.flush()
        self._last_flush_time_s = self._max_time_s
        self._last_flush_wall = time.monotonic()

    def rows_written(self, stream: str) -> int:
        """Rows of ``stream`` on disk (as of the last flush)."""
        return self._buffers[stream].written

    def close(self, final: Mapping | None = None) -> None:
        """Flush, close, and (if given) store ``final`` (how the run ended) as JSON."""
        if self._closed:
            return
        try:
            self.flush()
        finally:
            self._closed = True
            self._file.close()
        import h5py

        with h5py.File(self.path, "r+", libver=_LIBVER) as f:
            f.attrs["final"] = json.dumps(dict(final or {}), default=json_default)

    def __enter__(self) -> TrialLogWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        self.close({"closed_by": "exception", "error": repr(exc)} if exc is not None else None)


def _write_rows(ds, start: int, rows: np.ndarray) -> None:
    """Grow ``ds`` and write ``rows`` at ``start`` (low-level h5py: half the cost of ds[a:b] = rows)."""
    import h5py

    ds.resize(start + len(rows), axis=0)
    file_space = ds.id.get_space()
    file_space.select_hyperslab((start,) + (0,) * (rows.ndim - 1), rows.shape)
    ds.id.write(h5py.h5s.create_simple(rows.shape), file_space, np.ascontiguousarray(rows))


def json_default(value):
    """JSON for numpy scalars and arrays and paths (meta, summaries)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, Path):
        return str(value)
    raise TypeError(f"cannot store {type(value).__name__} as JSON")


# -- reading ---------------------------------------------------------------------------------------


@dataclass
class TrialLog:
    """A trial log in memory: ``meta``, ``streams[name][column]`` arrays, ``final`` (None if cut off)."""

    path: Path
    meta: dict
    streams: dict[str, dict[str, np.ndarray]]
    codes: dict[str, tuple[str, ...]] = field(default_factory=lambda: dict(CODES))
    final: dict | None = None
    version: int = VERSION

    @property
    def complete(self) -> bool:
        """True when the writer closed the log (False: killed or still running)."""
        return self.final is not None

    def rows(self, stream: str) -> int:
        s = self.streams.get(stream)
        return 0 if not s else len(s["time_s"])

    def has(self, stream: str) -> bool:
        """True when the stream exists and holds at least one row."""
        return self.rows(stream) > 0

    @property
    def ticks(self) -> dict[str, np.ndarray]:
        return self.streams.get("ticks", {})

    @property
    def n_robots(self) -> int:
        poses = self.ticks.get("poses")
        return int(poses.shape[1]) if poses is not None else int(self.meta.get("robots", 0))

    def has_posterior(self) -> bool:
        p = self.ticks.get("p_aggregate")
        return p is not None and len(p) > 0 and bool(np.isfinite(p).any())


def _superblock(path: Path) -> tuple[int, int] | None:
    """(consistency flags, stored end-of-file address) of a version 2/3 superblock at 0, else None."""
    with open(path, "rb") as fh:
        head = fh.read(12 + 3 * 8)
    if len(head) < 12 or head[:8] != _SIGNATURE or head[8] not in (2, 3) or head[9] not in (4, 8):
        return None
    so = head[9]
    if len(head) < 12 + 3 * so:
        return None
    eof = int.from_bytes(head[12 + 2 * so:12 + 3 * so], "little")
    return head[11], eof


def _open_for_reading(path: Path):
    import h5py

    block = _superblock(path)
    if block is None or block[0] == 0:
        return h5py.File(path, "r")  # closed cleanly: HDF5's own checks (truncation...) apply
    # "Open for writing": a live or a killed writer. Only SWMR read opens it, and SWMR read
    # skips HDF5's truncation check (and would retry a missing object for a long time).
    size = path.stat().st_size
    deadline = time.monotonic() + 0.5
    while size < block[1] and time.monotonic() < deadline:  # a live writer may be extending it
        time.sleep(0.05)
        size = path.stat().st_size
        block = _superblock(path) or block
    if size < block[1]:
        raise LogError(f"trial log {path} is truncated ({size} of {block[1]} bytes); "
                       "the file is damaged beyond repair, rerun the mission")
    return h5py.File(path, "r", swmr=True)


def read_log(path: str | Path) -> TrialLog:
    """Read a trial log (a file or a run folder holding ``trial.h5``); bad input raises LogError."""
    import h5py

    path = Path(path)
    if path.is_dir():
        path = path / LOG_NAME
    if not path.exists():
        raise LogError(f"no trial log at {path}; give a run folder written by 'bsi-mj run' (it holds {LOG_NAME})")
    if not path.is_file():
        raise LogError(f"{path} is not a file; give a run folder that holds {LOG_NAME}")
    try:
        if not h5py.is_hdf5(str(path)):
            raise LogError(f"{path} is not an HDF5 file (empty, corrupt or not a trial log); "
                           "rerun the mission to write a new log")
        f = _open_for_reading(path)
    except LogError:
        raise
    except (OSError, RuntimeError, ValueError) as exc:
        raise LogError(f"cannot open trial log {path}: {_one_line(exc)}; "
                       "the file is damaged, rerun the mission") from None
    try:
        with f:
            fmt = _attr_str(f.attrs.get("format"))
            if fmt != FORMAT:
                raise LogError(f"{path} is an HDF5 file but not a bsi-mj trial log (format {fmt!r}); "
                               f"give the {LOG_NAME} of a run folder")
            version = int(f.attrs.get("version", -1))
            if version != VERSION:
                hint = "upgrade bsi-mj to read it" if version > VERSION else "rerun the mission to write a new log"
                raise LogError(f"{path}: trial log version {version}, this bsi-mj reads version {VERSION}; {hint}")
            try:
                meta = json.loads(_attr_str(f.attrs.get("meta", "{}")))
                tables = json.loads(_attr_str(f.attrs.get("codes", "{}")))
                codes = {k: tuple(v) for k, v in tables.items()} or dict(CODES)
                final = json.loads(_attr_str(f.attrs["final"])) if "final" in f.attrs else None
            except (json.JSONDecodeError, TypeError) as exc:
                raise LogError(f"{path}: damaged log attributes ({exc}); rerun the mission") from None
            streams: dict[str, dict[str, np.ndarray]] = {}
            for name, group in f.items():
                if not isinstance(group, h5py.Group):
                    continue
                datasets = {c: ds for c, ds in group.items() if isinstance(ds, h5py.Dataset)}
                if "time_s" not in datasets:
                    continue
                for ds in datasets.values():
                    ds.refresh()
                # Columns are resized one after another: a reader (or a kill) between two
                # resizes sees unequal lengths. Keep the rows every column has.
                n = min(ds.shape[0] for ds in datasets.values())
                streams[name] = {c: ds[:n] for c, ds in datasets.items()}
    except LogError:
        raise
    except (OSError, RuntimeError, KeyError, ValueError) as exc:
        raise LogError(f"cannot read trial log {path}: {_one_line(exc)}; the file is damaged "
                       "beyond repair, rerun the mission") from None
    return TrialLog(path=path, meta=meta, streams=streams, codes=codes, final=final, version=version)


def _attr_str(value) -> str | None:
    if isinstance(value, bytes):
        return value.decode("utf-8", "replace")
    if value is None:
        return None
    return str(value)


def _one_line(exc: BaseException) -> str:
    return " ".join(str(exc).split()) or type(exc).__name__


# -- killed logs -----------------------------------------------------------------------------------


def _rot(x: int, k: int) -> int:
    return ((x << k) | (x >> (32 - k))) & 0xFFFFFFFF


def _lookup3(data: bytes, initval: int = 0) -> int:
    """Bob Jenkins' lookup3 ``hashlittle``: HDF5's metadata checksum."""
    length = len(data)
    a = b = c = (0xDEADBEEF + length + initval) & 0xFFFFFFFF
    m = 0xFFFFFFFF
    i = 0
    while length - i > 12:
        a = (a + int.from_bytes(data[i:i + 4], "little")) & m
        b = (b + int.from_bytes(data[i + 4:i + 8], "little")) & m
        c = (c + int.from_bytes(data[i + 8:i + 12], "little")) & m
        a = (a - c) & m; a ^= _rot(c, 4); c = (c + b) & m  # noqa: E702
        b = (b - a) & m; b ^= _rot(a, 6); a = (a + c) & m  # noqa: E702
        c = (c - b) & m; c ^= _rot(b, 8); b = (b + a) & m  # noqa: E702
        a = (a - c) & m; a ^= _rot(c, 16); c = (c + b) & m  # noqa: E702
        b = (b - a) & m; b ^= _rot(a, 19); a = (a + c) & m  # noqa: E702
        c = (c - b) & m; c ^= _rot(b, 4); b = (b + a) & m  # noqa: E702
        i += 12
    tail = data[i:]
    if not tail:
        return c
    tail = tail + b"\0" * (12 - len(tail))
    a = (a + int.from_bytes(tail[0:4], "little")) & m
    b = (b + int.from_bytes(tail[4:8], "little")) & m
    c = (c + int.from_bytes(tail[8:12], "little")) & m
    c ^= b; c = (c - _rot(b, 14)) & m  # noqa: E702
    a ^= c; a = (a - _rot(c, 11)) & m  # noqa: E702
    b ^= a; b = (b - _rot(a, 25)) & m  # noqa: E702
    c ^= b; c = (c - _rot(b, 16)) & m  # noqa: E702
    a ^= c; a = (a - _rot(c, 4)) & m  # noqa: E702
    b ^= a; b = (b - _rot(a, 14)) & m  # noqa: E702
    c ^= b; c = (c - _rot(b, 24)) & m  # noqa: E702
    return c




def clear_open_flag(path: str | Path) -> bool:
    """Clear the "open for writing" flag a killed writer leaves (like ``h5clear -s``).

    Afterwards any HDF5 tool opens the file. Only for a log whose writer is gone (never
    while a run is writing it). Returns True if a flag was cleared.
    """
    path = Path(path)
    with open(path, "r+b") as fh:
        head = fh.read(8 + 4)
        if head[:8] != _SIGNATURE or head[8] not in (2, 3):
            raise LogError(f"{path}: not an HDF5 file with a version 2/3 superblock; cannot clear its flag")
        size_of_offsets = head[9]
        length = 12 + 4 * size_of_offsets  # up to the checksum
        fh.seek(0)
        block = bytearray(fh.read(length + 4))
        stored = struct.unpack("<I", bytes(block[length:length + 4]))[0]
        if _lookup3(bytes(block[:length])) != stored:
            raise LogError(f"{path}: superblock checksum mismatch; the file is damaged")
        if block[11] == 0:
            return False
        block[11] = 0
        block[length:length + 4] = struct.pack("<I", _lookup3(bytes(block[:length])))
        fh.seek(0)
        fh.write(bytes(block))
    return True


# -- summary ---------------------------------------------------------------------------------------


def spread_per_tick(poses: np.ndarray) -> np.ndarray:
    """Mean distance of the robots from their centroid at each tick (T,), m."""
    if len(poses) == 0:
        return np.zeros(0)
    xy = np.asarray(poses[:, :, :2], dtype=np.float64)
    return np.linalg.norm(xy - xy.mean(axis=1, keepdims=True), axis=2).mean(axis=1)


def summarize(log: TrialLog) -> dict:
    """Figures of a run computed from its log (the lead merges plant-only figures)."""
    ticks = log.ticks
    n = log.rows("ticks")
    out: dict = {"complete": log.complete, "control_ticks": n, "robots": log.n_robots}
    t = ticks.get("time_s", np.zeros(0))
    out["logged_time_s"] = float(t[-1]) if n else 0.0
    leg = ticks.get("leg", np.zeros(0, dtype=np.int8)).astype(int)
    if n and "poses" in ticks:
        spread = spread_per_tick(ticks["poses"])
        out["leg_spread_m"] = [float(spread[leg == k].mean()) if np.any(leg == k) else None for k in range(1, 5)]
        out["mean_spread_m"] = float(spread.mean())
    else:
        out["leg_spread_m"] = [None] * 4
        out["mean_spread_m"] = None
    out["legs_reached"] = int(leg.max()) if n else 0

    def accuracy(decoded: str, true: str) -> float | None:
        if decoded not in ticks or true not in ticks:
            return None
        d, tr = ticks[decoded].astype(int), ticks[true].astype(int)
        known = tr >= 0
        return float(np.mean(d[known] == tr[known])) if known.any() else None

    out["thought_accuracy"] = accuracy("thought_decoded", "thought_true")
    out["command_accuracy"] = accuracy("command_decoded", "command_true")
    if n and "thought_decoded" in ticks:
        dt = np.diff(t, append=t[-1] + (np.median(np.diff(t)) if n > 1 else 0.0))
        td = ticks["thought_decoded"].astype(int)
        out["thought_time_s"] = {name: float(dt[td == k].sum()) for k, name in enumerate(CODES["thoughts"])}
        out["thought_switches"] = int(np.count_nonzero(np.diff(td) != 0))
    if n and "command_decoded" in ticks:
        cd = ticks["command_decoded"].astype(int)
        out["command_ticks"] = {name: int(np.count_nonzero(cd == k)) for k, name in enumerate(CODES["commands"])}
    # Commands issued: decoded eye movements where logged, else each change to a new command.
    if log.has("eye_decoded"):
        out["commands_issued"] = log.rows("eye_decoded")
    elif n and "command_decoded" in ticks:
        cd = ticks["command_decoded"].astype(int)
        out["commands_issued"] = int(np.count_nonzero((cd >= 0) & (cd != np.concatenate([[-1], cd[:-1]]))))
    else:
        out["commands_issued"] = 0
    if n and "safety_active" in ticks:
        out["safety_active_share"] = float(np.mean(ticks["safety_active"] > 0))
    if log.has("eye_decoded"):
        d = log.streams["eye_decoded"]["direction"].astype(int)
        out["eye_commands_decoded"] = {name: int(np.count_nonzero(d == k))
                                       for k, name in enumerate(CODES["directions"])}
    if log.has("eye_truth"):
        k = log.streams["eye_truth"]["kind"].astype(int)
        out["eye_events_true"] = {name: int(np.count_nonzero(k == i)) for i, name in enumerate(CODES["eye_kinds"])}
    if "collisions" in log.streams:
        k = log.streams["collisions"]["kind"].astype(int)
        out["collisions"] = {name: int(np.count_nonzero(k == i)) for i, name in enumerate(CODES["collision_kinds"])}
    out["eeg_samples"] = log.rows("eeg")
    out["metric_samples"] = log.rows("metrics")
    if log.final is not None:
        out["final"] = log.final
    return out
