"""The simulated person (``--user simulated``): a user made of synthetic signals and the real decoders.

What the person does, in order (the paper's protocol):

1. **Calibration** (:meth:`SimulatedPerson.calibrate`, once, before the mission): timed
   slides cue ``disperse, aggregate, disperse, aggregate, disperse`` for
   ``calibration_s / 5`` each (two switches each way); the person follows each slide
   after its reaction time, the synthetic Emotiv metrics follow the thought, and the
   HMM trains on them (``decoding.thoughts.train_thought_model``: Baum-Welch, states
   assigned to thoughts by the cue match). Calibration takes the ``calibration_s`` just
   before plant time 0, so the metrics source, its session offset and its slow wander
   carry on into the mission, as with a real headset. The headset's EEG streams during
   calibration too (blinks only: the person looks at the slides), which warms up the
   EOG decoder's baseline; what it decodes then is not used.
2. **Online**, at each control tick (:meth:`SimulatedPerson.intent`): the person *sees*
   the swarm as it was ``reaction_time_s - reaction_jitter_s / 2`` ago (centroid and
   spread; the centroid with a slowly varying misjudgement of std
   ``perception_noise_m``), judges from that which leg the swarm is on (its own
   :class:`RouteProgress`, turning once it sees the swarm at the corner: the runner's
   ``progress`` argument is not read), and wants:
   the thought ``intended_thought`` gives for what it sees (aggregate before and on the
   narrow leg) and the leg's command. It looks the commanded way (left -> left, right
   -> right, forward -> up, backward -> down) when the swarm does not visibly move that
   way (judged from the perceived centroid over ``motion_window_s``) and either the
   command is new (a new leg), or the swarm has visibly gone another way for
   WRONG_WAY_CONFIRM_S once the last command had time to show (an unintended or
   misdecoded command: corrected at once), or it has not been seen following for
   ``retry_after_s`` (a missed command, a stalled swarm: repeated); never faster than
   ``min_command_interval_s``. The look starts up to ``reaction_jitter_s`` after the
   decision (mean delay from sight to look: ``reaction_time_s``). It blinks and makes
   unintended saccades at random (Poisson, never overlapping another eye event). The EEG (128 Hz) and metrics (2 Hz)
   are generated up to the tick's time and pushed, in time order, into the streaming
   decoders (``make_eog_decoder`` robust method, ``ThoughtDecoder``): their output, not
   the person's intent, is the :class:`Intent` returned.

The decoded thought before the first metric sample is ``disperse`` (p_aggregate 0). A
command is returned only on the tick its eye movement is decoded (the controller's
DriftLatch holds it). Every random stream is seeded from ``seed`` and is drawn in tick
order from what has been seen so far, so the output at time t depends only on the poses
up to t (causal) and one seed gives one run.
"""
from __future__ import annotations

import math
import time
from bisect import bisect_right
from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from bsi_mj.maps import MapSpec
from bsi_mj.mission import Intent, RouteProgress, intended_thought
from decoding.eog import make_eog_decoder
from decoding.scoring import MATCH_BEFORE_S, thought_accuracy
from decoding.synthetic import SACCADE_S, SyntheticEEG, SyntheticMetrics
from decoding.thoughts import ThoughtDecoder, train_thought_model

#: Eye command -> gaze direction (overview camera: forward = up the screen).
COMMAND_GAZE = {"forward": "up", "backward": "down", "left": "left", "right": "right"}
GAZE_COMMAND = {gaze: command for command, gaze in COMMAND_GAZE.items()}

#: A decoded eye movement counts for a true saccade of the same direction if it comes at
#: most MATCH_BEFORE_S before or this long after the saccade's onset. The robust decoder
#: reports a look left/right when F7 - F8 crosses its threshold (about 0.1 s after onset),
#: up/down 0.25 s after AF3 + AF4 crosses its lower bound (about 0.35 s after onset).
EYE_MATCH_AFTER_S = 0.6

#: Least time between the end of one eye event and the start of the next (the decoder
#: re-arms once the signal is back near baseline and 0.25 s have passed).
EYE_GAP_S = 0.35

#: Calibration: the cue sequence (two switches each way, as the paper asks).
CALIBRATION_CUES = ("disperse", "aggregate", "disperse", "aggregate", "disperse")

