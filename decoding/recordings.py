"""Recordings on disk: CSV (EEG, metrics, eye events, ground truth) and EDF EEG, validated.

CSV files have a header. EEG: ``time`` in seconds and one column per channel label in
uV (other columns are ignored). Metrics: ``time,engagement,meditation,excitement`` and,
for calibration, ``cue`` (``aggregate`` or ``disperse``). Missing values (empty, ``null``,
``nan``, ``None``) read as NaN: the decoders treat them as gaps and count them.

Validation refuses, with a RecordingError naming the problem and the fix: missing
files, columns or channels; non-numeric values; times that are NaN, duplicated or go
backwards; a required EEG channel that is entirely missing or constant (a flat line is
a disconnected electrode, and decoding it would silently report "no eye movements").
Time jumps (gaps in the recording) are counted, not refused.
"""
from __future__ import annotations

import csv
import io
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from decoding.channels import EOG_CHANNELS, EPOC_CHANNELS, METRICS, THOUGHTS
from decoding.errors import RecordingError
from decoding.synthetic import EyeTruth

_MISSING = {"", "null", "nan", "none", "na"}

#: A required channel whose standard deviation is below this (uV) is flat.
FLAT_UV = 1e-3


@dataclass
class EEGRecording:
    times_s: np.ndarray
    data_uV: np.ndarray          # (n, channels)
    channels: tuple[str, ...]
    fs_hz: float
    n_time_gaps: int             # time jumps > 1.5 sample periods
    n_missing: int               # samples with NaN in a required channel


@dataclass
class MetricsRecording:
    times_s: np.ndarray
    values: np.ndarray           # (n, 3): engagement, meditation, excitement; NaN = missing
    cues: np.ndarray | None      # (n,) str ('' where blank), or None without a cue column
    n_missing: int               # rows with a missing metric


