"""Synthetic signal sources: 14-channel EPOC EEG with eye events, and performance metrics.

Both are incremental generators with explicit state, so a simulated person can schedule
eye movements or switch thoughts as time goes and the samples come out chunk by chunk
(e.g. at 30 Hz control ticks): ``SyntheticEEG.add_saccade / add_blink / generate`` and
``SyntheticMetrics.set_thought / generate_until``. Generating in chunks of any size
gives exactly the samples of one big call (each random stream has its own generator and
every filter keeps its state). Batch helpers (:func:`synth_eeg`, :func:`synth_metrics`)
build whole recordings for the command line and the benchmarks.

The numbers are plausible, not measured: they are parameters, documented where set.
"""
from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import signal

from decoding.channels import EPOC_CHANNELS, THOUGHTS
from decoding.errors import DecodingError

# --- EEG -----------------------------------------------------------------------

#: Per-unit channel gains of each eye event (amplitude = the EOG derivation's size:
#: F7 - F8 for horizontal looks, AF3 + AF4 for vertical looks, one AF electrode for a
#: blink). Looking left moves the cornea (positive) toward F7: F7 up, F8 down, so
#: F7 - F8 > 0; looking up raises both forehead electrodes; a blink is a large positive
#: pulse on AF3/AF4 and a smaller, nearly equal one on F7 and F8.
_GAINS = {
    "left": {"F7": 0.5, "F8": -0.5, "AF3": 0.12, "AF4": -0.12, "F3": 0.15, "F4": -0.15,
             "FC5": 0.08, "FC6": -0.08, "T7": 0.05, "T8": -0.05},
    "up": {"AF3": 0.5, "AF4": 0.5, "F7": 0.12, "F8": 0.12, "F3": 0.25, "F4": 0.25,
           "FC5": 0.1, "FC6": 0.1},
    "blink": {"AF3": 1.0, "AF4": 1.0, "F7": 0.35, "F8": 0.35, "F3": 0.5, "F4": 0.5,
              "FC5": 0.2, "FC6": 0.2},
}

#: Default amplitude ranges (uV), drawn uniformly: F7 - F8 of a horizontal look (beyond
#: the paper's 200 uV), AF3 + AF4 of a vertical look (inside its 150-250 uV band), and
#: one AF electrode's blink peak (so AF3 + AF4 is 500-1000 uV, far above the band).
SACCADE_H_UV = (280.0, 420.0)
SACCADE_V_UV = (175.0, 225.0)
BLINK_UV = (250.0, 500.0)
DWELL_S = (0.3, 2.0)          # how long a gaze is held before looking back
BLINK_S = (0.2, 0.4)          # blink duration
SACCADE_S = 0.05              # duration of the eye's move (one way)


@dataclass(frozen=True)
class EyeTruth:
    """Ground truth of one eye event: onset time, kind ('saccade' | 'blink'), direction."""

    time_s: float
    event: str
    direction: str
    amplitude_uV: float
    duration_s: float


class _Event:
    __slots__ = ("t0", "end", "gains", "kind", "dur", "hold")

    def __init__(self, t0, gains, kind, dur, hold):
        self.t0, self.gains, self.kind, self.dur, self.hold = t0, gains, kind, dur, hold
        self.end = t0 + (hold + 2 * SACCADE_S if kind == "saccade" else dur)

    def shape(self, t: np.ndarray) -> np.ndarray:
        tau = t - self.t0
        if self.kind == "saccade":
            def ramp(x):
                return np.where(x <= 0, 0.0, np.where(x >= SACCADE_S, 1.0,
                                                      0.5 - 0.5 * np.cos(np.pi * np.clip(x, 0, SACCADE_S) / SACCADE_S)))
            return ramp(tau) - ramp(tau - SACCADE_S - self.hold)
        x = np.clip(tau / self.dur, 0.0, 1.0)
        return 0.5 - 0.5 * np.cos(2 * np.pi * x)


