"""The thought decoder: train an HMM on a cued calibration, map states to thoughts, decode online.

Training follows the paper: Baum-Welch on the three performance metrics of a calibration
in which the user switches between the two thoughts, cued; the states are then assigned
to thoughts by the assignment whose smoothed posterior gamma(t) best matches the cue
sequence. Online decoding is the causal forward filter, h(t) = argmax of the posterior.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import numpy as np

from decoding.channels import METRICS, THOUGHTS
from decoding.errors import CalibrationError
from decoding.hmm import FitReport, GaussianHMM, HMMFilter, fit_hmm

#: Below this match score (mean posterior mass on the cued thought) the states do not
#: follow the cues and the model would decode nonsense: training refuses it.
MIN_MATCH = 0.75

#: A metric whose calibration standard deviation is below this is flat (dead stream).
MIN_METRIC_STD = 1e-6


@dataclass
class Assignment:
    """state_thoughts[k] is the thought of HMM state k; score = mean_t gamma(t)[cued thought]."""

    state_thoughts: list[str]
    score: float


def assign_states(gamma: np.ndarray, cues: np.ndarray, thoughts: tuple[str, ...] = THOUGHTS) -> Assignment:
    """The paper's rule: the state-to-thought map whose gamma(t) best matches the cues.

    Every map in which each thought gets at least one state is tried; the score of a map
    is the average over time of the posterior mass on states of the cued thought.
    Samples without a cue (empty) are ignored.
    """
    gamma = np.asarray(gamma, dtype=float)
    cues = np.asarray(cues, dtype=object)
    m = gamma.shape[1]
    if m < len(thoughts):
        raise CalibrationError(f"{m} states cannot represent {len(thoughts)} thoughts; use --states >= {len(thoughts)}")
    cue_idx = np.array([thoughts.index(c) if c in thoughts else -1 for c in cues])
    used = cue_idx >= 0
    onehot = np.zeros((used.sum(), len(thoughts)))
    onehot[np.arange(used.sum()), cue_idx[used]] = 1.0
    g = gamma[used]
    best: Assignment | None = None
    for mapping in itertools.product(range(len(thoughts)), repeat=m):
        if len(set(mapping)) < len(thoughts):
            continue
        mass = np.zeros((g.shape[0], len(thoughts)))
        for k, c in enumerate(mapping):
            mass[:, c] += g[:, k]
        score = float((mass * onehot).sum(axis=1).mean())
        if best is None or score > best.score:
            best = Assignment([thoughts[c] for c in mapping], score)
    assert best is not None
    return best


@dataclass
class ThoughtModel:
    """A trained thought decoder: the HMM, which thought each state is, and how training went."""

    hmm: GaussianHMM
    state_thoughts: list[str]
    match_score: float
    features: tuple[str, ...] = METRICS
    training: dict = field(default_factory=dict)

    def aggregate_states(self) -> np.ndarray:
        return np.array([t == "aggregate" for t in self.state_thoughts])


def check_calibration(X: np.ndarray, cues: np.ndarray, min_segments: int = 2) -> dict:
    """Refuse calibrations that cannot give a trustworthy model; returns counts.

    Needs both cues, each in at least ``min_segments`` separate cued segments (the paper's
    "switch at least twice": two cycles), and no flat metric.
    """
    cues = np.asarray(cues, dtype=object)
    present = [t for t in THOUGHTS if np.any(cues == t)]
    unknown = sorted({str(c) for c in cues} - set(THOUGHTS) - {""})
    if unknown:
        raise CalibrationError(f"unknown cue value(s) {', '.join(unknown)}; cues must be 'aggregate' or 'disperse'")
    if len(present) < 2:
        have = present[0] if present else "none"
        raise CalibrationError(f"calibration has only one cue ({have}); it must alternate "
                               "between 'aggregate' and 'disperse' at least twice")
    labelled = cues[cues != ""]
    seg_starts = np.flatnonzero(np.r_[True, labelled[1:] != labelled[:-1]])
    counts = {t: int(np.sum(labelled[seg_starts] == t)) for t in THOUGHTS}
    if min(counts.values()) < min_segments:
        raise CalibrationError(
            f"calibration is shorter than {min_segments} cycles ({counts['disperse']} disperse and "
            f"{counts['aggregate']} aggregate segments); record at least {min_segments} of each")
    valid = ~np.isnan(X).any(axis=1)
    for j, name in enumerate(METRICS[: X.shape[1]]):
        col = X[valid, j]
        if col.size and float(np.std(col)) < MIN_METRIC_STD:
            raise CalibrationError(f"metric '{name}' is constant ({col[0]:g}) over the calibration; "
                                   "the stream is dead or inactive: check the headset and re-record")
    for t in THOUGHTS:
        if int(np.sum(valid & (cues == t))) < 4:
            raise CalibrationError(f"fewer than 4 complete samples cued '{t}' (gaps?); record a longer calibration")
    return {"segments": counts, "n_missing": int((~valid).sum())}


def train_thought_model(
    X: np.ndarray,
    cues: np.ndarray,
    *,
    n_states: int = 2,
    tol: float = 1e-4,
    max_iter: int = 200,
    seed: int | None = 0,
    min_match: float = MIN_MATCH,
) -> tuple[ThoughtModel, FitReport]:
    """Train on calibration metrics X (T, 3) with cues (T,) of 'aggregate'/'disperse'.

    Rows with NaN (metric inactive) are treated as missing by Baum-Welch and counted.
    Raises CalibrationError for a calibration that cannot give a trustworthy model,
    including one whose best state assignment matches the cues worse than ``min_match``.
    """
    X = np.asarray(X, dtype=float)
    cues = np.asarray(cues, dtype=object)
    if X.ndim != 2 or X.shape[1] != len(METRICS) or cues.shape != (X.shape[0],):
        raise CalibrationError(f"calibration must be (samples, {len(METRICS)}) metrics with one cue per sample")
    info = check_calibration(X, cues)
    hmm, report = fit_hmm(X, n_states, tol=tol, max_iter=max_iter, seed=seed)
    gamma = hmm.smooth(X)
    assignment = assign_states(gamma, cues)
    if assignment.score < min_match:
        raise CalibrationError(
            f"the HMM states do not follow the cues (match {assignment.score:.2f} < {min_match:.2f}); "
            "the two thoughts are not separable in this calibration: re-record it")
    training = report.to_dict() | {"match_score": assignment.score, "segments": info["segments"],
                                   "n_samples": int(X.shape[0]), "seed": seed, "tol": tol}
    return ThoughtModel(hmm, assignment.state_thoughts, assignment.score, METRICS, training), report


def check_decodable(X: np.ndarray, min_samples: int = 10) -> int:
    """Refuse a metrics recording with a dead (constant) metric; returns the number of
    missing rows. A flat stream would decode to whatever state its value favours,
    silently; a recording this short (< ``min_samples`` valid rows) is not checked."""
    X = np.asarray(X, dtype=float)
    valid = ~np.isnan(X).any(axis=1)
    if valid.sum() >= min_samples:
        for j, name in enumerate(METRICS[: X.shape[1]]):
            if float(np.std(X[valid, j])) < MIN_METRIC_STD:
                raise CalibrationError(f"metric '{name}' is constant ({X[valid, j][0]:g}) over the recording; "
                                       "the stream is dead or inactive: check the headset")
    return int((~valid).sum())


class ThoughtDecoder:
    """Online thought decoding: push metric rows, get (thought, p_aggregate) per row.

    Wraps :class:`HMMFilter` (causal, explicit state); p_aggregate is the filtered
    posterior mass on the states assigned to 'aggregate', the thought is argmax state's.
    """

    def __init__(self, model: ThoughtModel) -> None:
        self.model = model
        self.filter = HMMFilter(model.hmm)
        self._agg = model.aggregate_states()
        self._thoughts = np.array(model.state_thoughts, dtype=object)

    def reset(self) -> None:
        self.filter.reset()

    def push(self, observations: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Returns (posteriors (n, m), thoughts (n,) str, p_aggregate (n,))."""
        post = self.filter.push(observations)
        if post.shape[0] == 0:
            return post, np.empty(0, dtype=object), np.empty(0)
        state = post.argmax(axis=1)
        return post, self._thoughts[state], post[:, self._agg].sum(axis=1)