#: The swarm "visibly moves" along an axis when its perceived speed is at least this
#: fraction of the map's drift speed.
MOVING_FRACTION = 0.5

#: The person corrects a swarm visibly moving another way than it wants once it has seen
#: that for this long (a glimpse of a noisy motion is not enough), without waiting for
#: retry_after_s: that undoes an unintended or misdecoded command.
WRONG_WAY_CONFIRM_S = 0.3

#: Default perception noise: this fraction of the narrow passage's width (campus 3.6 m ->
#: 0.18 m, lab 0.55 m -> 0.0275 m): the person judges positions relative to what it sees.
PERCEPTION_NOISE_FRACTION = 0.05


@dataclass(frozen=True)
class PersonParams:
    """The simulated person's settings (all have defaults; see the module docstring).

    reaction_time_s: mean delay from what the person sees to its eye command (perception
        lags by reaction_time_s - reaction_jitter_s / 2, the look starts 0..jitter later).
        0.7 s: a choice reaction plus a saccade's latency, within the brief's 0.5-1 s.
    reaction_jitter_s: spread of that delay (uniform), 0.2 s.
    perception_noise_m: std of the person's misjudgement of the swarm's centroid (an
        Ornstein-Uhlenbeck error with time constant perception_noise_tau_s, since a
        misjudgement persists); None = 5 % of the map's narrow passage width.
    motion_window_s: the person judges which way the swarm moves over the last 1 s.
    blink_rate_per_min: 15/min, a typical resting blink rate.
    unintended_saccade_rate_per_min: looks the person did not mean as commands, 1/min.
    gaze_dwell_s: how long a look is held before the eyes return (uniform range).
    eeg_noise_uV: background EEG rms per channel (SyntheticEEG's background_uV).
    metric_noise: per-sample noise of the performance metrics (std, metric units 0..1).
    metric_dropouts_per_min: null spells of the metrics stream (1-3 s each).
    calibration_s: length of the cued calibration (>= 20 s: five cue segments).
    retry_after_s: repeat a command after this long if the swarm does not follow it.
    min_command_interval_s: the person never commands faster than this.
    metrics_rate_hz: performance metrics rate (Emotiv's licensed stream: 2 Hz).
    eeg_rate_hz: EEG sample rate (EPOC: 128 Hz).
    eog_method: the EOG decoder ('robust', the default, or 'paper').
    """

    reaction_time_s: float = 0.7
    reaction_jitter_s: float = 0.2
    perception_noise_m: float | None = None
    perception_noise_tau_s: float = 10.0
    motion_window_s: float = 1.0
    blink_rate_per_min: float = 15.0
    unintended_saccade_rate_per_min: float = 1.0
    gaze_dwell_s: tuple[float, float] = (0.4, 1.0)
    eeg_noise_uV: float = 5.0
    metric_noise: float = 0.03
    metric_dropouts_per_min: float = 0.5
    calibration_s: float = 60.0
    retry_after_s: float = 2.5
    min_command_interval_s: float = 1.0
    metrics_rate_hz: float = 2.0
    eeg_rate_hz: float = 128.0
    eog_method: str = "robust"

    def __post_init__(self) -> None:
        def bad(name: str, rule: str) -> ValueError:
            return ValueError(f"person parameter {name} = {getattr(self, name)!r}: {rule}")

        for f in fields(self):
            value = getattr(self, f.name)
            if f.name in ("gaze_dwell_s", "eog_method") or value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
                raise bad(f.name, "must be a finite number")
            if value < 0:
                raise bad(f.name, "must not be negative")
        for name in ("perception_noise_tau_s", "motion_window_s", "retry_after_s", "metrics_rate_hz"):
            if getattr(self, name) <= 0:
                raise bad(name, "must be positive")
        if self.reaction_jitter_s > 2 * self.reaction_time_s:
            raise bad("reaction_jitter_s", f"must be at most twice reaction_time_s ({self.reaction_time_s})")
        if self.calibration_s < 20:
            raise bad("calibration_s", "must be at least 20 s (five cued segments of 4 s or more)")
        if self.eeg_rate_hz < 64:
            raise bad("eeg_rate_hz", "must be at least 64 Hz (EPOC: 128 or 256 Hz)")
        if self.metric_noise > 0.5:
            raise bad("metric_noise", "must be at most 0.5 (metrics live in [0, 1])")
        dwell = self.gaze_dwell_s
        if (not isinstance(dwell, tuple) or len(dwell) != 2
                or not all(isinstance(v, (int, float)) and math.isfinite(v) for v in dwell)
                or not 0.1 <= dwell[0] <= dwell[1] <= 5.0):
            raise bad("gaze_dwell_s", "must be a (low, high) pair with 0.1 <= low <= high <= 5 s")
        if self.eog_method not in ("robust", "paper"):
            raise bad("eog_method", "must be 'robust' or 'paper'")