class SyntheticEEG:
    """Incremental 14-channel EPOC EEG in uV with eye events and ground truth.

    Each channel = DC offset (about 4200 uV) + slow drift (a sinusoid of amplitude
    ``drift_uV``, period 300-900 s, random phase) + background activity (1 Hz low-passed
    noise of rms ``background_uV`` plus white noise of half that; a 10 Hz alpha rhythm on
    occipital/parietal channels) + line noise (``line_uV`` at ``line_hz``) + eye events.
    Seeded: the same seed and the same calls give the same samples.
    """

    def __init__(self, fs_hz: float = 128.0, seed: int = 0, *, channels: Sequence[str] = EPOC_CHANNELS,
                 dc_offset_uV: float = 4200.0, dc_spread_uV: float = 60.0, background_uV: float = 5.0,
                 line_hz: float = 50.0, line_uV: float = 8.0, drift_uV: float = 100.0,
                 alpha_uV: float = 8.0, t0_s: float = 0.0) -> None:
        if fs_hz <= 0:
            raise DecodingError("sample rate must be positive")
        self.fs_hz = float(fs_hz)
        self.channels = tuple(channels)
        C = len(self.channels)
        self._rng_bg = np.random.default_rng([seed, 0])
        self._rng_white = np.random.default_rng([seed, 1])
        self._rng_events = np.random.default_rng([seed, 2])
        setup = np.random.default_rng([seed, 3])
        self.dc_uV = dc_offset_uV + dc_spread_uV * setup.standard_normal(C)
        self.drift_uV = float(drift_uV)
        self._drift_period = setup.uniform(300.0, 900.0, C)
        self._drift_phase = setup.uniform(0, 2 * np.pi, C)
        self._line_phase = setup.uniform(0, 2 * np.pi, C)
        self._alpha_phase = setup.uniform(0, 2 * np.pi, C)
        self.line_hz, self.line_uV = float(line_hz), float(line_uV)
        self.alpha_uV = float(alpha_uV)
        self._alpha_mask = np.array([c in ("O1", "O2", "P7", "P8") for c in self.channels], float)
        self.background_uV = float(background_uV)
        a = math.exp(-2 * math.pi * 1.0 / self.fs_hz)      # 1 Hz first-order low-pass
        self._ar = (np.array([math.sqrt(1 - a * a)]), np.array([1.0, -a]))
        self._zi = np.zeros((1, C))
        self.n_generated = 0
        self.t0_s = float(t0_s)
        self._events: list[_Event] = []
        self.truth: list[EyeTruth] = []

    @property
    def time_s(self) -> float:
        """Time of the next sample to be generated."""
        return self.t0_s + self.n_generated / self.fs_hz

    def _gain_vector(self, kind: str, jitter: float) -> np.ndarray:
        g = np.zeros(len(self.channels))
        for label, val in _GAINS[kind].items():
            if label in self.channels:
                g[self.channels.index(label)] = val * (1 + jitter * self._rng_events.uniform(-1, 1))
        return g

    def _check_time(self, t_s: float) -> None:
        if t_s < self.time_s - 1e-9:
            raise DecodingError(f"event at {t_s:.3f} s is before the next sample ({self.time_s:.3f} s); "
                                "add events before generating past them")

    def add_saccade(self, t_s: float, direction: str, amplitude_uV: float | None = None,
                    dwell_s: float | None = None) -> EyeTruth:
        """Look ``direction`` at ``t_s``, hold for ``dwell_s``, look back to centre."""
        if direction not in ("left", "right", "up", "down"):
            raise DecodingError(f"unknown saccade direction {direction!r}; use left, right, up or down")
        self._check_time(t_s)
        horizontal = direction in ("left", "right")
        if amplitude_uV is None:
            amplitude_uV = self._rng_events.uniform(*(SACCADE_H_UV if horizontal else SACCADE_V_UV))
        if dwell_s is None:
            dwell_s = self._rng_events.uniform(*DWELL_S)
        base = self._gain_vector("left" if horizontal else "up", 0.08)
        # normalise so the derivation (F7 - F8 or AF3 + AF4) has exactly the amplitude
        ch = self.channels
        if horizontal and "F7" in ch and "F8" in ch:
            base /= base[ch.index("F7")] - base[ch.index("F8")]
        elif not horizontal and "AF3" in ch and "AF4" in ch:
            base /= base[ch.index("AF3")] + base[ch.index("AF4")]
        sign = 1.0 if direction in ("left", "up") else -1.0
        ev = _Event(float(t_s), sign * amplitude_uV * base, "saccade", SACCADE_S, float(dwell_s))
        self._events.append(ev)
        truth = EyeTruth(float(t_s), "saccade", direction, float(amplitude_uV), float(dwell_s))
        self.truth.append(truth)
        return truth

    def add_blink(self, t_s: float, amplitude_uV: float | None = None, duration_s: float | None = None) -> EyeTruth:
        """A blink starting at ``t_s``: peak ``amplitude_uV`` on AF3 (AF4 within 5 %)."""
        self._check_time(t_s)
        if amplitude_uV is None:
            amplitude_uV = self._rng_events.uniform(*BLINK_UV)
        if duration_s is None:
            duration_s = self._rng_events.uniform(*BLINK_S)
        g = self._gain_vector("blink", 0.04)
        if "AF3" in self.channels:
            g /= g[self.channels.index("AF3")]
        ev = _Event(float(t_s), amplitude_uV * g, "blink", float(duration_s), 0.0)
        self._events.append(ev)
        truth = EyeTruth(float(t_s), "blink", "", float(amplitude_uV), float(duration_s))
        self.truth.append(truth)
        return truth

    def generate(self, n_samples: int) -> np.ndarray:
        """The next ``n_samples`` samples as (n, channels) uV."""
        n = int(n_samples)
        C = len(self.channels)
        if n <= 0:
            return np.empty((0, C))
        k = self.n_generated + np.arange(n)
        t = self.t0_s + k / self.fs_hz
        w = self._rng_bg.standard_normal((n, C))
        bg, self._zi = signal.lfilter(self._ar[0], self._ar[1], w, axis=0, zi=self._zi)
        x = self.background_uV * bg + 0.5 * self.background_uV * self._rng_white.standard_normal((n, C))
        x += self.dc_uV
        x += self.drift_uV * np.sin(2 * np.pi * t[:, None] / self._drift_period + self._drift_phase)
        if self.line_uV:
            x += self.line_uV * np.sin(2 * np.pi * self.line_hz * t[:, None] + self._line_phase)
        if self.alpha_uV:
            x += self.alpha_uV * self._alpha_mask * np.sin(2 * np.pi * 10.0 * t[:, None] + self._alpha_phase)
        t_end = t[-1]
        keep = []
        for ev in self._events:
            if ev.t0 <= t_end and ev.end >= t[0]:
                x += ev.shape(t)[:, None] * ev.gains[None, :]
            if ev.end >= t_end:
                keep.append(ev)
        self._events = keep
        self.n_generated += n
        return x

    def generate_until(self, t_s: float) -> np.ndarray:
        """All samples with time < t_s not yet generated."""
        n = int(math.ceil((t_s - self.t0_s) * self.fs_hz - 1e-9)) - self.n_generated
        return self.generate(max(n, 0))


