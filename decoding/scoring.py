"""Scoring decoders against ground truth: eye-movement F1 and blink rejection, thought accuracy.

(Named ``scoring`` rather than ``metrics`` because "metrics" in this project means the
Emotiv performance metrics the thought decoder reads.)
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: A detection counts for a true saccade if it comes at most this long before / after its onset.
MATCH_BEFORE_S = 0.1
MATCH_AFTER_S = 1.5


@dataclass
class EventScore:
    tp: int
    fp: int
    fn: int
    blinks: int
    blinks_rejected: int

    @property
    def precision(self) -> float:
        return self.tp / (self.tp + self.fp) if self.tp + self.fp else 1.0

    @property
    def recall(self) -> float:
        return self.tp / (self.tp + self.fn) if self.tp + self.fn else 1.0

    @property
    def f1(self) -> float:
        p, r = self.precision, self.recall
        return 2 * p * r / (p + r) if p + r else 0.0

    @property
    def blink_rejection(self) -> float:
        return self.blinks_rejected / self.blinks if self.blinks else 1.0

    def summary(self) -> str:
        return (f"F1 {self.f1:.3f} (tp {self.tp}, fp {self.fp}, fn {self.fn}); "
                f"blinks rejected {self.blinks_rejected}/{self.blinks} ({100 * self.blink_rejection:.1f}%)")


def score_eye_events(detected: Sequence, truth: Sequence, *, before_s: float = MATCH_BEFORE_S,
                     after_s: float = MATCH_AFTER_S) -> EventScore:
    """Match detections (objects with time_s, direction) to true saccades one-to-one.

    A detection matches the earliest unmatched true saccade of the same direction whose
    onset lies in [t - after_s, t + before_s]. Unmatched detections are false positives,
    unmatched saccades false negatives. A blink is rejected when no false positive falls
    within [onset - before_s, onset + after_s].
    """
    det = sorted(detected, key=lambda e: e.time_s)
    sacc = sorted([t for t in truth if t.event == "saccade"], key=lambda t: t.time_s)
    blinks = [t for t in truth if t.event == "blink"]
    used = [False] * len(sacc)
    fps = []
    tp = 0
    for e in det:
        hit = None
        for j, s in enumerate(sacc):
            if used[j] or s.direction != e.direction:
                continue
            if s.time_s - before_s <= e.time_s <= s.time_s + after_s:
                hit = j
                break
        if hit is None:
            fps.append(e.time_s)
        else:
            used[hit] = True
            tp += 1
    fp_t = np.array(fps)
    rejected = sum(1 for b in blinks
                   if not np.any((fp_t >= b.time_s - before_s) & (fp_t <= b.time_s + after_s)))
    return EventScore(tp, len(fps), len(sacc) - tp, len(blinks), rejected)


def scored_mask(times_s: np.ndarray, truth: Sequence[str], *, skip_start_s: float = 2.0,
                skip_after_switch_s: float = 1.0) -> np.ndarray:
    """Samples that count for thought accuracy: after the first ``skip_start_s`` and not
    within ``skip_after_switch_s`` after a change of the true thought."""
    times_s = np.asarray(times_s, dtype=float)
    truth = np.asarray(truth, dtype=object)
    mask = times_s >= times_s[0] + skip_start_s if times_s.size else np.zeros(0, bool)
    switches = times_s[1:][truth[1:] != truth[:-1]]
    for ts in switches:
        mask &= ~((times_s >= ts) & (times_s < ts + skip_after_switch_s))
    return mask


def thought_accuracy(times_s: np.ndarray, decoded: Sequence[str], truth: Sequence[str], **skip) -> float:
    """Fraction of scored samples (see :func:`scored_mask`) whose decoded thought is the true one."""
    mask = scored_mask(times_s, truth, **skip)
    dec = np.asarray(decoded, dtype=object)
    tru = np.asarray(truth, dtype=object)
    return float(np.mean(dec[mask] == tru[mask])) if mask.any() else float("nan")