@dataclass(frozen=True)
class CalibrationReport:
    """How the thought model's training went."""

    n_iter: int
    converged: bool
    stop_reason: str
    log_likelihood: float
    state_thoughts: tuple[str, ...]
    match_score: float
    n_samples: int
    n_missing: int
    duration_s: float
    cues: tuple[str, ...]
    eye_events_during_calibration: int
    train_time_s: float

    def to_dict(self) -> dict:
        d = asdict(self)
        d["state_thoughts"], d["cues"] = list(self.state_thoughts), list(self.cues)
        return d


@dataclass(frozen=True)
class CalibrationData:
    """The calibration's metrics as recorded: times (plant clock, negative), values, cues."""

    times_s: np.ndarray      # (T,)
    values: np.ndarray       # (T, 3), NaN for nulls
    cues: np.ndarray         # (T,) of 'disperse' / 'aggregate' (the slide shown)
    thoughts: np.ndarray     # (T,) what the person was actually thinking


@dataclass
class PersonTick:
    """What happened in one control tick, for the trial log."""

    time_s: float
    true_thought: str                       # what the person is thinking
    true_command: str                       # the command the person currently wants
    decoded_thought: str
    decoded_command: str | None
    p_aggregate: float
    leg: int                                # the leg the person believes the swarm is on
    perceived_centroid_m: np.ndarray        # (2,)
    perceived_spread_m: float
    eeg_time_s: np.ndarray                  # (n,)
    eeg_uV: np.ndarray                      # (n, 14)
    metrics_time_s: np.ndarray              # (k,)
    metrics: np.ndarray                     # (k, 3), NaN for nulls
    decoded_events: list[tuple[float, str]] = field(default_factory=list)
    true_events: list[tuple[float, str, str]] = field(default_factory=list)  # (onset, kind, direction)


class _History:
    """Time-stamped values, appended in time order; linear interpolation at any past time."""

    def __init__(self, keep_s: float) -> None:
        self.keep_s = keep_s
        self.t: list[float] = []
        self.v: list[np.ndarray] = []

    def append(self, t: float, v: np.ndarray) -> None:
        self.t.append(t)
        self.v.append(v)
        if len(self.t) > 4096 and self.t[2048] < t - self.keep_s:
            del self.t[:2048], self.v[:2048]

    def at(self, t: float) -> np.ndarray:
        ts = self.t
        i = bisect_right(ts, t)
        if i == 0:
            return self.v[0]
        if i == len(ts):
            return self.v[-1]
        t0, t1 = ts[i - 1], ts[i]
        w = (t - t0) / (t1 - t0) if t1 > t0 else 1.0
        return self.v[i - 1] + w * (self.v[i] - self.v[i - 1])


_NO_TIMES = np.empty(0)
_NO_METRICS = np.empty((0, 3))
_NO_TIMES.flags.writeable = False
_NO_METRICS.flags.writeable = False


def _axis_command(v: np.ndarray) -> str:
    if abs(v[0]) >= abs(v[1]):
        return "right" if v[0] > 0 else "left"
    return "forward" if v[1] > 0 else "backward"