def schedule_eye_events(eeg: SyntheticEEG, duration_s: float, seed: int, *, start_s: float = 6.0,
                        gap_s: tuple[float, float] = (0.6, 2.5), blink_fraction: float = 0.5,
                        directions: Sequence[str] = ("left", "right", "up", "down")) -> list[EyeTruth]:
    """Random, non-overlapping eye events from ``start_s`` to ``duration_s``.

    ``start_s`` = 6 s of rest first: the paper's baseline is the mean of the first 5 s.
    Between the end of one event and the next: a gap drawn from ``gap_s``. A fraction
    ``blink_fraction`` of events are blinks (about one every 4-5 s by default).
    """
    rng = np.random.default_rng([seed, 4])
    t = start_s
    out = []
    while True:
        if rng.random() < blink_fraction:
            ev = eeg.add_blink(t) if t + 0.5 < duration_s else None
            end = t + (ev.duration_s if ev else 0)
        else:
            d = directions[int(rng.integers(len(directions)))]
            ev = eeg.add_saccade(t, d) if t + 2.2 < duration_s else None
            end = t + ((ev.duration_s + 2 * SACCADE_S) if ev else 0)
        if ev is None:
            break
        out.append(ev)
        t = end + rng.uniform(*gap_s)
    return out


@dataclass
class SynthEEGRecording:
    times_s: np.ndarray
    data_uV: np.ndarray
    channels: tuple[str, ...]
    fs_hz: float
    truth: list[EyeTruth]