def _read_table(path: str | Path) -> tuple[list[str], list[list[str]]]:
    p = Path(path)
    try:
        with open(p, newline="") as f:
            text = f.read()
    except FileNotFoundError:
        raise RecordingError(f"file not found: {p}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise RecordingError(f"cannot read {p} as a CSV text file: {exc}") from None
    rows = list(csv.reader(io.StringIO(text)))
    rows = [r for r in rows if r and not (len(r) == 1 and not r[0].strip())]
    if not rows:
        raise RecordingError(f"{p} is empty; expected a CSV file with a header row")
    header = [h.strip() for h in rows[0]]
    body = rows[1:]
    if not body:
        raise RecordingError(f"{p} has a header but no data rows")
    for i, r in enumerate(body):
        if len(r) != len(header):
            raise RecordingError(f"{p} line {i + 2} has {len(r)} fields, the header has {len(header)}; fix the file")
    return header, body


def _numeric(values: list[str], name: str, path) -> np.ndarray:
    try:
        return np.array(values, dtype=float)
    except ValueError:
        out = np.empty(len(values))
        for i, v in enumerate(values):
            s = v.strip()
            if s.lower() in _MISSING:
                out[i] = np.nan
                continue
            try:
                out[i] = float(s)
            except ValueError:
                raise RecordingError(f"{path} line {i + 2}: column '{name}' has non-numeric value {s!r}") from None
        return out


def check_times(times: np.ndarray, path) -> None:
    """Times must be finite and strictly increasing."""
    if np.isnan(times).any():
        i = int(np.flatnonzero(np.isnan(times))[0])
        raise RecordingError(f"{path} line {i + 2}: missing time; every row needs a time in seconds")
    d = np.diff(times)
    if np.any(d == 0):
        i = int(np.flatnonzero(d == 0)[0])
        raise RecordingError(f"{path} line {i + 3}: duplicate time {times[i + 1]:g} s; remove repeated rows")
    if np.any(d < 0):
        i = int(np.flatnonzero(d < 0)[0])
        raise RecordingError(f"{path} line {i + 3}: time goes backwards ({times[i]:g} -> {times[i + 1]:g} s); "
                             "sort the rows by time")


def _columns(path, header: list[str], body: list[list[str]], wanted: Sequence[str]) -> dict[str, list[str]]:
    idx = {h: i for i, h in enumerate(header)}
    missing = [w for w in wanted if w not in idx]
    if missing:
        raise RecordingError(f"{path} lacks column(s) {', '.join(missing)} (has {', '.join(header)}); "
                             f"expected {', '.join(wanted)}")
    return {w: [r[idx[w]] for r in body] for w in wanted}


def infer_rate_hz(times: np.ndarray) -> float:
    if times.size < 2:
        raise RecordingError("need at least two samples to read the sample rate")
    d = np.diff(times)
    med = np.median(d)
    normal = d[d < 1.5 * med]          # leave time jumps (gaps) out; the mean is immune to rounding
    return float(1.0 / normal.mean())


def _finish_eeg(path, times, data, channels, required) -> EEGRecording:
    check_times(times, path)
    fs = infer_rate_hz(times)
    gaps = int(np.sum(np.diff(times) > 1.5 / fs))
    cols = [channels.index(c) for c in required]
    req = data[:, cols]
    for j, c in enumerate(required):
        col = req[:, j]
        ok = np.isfinite(col)
        if not ok.any():
            raise RecordingError(f"{path}: channel {c} has no data (all missing); check the electrode and re-record")
        if np.nanstd(col) < FLAT_UV:
            raise RecordingError(f"{path}: channel {c} is constant ({np.nanmean(col):g} uV), a disconnected "
                                 "electrode; fix the contact and re-record")
    n_missing = int((~np.isfinite(req)).any(axis=1).sum())
    return EEGRecording(times, data, tuple(channels), fs, gaps, n_missing)


def read_eeg(path: str | Path, required: Sequence[str] = EOG_CHANNELS) -> EEGRecording:
    """EEG from CSV (``time`` + channel columns) or EDF (by the ``.edf`` suffix)."""
    if str(path).lower().endswith(".edf"):
        return read_edf(path, required)
    header, body = _read_table(path)
    if "time" not in header:
        raise RecordingError(f"{path} lacks a 'time' column (seconds); has {', '.join(header)}")
    channels = [h for h in header if h in EPOC_CHANNELS]
    missing = [c for c in required if c not in channels]
    if missing:
        raise RecordingError(f"{path} lacks channel column(s) {', '.join(missing)}; "
                             f"EEG files need time and {', '.join(EPOC_CHANNELS)} (at least {', '.join(required)})")
    cols = _columns(path, header, body, ["time", *channels])
    times = _numeric(cols["time"], "time", path)
    data = np.column_stack([_numeric(cols[c], c, path) for c in channels])
    return _finish_eeg(path, times, data, channels, required)


def read_metrics(path: str | Path, require_cue: bool = False) -> MetricsRecording:
    """Performance metrics from CSV; ``require_cue`` for calibrations."""
    header, body = _read_table(path)
    wanted = ["time", *METRICS] + (["cue"] if require_cue else [])
    cols = _columns(path, header, body, wanted)
    times = _numeric(cols["time"], "time", path)
    check_times(times, path)
    values = np.column_stack([_numeric(cols[m], m, path) for m in METRICS])
    finite = values[np.isfinite(values)]
    if finite.size and (finite.min() < 0 or finite.max() > 1):
        raise RecordingError(f"{path}: metric values must lie in [0, 1] (found {finite.min():g} .. {finite.max():g}); "
                             "export normalised performance metrics")
    if not np.isfinite(values).any():
        raise RecordingError(f"{path}: every metric value is missing (stream inactive?); record while the metrics are active")
    cues = None
    if "cue" in header:
        raw = [r[header.index("cue")].strip() for r in body]
        bad = sorted({c for c in raw if c not in THOUGHTS and c != ""})
        if bad:
            raise RecordingError(f"{path}: unknown cue value(s) {', '.join(bad)}; use 'aggregate' or 'disperse'")
        cues = np.array(raw, dtype=object)
    n_missing = int((~np.isfinite(values)).any(axis=1).sum())
    return MetricsRecording(times, values, cues, n_missing)


def _fmt(x: float, digits: int) -> str:
    return "" if not np.isfinite(x) else f"{x:.{digits}f}"


class CSVWriter:
    """Writes a header, then rows as they come (flushed), so output appears as a command runs."""

    def __init__(self, path: str | Path, header: Sequence[str]) -> None:
        try:
            self._f = open(path, "w", newline="")
        except OSError as exc:
            raise RecordingError(f"cannot write {path}: {exc.strerror}") from None
        self._w = csv.writer(self._f, lineterminator="\n")
        self._w.writerow(header)

    def rows(self, rows) -> None:
        self._w.writerows(rows)
        self._f.flush()

    def close(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def eeg_rows(times: np.ndarray, data: np.ndarray):
    for t, row in zip(times, data):
        yield [f"{t:.8f}", *(_fmt(v, 3) for v in row)]


def write_eeg_csv(path, times: np.ndarray, data: np.ndarray, channels: Sequence[str] = EPOC_CHANNELS) -> None:
    with CSVWriter(path, ["time", *channels]) as w:
        w.rows(eeg_rows(times, data))


def metrics_rows(times, values, cues=None):
    for i, t in enumerate(times):
        row = [f"{t:.6f}", *(_fmt(v, 6) for v in values[i])]
        if cues is not None:
            row.append(cues[i])
        yield row


def write_metrics_csv(path, times, values, cues=None) -> None:
    with CSVWriter(path, ["time", *METRICS] + (["cue"] if cues is not None else [])) as w:
        w.rows(metrics_rows(times, values, cues))


def write_truth_csv(path, truth) -> None:
    """Eye-event ground truth: time (onset, s), event (saccade|blink), direction, amplitude_uV, duration_s."""
    with CSVWriter(path, ["time", "event", "direction", "amplitude_uV", "duration_s"]) as w:
        w.rows([f"{t.time_s:.6f}", t.event, t.direction, f"{t.amplitude_uV:.3f}", f"{t.duration_s:.4f}"]
               for t in truth)


def read_truth_csv(path) -> list[EyeTruth]:
    """Ground truth written by :func:`write_truth_csv` (amplitude and duration optional)."""
    header, body = _read_table(path)
    cols = _columns(path, header, body, ["time", "event", "direction"])
    times = _numeric(cols["time"], "time", path)
    nan = np.full(len(times), np.nan)
    amp = _numeric([r[header.index("amplitude_uV")] for r in body], "amplitude_uV", path) \
        if "amplitude_uV" in header else nan
    dur = _numeric([r[header.index("duration_s")] for r in body], "duration_s", path) \
        if "duration_s" in header else nan
    return [EyeTruth(float(t), e.strip(), d.strip(), float(a), float(u))
            for t, e, d, a, u in zip(times, cols["event"], cols["direction"], amp, dur)]


@dataclass(frozen=True)
class TimedEvent:
    time_s: float
    direction: str


def read_events_csv(path) -> list[TimedEvent]:
    """Decoded eye movements written by ``bsi-mj decode eog`` (time,direction)."""
    p = Path(path)
    try:
        lines = p.read_text().splitlines()
    except OSError as exc:
        raise RecordingError(f"cannot read {p}: {exc.strerror}") from None
    if len([ln for ln in lines if ln.strip()]) <= 1:
        return []
    header, body = _read_table(p)
    cols = _columns(p, header, body, ["time", "direction"])
    return [TimedEvent(float(t), d.strip()) for t, d in zip(_numeric(cols["time"], "time", p), cols["direction"])]


# --- EDF --------------------------------------------------------------------------

def _edf_field(raw: bytes, path=None, what: str = "") -> str:
    return raw.decode("ascii", errors="replace").strip()


def _edf_num(raw: bytes, path, what: str) -> float:
    s = _edf_field(raw, path, what)
    try:
        return float(s)
    except ValueError:
        raise RecordingError(f"{path}: EDF header field '{what}' is not a number ({s!r}); the file is not valid EDF") from None


def read_edf(path: str | Path, required: Sequence[str] = EOG_CHANNELS) -> EEGRecording:
    """EEG from an EDF/EDF+ file (16-bit). Labels like 'EEG AF3' or 'AF3' are recognised;
    signals of other labels (COUNTER, annotations, ...) are ignored; physical units uV or mV."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except FileNotFoundError:
        raise RecordingError(f"file not found: {p}") from None
    if len(raw) < 256 or not raw[:8].strip() == b"0":
        raise RecordingError(f"{p} is not an EDF file (bad version field); export EEG as EDF or CSV")
    header_bytes = int(_edf_num(raw[184:192], p, "header bytes"))
    n_records = int(_edf_num(raw[236:244], p, "number of data records"))
    rec_dur = _edf_num(raw[244:252], p, "duration of a data record")
    ns = int(_edf_num(raw[252:256], p, "number of signals"))
    if ns < 1 or header_bytes != 256 * (ns + 1) or rec_dur <= 0:
        raise RecordingError(f"{p}: inconsistent EDF header ({ns} signals, {header_bytes} header bytes); not valid EDF")
    h = raw[256:header_bytes]

    offs = {}
    o = 0
    for name, width in (("label", 16), ("transducer", 80), ("unit", 8), ("pmin", 8), ("pmax", 8),
                        ("dmin", 8), ("dmax", 8), ("prefilter", 80), ("nsamp", 8), ("reserved", 32)):
        offs[name] = [h[o + i * width: o + (i + 1) * width] for i in range(ns)]
        o += width * ns
    labels = [_edf_field(b, p, "label") for b in offs["label"]]
    nsamp = [int(_edf_num(b, p, "samples per record")) for b in offs["nsamp"]]
    record_len = sum(nsamp)
    if n_records < 0:
        n_records = (len(raw) - header_bytes) // (2 * record_len)
    need = header_bytes + 2 * record_len * n_records
    if len(raw) < need:
        raise RecordingError(f"{p} is truncated ({len(raw)} bytes, header says {need}); re-export the file")
    data = np.frombuffer(raw, dtype="<i2", count=record_len * n_records, offset=header_bytes)
    data = data.reshape(n_records, record_len)
    names = [lab.upper().replace("EEG ", "").replace("EEG-", "").strip() for lab in labels]
    wanted = [c for c in EPOC_CHANNELS if c in names]
    missing = [c for c in required if c not in wanted]
    if missing:
        raise RecordingError(f"{p} has no signal(s) {', '.join(missing)} (has {', '.join(labels)}); "
                             "the eye-movement decoder needs AF3, F7, F8 and AF4")
    starts = np.cumsum([0] + nsamp)
    cols = []
    rate = None
    for c in wanted:
        i = names.index(c)
        if rate is None:
            rate = nsamp[i] / rec_dur
        elif nsamp[i] / rec_dur != rate:
            raise RecordingError(f"{p}: EEG signals have different sample rates; resample to one rate")
        pmin, pmax = _edf_num(offs["pmin"][i], p, "physical min"), _edf_num(offs["pmax"][i], p, "physical max")
        dmin, dmax = _edf_num(offs["dmin"][i], p, "digital min"), _edf_num(offs["dmax"][i], p, "digital max")
        if dmax == dmin or pmax == pmin:
            raise RecordingError(f"{p}: signal {labels[i]} has an empty physical or digital range; not valid EDF")
        unit = _edf_field(offs["unit"][i], p, "unit").lower()
        scale = {"uv": 1.0, "µv": 1.0, "mv": 1000.0, "v": 1e6}.get(unit.replace("\ufffd", "µ"), 1.0)
        dig = data[:, starts[i]: starts[i + 1]].reshape(-1).astype(float)
        cols.append(((dig - dmin) * (pmax - pmin) / (dmax - dmin) + pmin) * scale)
    arr = np.column_stack(cols)
    times = np.arange(arr.shape[0]) / rate
    return _finish_eeg(p, times, arr, wanted, required)


def write_edf(path: str | Path, data_uV: np.ndarray, fs_hz: float, channels: Sequence[str] = EPOC_CHANNELS) -> None:
    """Minimal EDF writer (1 s records, 16-bit, per-channel physical range). Samples past the
    last whole second are dropped: EDF holds whole records only."""
    fs = int(round(fs_hz))
    if abs(fs - fs_hz) > 1e-9:
        raise RecordingError("EDF writer needs an integer sample rate")
    n_rec = data_uV.shape[0] // fs
    x = np.asarray(data_uV[: n_rec * fs], dtype=float)
    ns = len(channels)

    def pad(s, width):
        return str(s)[:width].ljust(width).encode("ascii")

    pmin = np.floor(x.min(axis=0)) - 1
    pmax = np.ceil(x.max(axis=0)) + 1
    hdr = b"".join([pad("0", 8), pad("X X X X", 80), pad("Startdate X X X X", 80), pad("01.01.26", 8),
                    pad("00.00.00", 8), pad(256 * (ns + 1), 8), pad("", 44), pad(n_rec, 8), pad(1, 8), pad(ns, 4)])
    sig = b"".join([
        b"".join(pad(c, 16) for c in channels), b"".join(pad("", 80) for _ in channels),
        b"".join(pad("uV", 8) for _ in channels), b"".join(pad(f"{v:.0f}", 8) for v in pmin),
        b"".join(pad(f"{v:.0f}", 8) for v in pmax), b"".join(pad(-32768, 8) for _ in channels),
        b"".join(pad(32767, 8) for _ in channels), b"".join(pad("", 80) for _ in channels),
        b"".join(pad(fs, 8) for _ in channels), b"".join(pad("", 32) for _ in channels)])
    dig = np.round((x - pmin) / (pmax - pmin) * 65535 - 32768).clip(-32768, 32767).astype("<i2")
    body = dig.reshape(n_rec, fs, ns).transpose(0, 2, 1).tobytes()
    Path(path).write_bytes(hdr + sig + body)