class SimulatedPerson:
    """A simulated BSI user: synthetic EEG and metrics through the real decoders (see module doc)."""

    name = "simulated"

    def __init__(self, map_spec: MapSpec, seed: int = 0, params: PersonParams | None = None) -> None:
        self.map = map_spec
        self.seed = int(seed)
        if self.seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        self.params = p = params if params is not None else PersonParams()
        if not isinstance(p, PersonParams):
            raise ValueError("params must be a PersonParams")
        narrow_width = 2.0 * float(min(map_spec.narrow.half_size_m))
        self.perception_noise_m = (PERCEPTION_NOISE_FRACTION * narrow_width
                                   if p.perception_noise_m is None else float(p.perception_noise_m))
        self.perception_delay_s = p.reaction_time_s - 0.5 * p.reaction_jitter_s
        self._moving_speed = MOVING_FRACTION * map_spec.drift_speed_m_s
        # how long a command takes to show in what the person sees: decoding and the swarm's
        # turn (about 0.5 s), the perception lag and the motion-judging window
        self._settle_s = self.perception_delay_s + p.motion_window_s + 0.5
        t_start = -p.calibration_s
        self.eeg = SyntheticEEG(p.eeg_rate_hz, self.seed, background_uV=p.eeg_noise_uV, t0_s=t_start)
        # the stream is active from the calibration's start (its ~40 s inactive spell is over)
        self.metrics_source = SyntheticMetrics(p.metrics_rate_hz, self.seed, thought="disperse",
                                               noise=p.metric_noise, dropouts_per_min=p.metric_dropouts_per_min,
                                               inactive_s=-math.inf, t0_s=t_start)
        self.eog = make_eog_decoder(p.eog_method, p.eeg_rate_hz, self.eeg.channels, t0_s=t_start)
        # independent random streams: what the person sees, when it blinks or looks astray,
        # and how it times its commands do not disturb each other
        self._rng_seen = np.random.default_rng([self.seed, 100])
        self._rng_blink = np.random.default_rng([self.seed, 101])
        self._rng_astray = np.random.default_rng([self.seed, 102])
        self._rng_act = np.random.default_rng([self.seed, 103])
        blink_rate = p.blink_rate_per_min / 60.0
        astray_rate = p.unintended_saccade_rate_per_min / 60.0
        self._blink_rate, self._astray_rate = blink_rate, astray_rate
        self._next_blink = t_start + self._rng_blink.exponential(1 / blink_rate) if blink_rate > 0 else math.inf
        self._next_astray = 0.0 + self._rng_astray.exponential(1 / astray_rate) if astray_rate > 0 else math.inf
        self._busy_until = -math.inf            # eyes occupied (event plus gap) until then
        self.calibration: CalibrationReport | None = None
        self.calibration_metrics: CalibrationData | None = None
        self.model = None
        self.thought_decoder: ThoughtDecoder | None = None
        # online state
        keep = p.reaction_time_s + p.motion_window_s + 2.0
        self._seen_true = _History(keep)        # true (centroid x, y, spread) per tick
        self._perceived = _History(keep)        # perceived centroid per tick
        # the person anticipates its own lag: it turns when it sees the swarm one reaction
        # time of drift before a corner, but never earlier than the route's own rule counts
        # the corner as passed (so a turn cannot end a leg short of it)
        lead_m = min(map_spec.waypoint_tolerance_m, map_spec.drift_speed_m_s * p.reaction_time_s)
        self._route = RouteProgress(replace(map_spec, waypoint_tolerance_m=lead_m))
        self._noise = None
        self._last_t: float | None = None
        self._planned_thought = "disperse"
        self._thought_switches: list[tuple[float, str]] = []
        self._last_command: str | None = None
        self._last_command_t = -math.inf
        self._seen_ok_t = -math.inf             # last time the swarm was seen going the wanted way
        self._wrong_since = math.inf            # since when it is seen going another way
        self._decoded_thought = "disperse"
        self._p_aggregate = 0.0
        self._pending_truth: list[tuple[float, str, str]] = []   # committed, onset not yet generated
        self.last_tick: PersonTick | None = None
        # running statistics
        self._ticks = 0
        self._thought_hits = 0
        self._times: list[float] = []
        self._true_thoughts: list[str] = []
        self._decoded_thoughts: list[str] = []
        self.true_events: list[tuple[float, str, str]] = []      # online (onset, kind, direction)
        self.decoded_events: list[tuple[float, str]] = []        # online (time, direction)
        self._cost_s = 0.0
        self._cost_ticks = 0
        self._max_cost_s = 0.0

    # --- calibration -------------------------------------------------------------

    def calibrate(self) -> CalibrationReport:
        """The cued calibration and HMM training (once; later calls return the same report)."""
        if self.calibration is not None:
            return self.calibration
        p = self.params
        t_start = -p.calibration_s
        seg = p.calibration_s / len(CALIBRATION_CUES)
        gen = self.metrics_source
        parts = []
        for k, cue in enumerate(CALIBRATION_CUES):
            if k > 0:                             # the person follows the slide after its reaction
                react = p.reaction_time_s + self._rng_act.uniform(-0.5, 0.5) * p.reaction_jitter_s
                parts.append(gen.generate_until(t_start + k * seg + react))
            gen.set_thought(cue)
        parts.append(gen.generate_until(0.0))
        times = np.concatenate([q[0] for q in parts])
        values = np.concatenate([q[1] for q in parts])
        thoughts = np.concatenate([q[2] for q in parts])
        slide = np.minimum(((times - t_start) // seg).astype(int), len(CALIBRATION_CUES) - 1)
        cues = np.array(CALIBRATION_CUES, dtype=object)[slide]
        self.calibration_metrics = CalibrationData(times, values, cues, thoughts)
        # the EEG streams meanwhile: blinks only (the person watches the slides)
        while self._next_blink < 0.0:
            self._blink(self._next_blink)
        calib_events = self.eog.push(self.eeg.generate_until(0.0))
        self._pending_truth = [e for e in self._pending_truth if e[0] >= 0.0]
        start = time.perf_counter()
        self.model, report = train_thought_model(values, cues, seed=self.seed)
        train_s = time.perf_counter() - start
        self.thought_decoder = ThoughtDecoder(self.model)
        self.calibration = CalibrationReport(
            n_iter=report.n_iter, converged=report.converged, stop_reason=report.stop_reason,
            log_likelihood=float(report.log_likelihood), state_thoughts=tuple(self.model.state_thoughts),
            match_score=float(self.model.match_score), n_samples=int(values.shape[0]),
            n_missing=int(report.n_missing), duration_s=float(p.calibration_s), cues=CALIBRATION_CUES,
            eye_events_during_calibration=len(calib_events), train_time_s=train_s)
        return self.calibration

    # --- eye events --------------------------------------------------------------

    def _onset(self, wanted_s: float) -> float:
        return max(wanted_s, self._busy_until, self.eeg.time_s)

    def _blink(self, planned_s: float) -> None:
        onset = self._onset(planned_s)
        truth = self.eeg.add_blink(onset)
        self._busy_until = onset + truth.duration_s + EYE_GAP_S
        self._pending_truth.append((onset, "blink", ""))
        self._next_blink = planned_s + self._rng_blink.exponential(1 / self._blink_rate)

    def _look(self, onset: float, gaze: str, kind: str, rng: np.random.Generator) -> None:
        dwell = rng.uniform(*self.params.gaze_dwell_s)
        self.eeg.add_saccade(onset, gaze, dwell_s=dwell)
        self._busy_until = onset + dwell + 2 * SACCADE_S + EYE_GAP_S
        self._pending_truth.append((onset, kind, gaze))

    # --- online ------------------------------------------------------------------

    def intent(self, time_s: float, poses: np.ndarray, progress: RouteProgress | None = None) -> Intent:
        """The decoded intent at ``time_s`` from the poses (M, 3) the person sees now.

        ``progress`` (the runner's) is not read: the person judges the route itself.
        """
        if self.calibration is None:
            self.calibrate()
        start = time.perf_counter()
        p = self.params
        t = float(time_s)
        if self._last_t is not None and t < self._last_t:
            raise ValueError(f"time went backwards ({t} s after {self._last_t} s)")
        first = self._last_t is None
        dt = 0.0 if first else t - self._last_t
        self._last_t = t

        # perceive: the swarm as it was a reaction time ago, with a persistent misjudgement
        xy = np.asarray(poses, dtype=float)[:, :2]
        inv_m = 1.0 / xy.shape[0]
        centroid = xy.sum(axis=0) * inv_m
        d = xy - centroid
        spread = float(np.sqrt(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1]).sum()) * inv_m
        self._seen_true.append(t, np.array([centroid[0], centroid[1], spread]))
        sigma = self.perception_noise_m
        if first:
            self._noise = sigma * self._rng_seen.standard_normal(2)
        else:
            rho = math.exp(-dt / p.perception_noise_tau_s)
            self._noise = rho * self._noise + sigma * math.sqrt(1 - rho * rho) * self._rng_seen.standard_normal(2)
        seen = self._seen_true.at(t - self.perception_delay_s)
        perceived = seen[:2] + self._noise
        self._perceived.append(t, perceived)
        leg = self._route.update(perceived)
        velocity = (perceived - self._perceived.at(t - p.motion_window_s)) / p.motion_window_s
        moving = _axis_command(velocity) if np.hypot(*velocity) >= self._moving_speed else None

        # decide: thought for what it sees, command for the leg it believes the swarm is on
        want_thought = intended_thought(self._route, perceived)
        want = self._route.command
        if want_thought != self._planned_thought:
            self._planned_thought = want_thought
            self._thought_switches.append((t + self._rng_act.uniform(0, p.reaction_jitter_s), want_thought))
        if moving == want:
            self._seen_ok_t = t
        if moving is None or moving == want or t < self._last_command_t + self._settle_s:
            self._wrong_since = math.inf     # (a command just given has not shown yet)
        elif self._wrong_since == math.inf:
            self._wrong_since = t
        if (moving != want and t >= self._busy_until
                and t - self._last_command_t >= p.min_command_interval_s
                and (want != self._last_command                               # a new leg
                     or t - self._wrong_since >= WRONG_WAY_CONFIRM_S           # visibly going astray
                     or t - max(self._seen_ok_t, self._last_command_t) >= p.retry_after_s)):  # not following
            onset = self._onset(t + self._rng_act.uniform(0, p.reaction_jitter_s))
            self._look(onset, COMMAND_GAZE[want], "saccade", self._rng_act)
            self._last_command, self._last_command_t = want, onset
            self._wrong_since = math.inf

        # the eyes' own doings: blinks and unintended looks due before this tick's samples end
        while min(self._next_blink, self._next_astray) < t:
            if self._next_blink <= self._next_astray:
                self._blink(self._next_blink)
            else:
                gaze = ("left", "right", "up", "down")[int(self._rng_astray.integers(4))]
                self._look(self._onset(self._next_astray), gaze, "unintended", self._rng_astray)
                self._next_astray += self._rng_astray.exponential(1 / self._astray_rate)

        # signals up to now, in time order, into the decoders
        gen = self.metrics_source
        mparts = []
        while self._thought_switches and self._thought_switches[0][0] <= t:
            ts, th = self._thought_switches.pop(0)
            mparts.append(gen.generate_until(ts))
            gen.set_thought(th)
        if gen.time_s < t or not mparts:     # (most ticks have no metric sample due)
            mparts.append(gen.generate_until(t) if gen.time_s < t else (_NO_TIMES, _NO_METRICS, None))
        if len(mparts) == 1:
            m_times, m_vals = mparts[0][0], mparts[0][1]
        else:
            m_times = np.concatenate([q[0] for q in mparts])
            m_vals = np.concatenate([q[1] for q in mparts])
        if m_times.size:
            _, dec, p_agg = self.thought_decoder.push(m_vals)
            self._decoded_thought, self._p_aggregate = str(dec[-1]), float(p_agg[-1])
        k0 = self.eeg.n_generated
        eeg = self.eeg.generate_until(t)
        e_end = self.eeg.time_s
        events = self.eog.push(eeg) if eeg.shape[0] else []
        decoded = [(e.time_s, e.direction) for e in events]
        command = GAZE_COMMAND[decoded[-1][1]] if decoded else None
        truths = []
        if self._pending_truth:
            truths = [e for e in self._pending_truth if e[0] < e_end]
            if truths:
                self._pending_truth = [e for e in self._pending_truth if e[0] >= e_end]
        n = eeg.shape[0]
        eeg_times = self.eeg.t0_s + (k0 + np.arange(n)) / self.eeg.fs_hz if n else _NO_TIMES

        true_thought = gen.thought
        self._ticks += 1
        self._thought_hits += self._decoded_thought == true_thought
        self._times.append(t)
        self._true_thoughts.append(true_thought)
        self._decoded_thoughts.append(self._decoded_thought)
        self.true_events.extend(truths)
        self.decoded_events.extend(decoded)
        self.last_tick = PersonTick(
            time_s=t, true_thought=true_thought, true_command=want, decoded_thought=self._decoded_thought,
            decoded_command=command, p_aggregate=self._p_aggregate, leg=leg, perceived_centroid_m=perceived,
            perceived_spread_m=float(seen[2]), eeg_time_s=eeg_times, eeg_uV=eeg, metrics_time_s=m_times,
            metrics=m_vals, decoded_events=decoded, true_events=truths)
        cost = time.perf_counter() - start
        self._cost_s += cost
        self._cost_ticks += 1
        self._max_cost_s = max(self._max_cost_s, cost)
        return Intent(t, self._decoded_thought, command)

    # --- summary -------------------------------------------------------------------

    def eye_score(self, after_s: float = EYE_MATCH_AFTER_S, before_s: float = MATCH_BEFORE_S) -> dict:
        """Decoded eye movements against the true saccades (intended and unintended).

        The rule of decoding.scoring.score_eye_events (a detection takes the earliest
        unmatched true saccade of its direction with onset in [t - after_s, t + before_s]);
        saccades too close to the last tick to have been decoded yet are left out.
        """
        saccades = sorted(e for e in self.true_events if e[1] != "blink")
        blinks = [e[0] for e in self.true_events if e[1] == "blink"]
        used = [False] * len(saccades)
        fp_times = []
        for td, direction in sorted(self.decoded_events):
            for j, (onset, _, d) in enumerate(saccades):
                if not used[j] and d == direction and onset - before_s <= td <= onset + after_s:
                    used[j] = True
                    break
            else:
                fp_times.append(td)
        end = self._last_t if self._last_t is not None else 0.0
        counted = [j for j, s in enumerate(saccades) if used[j] or s[0] <= end - after_s]
        tp = sum(used)
        fn = len(counted) - tp
        fp = len(fp_times)
        intended = [j for j in counted if saccades[j][1] == "saccade"]
        blink_fp = sum(any(b - before_s <= f <= b + after_s for b in blinks) for f in fp_times)
        precision = tp / (tp + fp) if tp + fp else 1.0
        recall = tp / (tp + fn) if tp + fn else 1.0
        return {
            "eye_tp": tp, "eye_fp": fp, "eye_fn": fn,
            "eye_precision": precision, "eye_recall": recall,
            "eye_f1": 2 * precision * recall / (precision + recall) if precision + recall else 0.0,
            "command_recall": (sum(used[j] for j in intended) / len(intended)) if intended else 1.0,
            "blink_false_commands": blink_fp,
        }

    def stats(self) -> dict:
        """Running statistics over the run so far, plus the calibration report's fields."""
        out = {
            "ticks": self._ticks,
            "thought_accuracy": self._thought_hits / self._ticks if self._ticks else float("nan"),
            "thought_accuracy_scored": (thought_accuracy(np.array(self._times), self._decoded_thoughts,
                                                         self._true_thoughts) if self._ticks else float("nan")),
        }
        out |= self.eye_score()
        out |= {
            "commands_issued": sum(e[1] == "saccade" for e in self.true_events),
            "unintended_movements": sum(e[1] == "unintended" for e in self.true_events),
            "blinks": sum(e[1] == "blink" for e in self.true_events),
            "commands_decoded": len(self.decoded_events),
            "mean_tick_ms": 1e3 * self._cost_s / self._cost_ticks if self._cost_ticks else float("nan"),
            "max_tick_ms": 1e3 * self._max_cost_s,
            "perception_noise_m": self.perception_noise_m,
        }
        if self.calibration is not None:
            out |= {f"calibration_{k}": v for k, v in self.calibration.to_dict().items()}
        return out


def make_simulated_user(map_spec: MapSpec, seed: int = 0, params: PersonParams | None = None) -> SimulatedPerson:
    """A simulated person for ``map_spec`` (calibrates lazily on the first intent)."""
    return SimulatedPerson(map_spec, seed, params)