def synth_eeg(duration_s: float, seed: int = 0, fs_hz: float = 128.0, *, events: bool = True,
              blink_fraction: float = 0.5, gap_s: tuple[float, float] = (0.6, 2.5), **eeg_kwargs) -> SynthEEGRecording:
    """A whole synthetic recording (batch helper for the CLI and benchmarks)."""
    if duration_s <= 0:
        raise DecodingError("duration must be positive")
    eeg = SyntheticEEG(fs_hz, seed, **eeg_kwargs)
    if events:
        schedule_eye_events(eeg, duration_s, seed, blink_fraction=blink_fraction, gap_s=gap_s)
    n = int(round(duration_s * fs_hz))
    data = eeg.generate(n)
    times = np.arange(n) / fs_hz
    return SynthEEGRecording(times, data, eeg.channels, eeg.fs_hz, list(eeg.truth))


# --- performance metrics --------------------------------------------------------

#: Mean (engagement, meditation, excitement) per thought: mental arithmetic raises
#: engagement and excitement and lowers meditation; a relaxed neutral thought the reverse.
THOUGHT_MEANS = {
    "aggregate": (0.70, 0.35, 0.55),
    "disperse": (0.45, 0.65, 0.35),
}


class SyntheticMetrics:
    """Incremental Emotiv-like performance metrics (engagement, meditation, excitement).

    Value = thought mean + session offset (drawn once per seed: the session-to-session
    drift) + slow wander (Ornstein-Uhlenbeck, std ``wander``, time constant
    ``wander_tau_s``) + per-sample noise (std ``noise``), following a change of thought
    with a first-order lag ``response_s``, clipped to [0, 1]. Missing values (NaN, the
    stream's nulls) for the first ``inactive_s`` and in random dropout spells of 1-3 s
    (``dropouts_per_min``). Rate ``rate_hz``: 2 Hz like the licensed stream, or faster.
    """

    def __init__(self, rate_hz: float = 2.0, seed: int = 0, *, thought: str = "disperse",
                 noise: float = 0.03, wander: float = 0.02, wander_tau_s: float = 20.0,
                 session_drift: float = 0.04, response_s: float = 0.25, inactive_s: float = 0.0,
                 dropouts_per_min: float = 0.5, t0_s: float = 0.0) -> None:
        if rate_hz <= 0:
            raise DecodingError("metrics rate must be positive")
        self.rate_hz = float(rate_hz)
        self._check_thought(thought)
        self.thought = thought
        setup = np.random.default_rng([seed, 10])
        common = session_drift * setup.standard_normal(3)
        self.means = {th: np.clip(np.array(mu) + common + 0.5 * session_drift * setup.standard_normal(3), 0.05, 0.95)
                      for th, mu in THOUGHT_MEANS.items()}
        self._rng_noise = np.random.default_rng([seed, 11])
        self._rng_wander = np.random.default_rng([seed, 12])
        self._rng_drop = np.random.default_rng([seed, 13])
        self.noise, self.wander, self.wander_tau_s = float(noise), float(wander), float(wander_tau_s)
        self.response_s = float(response_s)
        self.inactive_s = float(inactive_s)
        self.dropouts_per_min = float(dropouts_per_min)
        self._level = self.means[thought].copy()
        self._wander = self.wander * self._rng_wander.standard_normal(3)
        self._drop_until = -math.inf
        self.t0_s = float(t0_s)
        self.n_generated = 0

    @staticmethod
    def _check_thought(thought: str) -> None:
        if thought not in THOUGHTS:
            raise DecodingError(f"unknown thought {thought!r}; use 'aggregate' or 'disperse'")

    @property
    def time_s(self) -> float:
        return self.t0_s + self.n_generated / self.rate_hz

    def set_thought(self, thought: str) -> None:
        """From the next sample on, the person thinks ``thought``."""
        self._check_thought(thought)
        self.thought = thought

    def generate(self, n_samples: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Next n samples: (times_s (n,), values (n, 3) with NaN where missing, thoughts (n,))."""
        n = max(int(n_samples), 0)
        dt = 1.0 / self.rate_hz
        lag = 1.0 - math.exp(-dt / self.response_s) if self.response_s > 0 else 1.0
        rho = math.exp(-dt / self.wander_tau_s)
        eps = self._rng_noise.standard_normal((n, 3))
        wz = self._rng_wander.standard_normal((n, 3))
        u = self._rng_drop.random((n, 2))
        target = self.means[self.thought]
        p_drop = self.dropouts_per_min * dt / 60.0
        times = self.t0_s + (self.n_generated + np.arange(n)) * dt
        vals = np.empty((n, 3))
        level, wan = self._level, self._wander
        for i in range(n):
            level = level + (target - level) * lag
            wan = rho * wan + self.wander * math.sqrt(1 - rho * rho) * wz[i]
            vals[i] = level + wan + self.noise * eps[i]
            t = times[i]
            if u[i, 0] < p_drop and t >= self._drop_until:
                self._drop_until = t + 1.0 + 2.0 * u[i, 1]
            if t < self.inactive_s or t < self._drop_until:
                vals[i] = np.nan
        self._level, self._wander = level, wan
        self.n_generated += n
        np.clip(vals, 0.0, 1.0, out=vals)
        return times, vals, np.full(n, self.thought, dtype=object)

    def generate_until(self, t_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """All samples with time < t_s not yet generated."""
        n = int(math.ceil((t_s - self.t0_s) * self.rate_hz - 1e-9)) - self.n_generated
        return self.generate(max(n, 0))


def parse_schedule(text: str) -> list[tuple[str, float]]:
    """'disperse:15,aggregate:15' -> [('disperse', 15.0), ('aggregate', 15.0)]."""
    out = []
    for part in [p.strip() for p in text.split(",") if p.strip()]:
        name, sep, dur = part.partition(":")
        try:
            seconds = float(dur)
        except ValueError:
            seconds = float("nan")
        if not sep or name not in THOUGHTS or not (seconds > 0):
            raise DecodingError(f"bad schedule entry {part!r}; write thought:seconds, e.g. disperse:15,aggregate:15")
        out.append((name, seconds))
    if not out:
        raise DecodingError("empty schedule; write e.g. disperse:15,aggregate:15")
    return out


def synth_metrics(schedule: Sequence[tuple[str, float]], seed: int = 0, rate_hz: float = 2.0,
                  **kwargs) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A whole metrics recording following ``schedule``: (times, values, cues)."""
    gen = SyntheticMetrics(rate_hz, seed, thought=schedule[0][0], **kwargs)
    parts = []
    t = 0.0
    for thought, seconds in schedule:
        gen.set_thought(thought)
        t += seconds
        parts.append(gen.generate_until(t))
    times = np.concatenate([p[0] for p in parts])
    vals = np.concatenate([p[1] for p in parts])
    cues = np.concatenate([p[2] for p in parts])
    return times, vals, cues
