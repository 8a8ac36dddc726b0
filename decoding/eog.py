"""Eye-movement (EOG) decoders: the paper's Algorithms 1 and 2, and a robust causal version.

Both read four frontal channels of the EPOC: F7 - F8 is horizontal gaze (positive when
looking left), AF3 + AF4 vertical gaze (positive when looking up; blinks are large
positive pulses there and nearly cancel in F7 - F8).

``PaperEOGDecoder`` is Algorithms 1 and 2 exactly as published: baseline = mean of the
first tau samples, non-overlapping windows of w samples, each window low-passed by an
8th-order 4 Hz Butterworth, then peaks/troughs (min separation w - 1) beyond 200 uV on
F7 - F8 (peak = left, trough = right) and with magnitude in [150, 250] uV on AF3 + AF4
(peak = up, trough = down). Reading of "filter each window": the filter starts from rest
at every window, as a windowed online implementation does
(``restart_filter_each_window=False`` runs one continuous filter instead).

``RobustEOGDecoder`` (the default) keeps the thresholds and fixes what breaks on real
recordings, causally:

* drift: the baseline follows the signal instead of being fixed once: a running median
  of quiet block means (``baseline_step_s`` blocks over ``baseline_window_s``; blocks
  holding an eye movement or blink are left out) carried forward along the drift's
  slope, so electrode drift over minutes is followed while eye movements are not;
* ringing: a 4th-order Bessel low-pass (no overshoot, no post-pulse trough) replaces the
  8th-order Butterworth, so a large blink leaves no trough that reads as "down";
* double counts: instead of per-window peak picking, an event fires when the signal
  enters the band and the detector re-arms only after the signal returns near the
  baseline (below ``rearm_fraction`` of the threshold) and ``refractory_s`` has passed:
  a gaze held across any boundary counts once;
* blinks: a vertical excursion is classified ``confirm_s`` after it crosses the lower
  bound by its maximum so far: within the band -> up/down, above -> blink (rejected).

Event times: the sample at which a movement is detected: the paper's method reports the
peak sample; the robust one the sample where F7 - F8 crosses its threshold (left/right)
or, for up/down, the sample ``confirm_s`` after AF3 + AF4 crossed its lower bound.

Both are streaming objects with explicit state: ``push(samples) -> events`` with chunks
of any size gives exactly the events of one big push. Samples with NaN in a needed
channel are gaps: the last valid sample is held (counted in ``n_gap_samples``); samples
before the first valid one are skipped.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields, replace

import numpy as np
from scipy import signal

from decoding.channels import EOG_CHANNELS, EPOC_CHANNELS, channel_indices
from decoding.errors import DecodingError

try:  # scipy's compiled cascade: sosfilt's own kernel, called without its ~30 us of checks per call
    from scipy.signal._sosfilt import _sosfilt as _SOSFILT_KERNEL
except ImportError:  # pragma: no cover - other scipy layouts: the public function, same kernel
    _SOSFILT_KERNEL = None

DIRECTIONS = ("left", "right", "up", "down")


class StreamingSOS:
    """A second-order-sections filter with explicit state over k signals (like sosfilt's zi).

    Starts in steady state for the first sample ``x0`` (causal: no start-up transient
    from the DC offset). Calls scipy.signal.sosfilt's compiled kernel directly when it
    can, so a push of a few samples costs microseconds; results are the same either way.
    """

    def __init__(self, sos: np.ndarray, x0: np.ndarray) -> None:
        self.sos = np.ascontiguousarray(sos, dtype=float)
        zi = signal.sosfilt_zi(self.sos)                                  # (sections, 2)
        self.zi = np.ascontiguousarray(zi[None, :, :] * np.asarray(x0, float)[:, None, None])  # (k, sections, 2)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Filter (n, k) samples, advancing the state; returns (n, k)."""
        if _SOSFILT_KERNEL is not None:
            xt = np.array(x.T, dtype=float, order="C")
            _SOSFILT_KERNEL(self.sos, xt, self.zi)
            return xt.T
        y, zi = signal.sosfilt(self.sos, x, axis=0, zi=np.moveaxis(self.zi, 0, -1))
        self.zi = np.ascontiguousarray(np.moveaxis(zi, -1, 0))
        return y


@dataclass(frozen=True)
class EyeEvent:
    """One detected eye movement: when it was detected, which way, and its size."""

    time_s: float
    direction: str
    sample_index: int
    amplitude_uV: float


@dataclass(frozen=True)
class PaperEOGParams:
    """Constants of Algorithms 1 and 2. At 128 Hz, tau = 640 samples and w = 128 samples."""

    baseline_s: float = 5.0          # tau: 640 samples at 128 Hz
    window_s: float = 1.0            # w: 128 samples at 128 Hz
    filter_order: int = 8
    cutoff_hz: float = 4.0
    horizontal_uV: float = 200.0     # |F7 - F8| beyond this: left (peak) / right (trough)
    vertical_low_uV: float = 150.0   # AF3 + AF4 magnitude in [low, high]: up / down
    vertical_high_uV: float = 250.0  # above: a blink, rejected
    restart_filter_each_window: bool = True   # the windowed reading; False: one continuous filter


@dataclass(frozen=True)
class RobustEOGParams:
    """Constants of the robust decoder (thresholds as in the paper)."""

    filter_order: int = 4            # Bessel: no overshoot or ringing
    cutoff_hz: float = 4.0
    baseline_window_s: float = 20.0  # running-median span (of quiet blocks); a gaze held longer
                                     # than half of it enters the baseline (lock-out guard)
    baseline_step_s: float = 0.25    # the median is updated once per step (block means)
    trend_correction: bool = True    # carry the median forward along the drift's slope
    horizontal_uV: float = 200.0
    vertical_low_uV: float = 150.0
    vertical_high_uV: float = 250.0
    confirm_s: float = 0.25          # vertical: classify this long after crossing the lower bound
    rearm_fraction: float = 0.5      # re-arm when |signal| < fraction * threshold
    refractory_s: float = 0.25       # and at least this long after the last event


def _check_fs(fs_hz: float, cutoff_hz: float) -> float:
    fs = float(fs_hz)
    if not np.isfinite(fs) or fs < 4 * cutoff_hz:
        raise DecodingError(f"sample rate {fs_hz} Hz is too low for a {cutoff_hz} Hz low-pass; "
                            "EPOC recordings are 128 or 256 Hz")
    return fs


def _params(cls, params, overrides):
    p = params if params is not None else cls()
    if overrides:
        names = {f.name for f in fields(cls)}
        bad = sorted(set(overrides) - names)
        if bad:
            raise DecodingError(f"unknown EOG parameter(s) {', '.join(bad)}; known: {', '.join(sorted(names))}")
        p = replace(p, **overrides)
    return p


class _BaselineTracker:
    """Running baseline of one signal from block means: median of the last quiet blocks,
    carried forward along the drift's slope.

    Only quiet blocks (the signal within the re-arm level of the baseline) enter, so held
    gazes and blinks do not pull the baseline; if nothing has been quiet for half the
    window (an electrode jump), blocks enter anyway, so the tracker cannot lock out. A
    median lags a drift by half its span: once full, the window is split into an older
    and a recent half, slope = difference of their medians / difference of their median
    times, and the recent median is carried forward to now along that slope.
    """

    def __init__(self, n_blocks: int, force_n: int, trend: bool) -> None:
        self.k = n_blocks
        # each value is stored twice (at pos and pos + k): the window, oldest first, is then
        # always the contiguous view [pos, pos + k), no copying or rolling per update
        self.vals = np.zeros(2 * n_blocks)
        self.times = np.zeros(2 * n_blocks)
        self.n = 0
        self.pos = 0
        self.last_quiet = None
        self.force_n = force_n
        self.trend = trend

    def add(self, value: float, centre: float, quiet: bool, now: int) -> None:
        if quiet or self.last_quiet is None:
            self.last_quiet = now
        elif now - self.last_quiet <= self.force_n:
            return
        k, pos = self.k, self.pos
        self.vals[pos] = self.vals[pos + k] = value
        self.times[pos] = self.times[pos + k] = centre
        self.pos = (pos + 1) % k
        self.n = min(self.n + 1, k)

    def estimate(self, now: float) -> float:
        k = self.k
        if self.n < k or not self.trend:
            return float(np.median(self.vals[: self.n]))
        v = self.vals[self.pos: self.pos + k]
        t = self.times[self.pos: self.pos + k]                  # increasing
        h = k // 2
        if k == 2 * h:
            old, recent = np.median(v.reshape(2, h), axis=1)
        else:
            old, recent = np.median(v[:h]), np.median(v[h:])
        t_old = 0.5 * (t[(h - 1) // 2] + t[h // 2])
        r = k - h
        t_recent = 0.5 * (t[h + (r - 1) // 2] + t[h + r // 2])
        slope = (recent - old) / (t_recent - t_old) if t_recent > t_old else 0.0
        return float(recent + slope * (now - t_recent))


def _exact_mean(x: np.ndarray) -> np.ndarray:
    """Column means, exactly rounded (math.fsum): independent of memory layout and chunking."""
    return np.array([math.fsum(col) / len(col) for col in x.T])


class _GapFiller:
    """Holds the last valid sample over NaN rows (causal); rows before any valid one are dropped."""

    def __init__(self) -> None:
        self.last: np.ndarray | None = None
        self.n_gap_samples = 0

    def __call__(self, x: np.ndarray) -> tuple[np.ndarray, int]:
        """Returns (filled rows, number of leading rows dropped)."""
        if np.isfinite(x).all():
            if len(x):
                self.last = x[-1].copy()
            return x, 0
        bad = ~np.isfinite(x).all(axis=1)
        self.n_gap_samples += int(bad.sum())
        skip = 0
        if self.last is None:
            good = np.flatnonzero(~bad)
            if not good.size:
                return x[:0], len(x)
            skip = int(good[0])
            x, bad = x[skip:], bad[skip:]
        x = x.copy()
        idx = np.where(~bad, np.arange(len(x)), -1)
        idx = np.maximum.accumulate(idx)
        prev = self.last if self.last is not None else x[0]
        filled = np.where((idx >= 0)[:, None], x[np.maximum(idx, 0)], prev)
        self.last = filled[-1].copy()
        return filled, skip


class PaperEOGDecoder:
    """Algorithms 1 and 2 of the paper, streaming (see module docstring)."""

    method = "paper"

    def __init__(self, fs_hz: float, channels: Sequence[str] = EPOC_CHANNELS,
                 params: PaperEOGParams | None = None, t0_s: float = 0.0, **overrides) -> None:
        self.params = p = _params(PaperEOGParams, params, overrides)
        self.fs_hz = _check_fs(fs_hz, p.cutoff_hz)
        self.t0_s = float(t0_s)
        self._cols = channel_indices(list(channels), EOG_CHANNELS)  # AF3, F7, F8, AF4
        self.tau = int(round(p.baseline_s * self.fs_hz))
        self.w = int(round(p.window_s * self.fs_hz))
        if self.tau < 1 or self.w < 3:
            raise DecodingError("baseline and window must span at least 1 and 3 samples")
        self.sos = signal.butter(p.filter_order, p.cutoff_hz, btype="low", fs=self.fs_hz, output="sos")
        self.reset()

    def reset(self) -> None:
        self._fill = _GapFiller()
        self._pending = np.empty((0, 4))
        self._pending_start = 0      # absolute index of _pending[0]
        self._n_in = 0               # samples pushed so far
        self.baseline_uV: np.ndarray | None = None
        self._zi = np.zeros((self.sos.shape[0], 2, 4))   # only for restart_filter_each_window=False

    @property
    def n_gap_samples(self) -> int:
        return self._fill.n_gap_samples

    def push(self, samples_uV: np.ndarray) -> list[EyeEvent]:
        """Feed samples (n, channels) in uV; returns the events found in completed windows."""
        x = np.asarray(samples_uV, dtype=float)
        if x.ndim != 2:
            raise DecodingError(f"samples must be (n, channels), got shape {x.shape}")
        n_in = x.shape[0]
        x, skip = self._fill(x[:, self._cols])
        if self._pending.shape[0] == 0:
            self._pending_start = self._n_in + skip
        elif skip:
            raise AssertionError("unreachable: skip only before the first valid sample")
        self._n_in += n_in
        self._pending = np.concatenate([self._pending, x]) if self._pending.size else x
        if self.baseline_uV is None:
            if self._pending.shape[0] < self.tau:
                return []
            self.baseline_uV = _exact_mean(self._pending[: self.tau])
        events: list[EyeEvent] = []
        n_full = self._pending.shape[0] // self.w
        for k in range(n_full):
            start = k * self.w
            events += self._window(self._pending[start: start + self.w], self._pending_start + start)
        if n_full:
            self._pending = self._pending[n_full * self.w:]
            self._pending_start += n_full * self.w
        return events

    def _window(self, win: np.ndarray, start: int) -> list[EyeEvent]:
        p = self.params
        if p.restart_filter_each_window:
            xf = signal.sosfilt(self.sos, win - self.baseline_uV, axis=0)
        else:
            xf, self._zi = signal.sosfilt(self.sos, win - self.baseline_uV, axis=0, zi=self._zi)
        u = xf[:, 1] - xf[:, 2]       # F7 - F8
        v = xf[:, 0] + xf[:, 3]       # AF3 + AF4
        dist = self.w - 1
        found: list[tuple[int, str, float]] = []
        for i in signal.find_peaks(u, height=p.horizontal_uV, distance=dist)[0]:
            found.append((int(i), "left", float(u[i])))
        for i in signal.find_peaks(-u, height=p.horizontal_uV, distance=dist)[0]:
            found.append((int(i), "right", float(u[i])))
        band = (p.vertical_low_uV, p.vertical_high_uV)
        for i in signal.find_peaks(v, height=band, distance=dist)[0]:
            found.append((int(i), "up", float(v[i])))
        for i in signal.find_peaks(-v, height=band, distance=dist)[0]:
            found.append((int(i), "down", float(v[i])))
        found.sort()
        return [EyeEvent(self.t0_s + (start + i) / self.fs_hz, d, start + i, a) for i, d, a in found]


class RobustEOGDecoder:
    """The default decoder: the paper's pipeline made robust to drift, blinks and boundaries."""

    method = "robust"

    def __init__(self, fs_hz: float, channels: Sequence[str] = EPOC_CHANNELS,
                 params: RobustEOGParams | None = None, t0_s: float = 0.0, **overrides) -> None:
        self.params = p = _params(RobustEOGParams, params, overrides)
        self.fs_hz = _check_fs(fs_hz, p.cutoff_hz)
        self.t0_s = float(t0_s)
        self._cols = channel_indices(list(channels), EOG_CHANNELS)
        if not (0 < p.vertical_low_uV < p.vertical_high_uV) or p.horizontal_uV <= 0:
            raise DecodingError("EOG thresholds must satisfy 0 < vertical_low < vertical_high and horizontal > 0")
        if not 0 < p.rearm_fraction < 1:
            raise DecodingError("rearm_fraction must lie in (0, 1)")
        self.sos = signal.bessel(p.filter_order, p.cutoff_hz, btype="low", fs=self.fs_hz,
                                 output="sos", norm="phase")
        self.step_n = max(1, int(round(p.baseline_step_s * self.fs_hz)))
        self.n_blocks = max(1, int(round(p.baseline_window_s / (self.step_n / self.fs_hz))))
        self.confirm_n = max(1, int(round(p.confirm_s * self.fs_hz)))
        self.refractory_n = int(round(p.refractory_s * self.fs_hz))
        self.force_n = int(round(0.5 * p.baseline_window_s * self.fs_hz))
        # a block is quiet (baseline material) when it stays within the re-arm level
        self._quiet_uV = (p.rearm_fraction * p.horizontal_uV, p.rearm_fraction * p.vertical_low_uV)
        self.reset()

    def reset(self) -> None:
        self._fill = _GapFiller()
        self._filter: StreamingSOS | None = None
        self._n_in = 0                     # samples pushed so far (absolute index of the next)
        self._baselines = [_BaselineTracker(self.n_blocks, self.force_n, self.params.trend_correction)
                           for _ in range(2)]
        self._block = np.zeros((self.step_n, 2))
        self._block_count = 0
        self.baseline_uV: np.ndarray | None = None   # (horizontal, vertical) of the filtered signal
        # horizontal detector
        self._h_armed = True
        self._h_last = -(10 ** 12)
        # vertical detector: "armed" | "confirm" | "disarmed"
        self._v_state = "armed"
        self._v_cand = 0
        self._v_pol = 1.0
        self._v_max = 0.0
        self._v_last = -(10 ** 12)
        self.n_blinks = 0
        self.blink_indices: list[int] = []

    @property
    def n_gap_samples(self) -> int:
        return self._fill.n_gap_samples

    def push(self, samples_uV: np.ndarray) -> list[EyeEvent]:
        """Feed samples (n, channels) in uV; returns the eye movements detected in them."""
        x = np.asarray(samples_uV, dtype=float)
        if x.ndim != 2:
            raise DecodingError(f"samples must be (n, channels), got shape {x.shape}")
        n_in = x.shape[0]
        x, skip = self._fill(x[:, self._cols])
        s0 = self._n_in + skip
        self._n_in += n_in
        if x.shape[0] == 0:
            return []
        hv = np.empty((x.shape[0], 2))
        np.subtract(x[:, 1], x[:, 2], out=hv[:, 0])       # F7 - F8: horizontal
        np.add(x[:, 0], x[:, 3], out=hv[:, 1])            # AF3 + AF4: vertical
        if self._filter is None:
            self._filter = StreamingSOS(self.sos, hv[0])
        yf = self._filter(hv)
        y = self._subtract_baseline(yf, s0)
        peak_h, peak_v = np.abs(y).max(axis=0).tolist()
        p = self.params
        # nothing can happen while both detectors are armed and the signal stays below them
        if self._h_armed and self._v_state == "armed" and peak_h < p.horizontal_uV and peak_v < p.vertical_low_uV:
            return []
        events = self._detect_h(y[:, 0], s0) + self._detect_v(y[:, 1], s0)
        events.sort(key=lambda e: (e.sample_index, e.direction))
        return events

    def _subtract_baseline(self, yf: np.ndarray, s0: int) -> np.ndarray:
        """y = filtered - baseline; the baseline (see _BaselineTracker) updates at block ends."""
        if self.baseline_uV is None:
            self.baseline_uV = yf[0].copy()
        out = np.empty_like(yf)
        pos = 0
        n = yf.shape[0]
        if self._block_count + n < self.step_n:              # common case: inside one block
            self._block[self._block_count: self._block_count + n] = yf
            self._block_count += n
            return yf - self.baseline_uV
        while pos < n:
            take = min(n - pos, self.step_n - self._block_count)
            seg = yf[pos: pos + take]
            out[pos: pos + take] = seg - self.baseline_uV
            # the block mean is taken over the whole stored block, never over partial sums,
            # so it does not depend on how the samples were chunked
            self._block[self._block_count: self._block_count + take] = seg
            self._block_count += take
            pos += take
            if self._block_count == self.step_n:
                means = _exact_mean(self._block)
                end = s0 + pos                          # absolute index just past the block
                centre = end - 0.5 * self.step_n
                for c, tracker in enumerate(self._baselines):
                    dev = float(np.abs(self._block[:, c] - self.baseline_uV[c]).max())
                    tracker.add(means[c], centre, quiet=dev < self._quiet_uV[c], now=end)
                self.baseline_uV = np.array([tr.estimate(end) for tr in self._baselines])
                self._block_count = 0
        return out

    def _event(self, idx: int, direction: str, amp: float) -> EyeEvent:
        return EyeEvent(self.t0_s + idx / self.fs_hz, direction, idx, float(amp))

    def _detect_h(self, y: np.ndarray, s0: int) -> list[EyeEvent]:
        p = self.params
        thr = p.horizontal_uV
        rearm = p.rearm_fraction * thr
        ay = np.abs(y)
        n = y.shape[0]
        events: list[EyeEvent] = []
        if self._h_armed and ay.max() < thr:
            return events
        pos = 0
        while pos < n:
            if self._h_armed:
                hits = np.flatnonzero(ay[pos:] >= thr)
                if not hits.size:
                    break
                i = pos + int(hits[0])
                events.append(self._event(s0 + i, "left" if y[i] > 0 else "right", y[i]))
                self._h_armed = False
                self._h_last = s0 + i
                pos = i + 1
            else:
                start = max(pos, self._h_last + self.refractory_n - s0)
                if start >= n:
                    break
                quiet = np.flatnonzero(ay[start:] < rearm)
                if not quiet.size:
                    break
                self._h_armed = True
                pos = start + int(quiet[0]) + 1
        return events

    def _detect_v(self, y: np.ndarray, s0: int) -> list[EyeEvent]:
        p = self.params
        lo, hi = p.vertical_low_uV, p.vertical_high_uV
        rearm = p.rearm_fraction * lo
        ay = np.abs(y)
        n = y.shape[0]
        events: list[EyeEvent] = []
        if self._v_state == "armed" and ay.max() < lo:
            return events
        pos = 0
        while pos < n:
            if self._v_state == "armed":
                hits = np.flatnonzero(ay[pos:] >= lo)
                if not hits.size:
                    break
                i = pos + int(hits[0])
                self._v_state = "confirm"
                self._v_cand = s0 + i
                self._v_pol = 1.0 if y[i] > 0 else -1.0
                self._v_max = 0.0
                pos = i
            if self._v_state == "confirm":
                end = self._v_cand + self.confirm_n - s0      # decide at this local index
                seg = self._v_pol * y[pos: min(end + 1, n)]
                if seg.size:
                    self._v_max = max(self._v_max, float(seg.max()))
                if end >= n:
                    break
                if self._v_max <= hi:
                    events.append(self._event(s0 + end, "up" if self._v_pol > 0 else "down",
                                              self._v_pol * self._v_max))
                else:
                    self.n_blinks += 1
                    self.blink_indices.append(self._v_cand)
                self._v_state = "disarmed"
                self._v_last = s0 + end
                pos = end + 1
            if self._v_state == "disarmed":
                start = max(pos, self._v_last + self.refractory_n - s0)
                if start >= n:
                    break
                quiet = np.flatnonzero(ay[start:] < rearm)
                if not quiet.size:
                    break
                self._v_state = "armed"
                pos = start + int(quiet[0]) + 1
        return events


METHODS = {"robust": RobustEOGDecoder, "paper": PaperEOGDecoder}


def make_eog_decoder(method: str = "robust", fs_hz: float = 128.0,
                     channels: Sequence[str] = EPOC_CHANNELS, t0_s: float = 0.0, **params):
    """A streaming EOG decoder by method name ('robust', the default, or 'paper')."""
    try:
        cls = METHODS[method]
    except KeyError:
        raise DecodingError(f"unknown EOG method {method!r}; use one of {', '.join(METHODS)}") from None
    return cls(fs_hz, channels, t0_s=t0_s, **params)


def detect_eye_movements(samples_uV: np.ndarray, fs_hz: float, channels: Sequence[str] = EPOC_CHANNELS,
                         method: str = "robust", **params) -> list[EyeEvent]:
    """Batch decoding: one push of the whole recording (identical to streaming it)."""
    return make_eog_decoder(method, fs_hz, channels, **params).push(samples_uV)
