"""Decoding sub-commands: ``synth`` (eeg|metrics), ``train``, ``decode`` (thought|eog).

Thin layer over ``decoding``: parse arguments, read and write files, print what was done.
Bad input raised by ``decoding`` (its ValueError subclasses) becomes a UsageError: one
line, exit code 2. Outputs are written as the command goes. No mujoco here.
"""
from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from bsi_mj.errors import UsageError
from decoding import eog as eog_mod
from decoding.channels import METRICS
from decoding.errors import DecodingError
from decoding.hmm_io import load_model, save_model
from decoding.recordings import (CSVWriter, eeg_rows, metrics_rows, read_eeg, read_metrics,
                                 read_truth_csv, write_edf, write_truth_csv)
from decoding.scoring import score_eye_events, thought_accuracy
from decoding.synthetic import SyntheticEEG, SyntheticMetrics, parse_schedule, schedule_eye_events
from decoding.thoughts import MIN_MATCH, ThoughtDecoder, check_decodable, train_thought_model


def _guard(fn):
    """Run a handler, turning decoding's input errors and file errors into UsageError."""
    def run(args):
        try:
            return fn(args)
        except DecodingError as exc:
            raise UsageError(str(exc)) from None
        except OSError as exc:
            raise UsageError(f"{exc.filename or 'file'}: {exc.strerror}") from None
    return run


def _positive(kind):
    def parse(text):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
        if not v > 0 or (isinstance(v, float) and not math.isfinite(v)):
            raise argparse.ArgumentTypeError(f"must be positive: {text!r}")
        return v
    return parse


def _nonneg(text):
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (v >= 0 and math.isfinite(v)):
        raise argparse.ArgumentTypeError(f"must be >= 0: {text!r}")
    return v


def register(subparsers) -> None:
    """Add synth, train and decode to the main parser's subparsers."""
    synth = subparsers.add_parser("synth", help="write synthetic EEG or performance metrics")
    ssub = synth.add_subparsers(dest="what", required=True)
    e = ssub.add_parser("eeg", help="14-channel EPOC EEG (uV) with eye events and their ground truth")
    e.add_argument("--duration", type=_positive(float), required=True, help="seconds")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--out", required=True, help="EEG file (.csv, or .edf)")
    e.add_argument("--events", help="ground-truth eye events CSV (time,event,direction,amplitude_uV,duration_s)")
    e.add_argument("--rate", type=_positive(float), default=128.0, help="sample rate Hz (128 or 256)")
    e.add_argument("--drift-uV", type=_nonneg, default=100.0, help="electrode drift amplitude (uV)")
    e.add_argument("--noise-uV", type=_nonneg, default=5.0, help="background EEG rms (uV)")
    e.add_argument("--line-hz", type=_positive(float), default=50.0)
    e.add_argument("--blink-fraction", type=_nonneg, default=0.5, help="fraction of eye events that are blinks")
    e.add_argument("--no-events", action="store_true", help="no eye events (rest recording)")
    e.set_defaults(handler=_guard(cmd_synth_eeg))

    m = ssub.add_parser("metrics", help="performance metrics following a thought schedule (with a cue column)")
    m.add_argument("--schedule", required=True, help="thought:seconds,... e.g. disperse:15,aggregate:15")
    m.add_argument("--seed", type=int, default=0)
    m.add_argument("--out", required=True)
    m.add_argument("--rate", type=_positive(float), default=2.0, help="Hz (Emotiv's licensed stream: 2)")
    m.add_argument("--noise", type=_nonneg, default=0.03, help="per-sample noise std")
    m.add_argument("--inactive", type=_nonneg, default=0.0, help="seconds of nulls at the start")
    m.add_argument("--dropouts-per-min", type=_nonneg, default=0.5, help="null spells (1-3 s) per minute")
    m.add_argument("--no-cue", action="store_true", help="omit the cue column")
    m.set_defaults(handler=_guard(cmd_synth_metrics))

    t = subparsers.add_parser("train", help="train the HMM thought decoder on a cued calibration")
    t.add_argument("--metrics", required=True, help="calibration CSV with time, metrics and cue")
    t.add_argument("--out", required=True, help="model JSON")
    t.add_argument("--states", type=_positive(int), default=2)
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--tol", type=_positive(float), default=1e-4, help="stop when parameters change less")
    t.add_argument("--max-iter", type=_positive(int), default=200)
    t.add_argument("--min-match", type=_nonneg, default=MIN_MATCH,
                   help="refuse a model whose states match the cues worse than this")
    t.set_defaults(handler=_guard(cmd_train))

    d = subparsers.add_parser("decode", help="decode thoughts or eye movements from a recording")
    dsub = d.add_subparsers(dest="what", required=True)
    dt = dsub.add_parser("thought", help="causal HMM filter: time,thought,p_aggregate")
    dt.add_argument("--model", required=True, help="model JSON from 'bsi-mj train'")
    dt.add_argument("--metrics", required=True, help="metrics CSV (time,engagement,meditation,excitement[,cue])")
    dt.add_argument("--out", required=True, help="states CSV: time,thought,p_aggregate (causal filter)")
    dt.set_defaults(handler=_guard(cmd_decode_thought))
    de = dsub.add_parser("eog", help="eye movements: time,direction")
    de.add_argument("--eeg", required=True, help="EEG CSV or EDF")
    de.add_argument("--out", required=True,
                    help="events CSV: time,direction (time in s of the sample where it is detected)")
    de.add_argument("--method", choices=sorted(eog_mod.METHODS), default="robust",
                    help="robust (default) or the paper's Algorithms 1 and 2")
    de.add_argument("--truth", help="ground-truth CSV from 'synth eeg --events': print F1 and blink rejection")
    de.set_defaults(handler=_guard(cmd_decode_eog))


def cmd_synth_eeg(args) -> int:
    eeg = SyntheticEEG(args.rate, args.seed, drift_uV=args.drift_uV, background_uV=args.noise_uV,
                       line_hz=args.line_hz)
    if not args.no_events:
        schedule_eye_events(eeg, args.duration, args.seed, blink_fraction=min(args.blink_fraction, 1.0))
    n_total = int(round(args.duration * args.rate))
    chunk = int(round(args.rate))
    if args.out.lower().endswith(".edf"):
        write_edf(args.out, eeg.generate(n_total), args.rate, eeg.channels)
    else:
        with CSVWriter(args.out, ["time", *eeg.channels]) as w:
            done = 0
            while done < n_total:
                n = min(chunk, n_total - done)
                x = eeg.generate(n)
                w.rows(eeg_rows((done + np.arange(n)) / args.rate, x))
                done += n
    if args.events:
        write_truth_csv(args.events, eeg.truth)
    n_blinks = sum(t.event == "blink" for t in eeg.truth)
    print(f"wrote {n_total} samples x {len(eeg.channels)} channels at {args.rate:g} Hz to {args.out}; "
          f"{len(eeg.truth) - n_blinks} saccades, {n_blinks} blinks"
          + (f" (truth in {args.events})" if args.events else ""))
    return 0


def cmd_synth_metrics(args) -> int:
    schedule = parse_schedule(args.schedule)
    gen = SyntheticMetrics(args.rate, args.seed, thought=schedule[0][0], noise=args.noise,
                           inactive_s=args.inactive, dropouts_per_min=args.dropouts_per_min)
    header = ["time", *METRICS] + ([] if args.no_cue else ["cue"])
    n = missing = 0
    with CSVWriter(args.out, header) as w:
        t_end = 0.0
        for thought, seconds in schedule:
            gen.set_thought(thought)
            t_end += seconds
            times, vals, cues = gen.generate_until(t_end)
            w.rows(metrics_rows(times, vals, None if args.no_cue else cues))
            n += len(times)
            missing += int(np.isnan(vals).any(axis=1).sum())
    print(f"wrote {n} samples at {args.rate:g} Hz ({t_end:g} s, {missing} null) to {args.out}")
    return 0


def cmd_train(args) -> int:
    rec = read_metrics(args.metrics, require_cue=True)
    model, report = train_thought_model(rec.values, rec.cues, n_states=args.states, tol=args.tol,
                                        max_iter=args.max_iter, seed=args.seed, min_match=args.min_match)
    model.training["source"] = str(args.metrics)
    save_model(args.out, model)
    print(f"trained on {len(rec.times_s)} samples ({report.n_missing} with nulls, treated as missing)")
    print(f"iterations: {report.n_iter} ({report.stop_reason})")
    print(f"log-likelihood: {report.log_likelihood:.6g}")
    print("state means (" + ", ".join(METRICS) + "):")
    for k, mu in enumerate(model.hmm.means):
        print(f"  state {k} -> {model.state_thoughts[k]}: " + ", ".join(f"{v:.3f}" for v in mu))
    print(f"thought assignment: {', '.join(f'state {k}={t}' for k, t in enumerate(model.state_thoughts))} "
          f"(match score {model.match_score:.3f})")
    print(f"model written to {args.out}")
    return 0


def cmd_decode_thought(args) -> int:
    model = load_model(args.model)
    rec = read_metrics(args.metrics)
    check_decodable(rec.values)
    dec = ThoughtDecoder(model)
    chunk = 64
    thoughts = []
    with CSVWriter(args.out, ["time", "thought", "p_aggregate"]) as w:
        for s in range(0, len(rec.times_s), chunk):
            _, th, pa = dec.push(rec.values[s: s + chunk])
            thoughts.extend(th)
            w.rows([f"{t:.6f}", h, f"{p:.6f}"] for t, h, p in zip(rec.times_s[s: s + chunk], th, pa))
    msg = (f"decoded {len(thoughts)} samples to {args.out}; {dec.filter.n_missing} missing samples "
           "predicted without an observation")
    if rec.cues is not None and np.all(rec.cues != ""):
        acc = thought_accuracy(rec.times_s, thoughts, rec.cues)
        msg += f"; accuracy vs cue {100 * acc:.1f}% (after the first 2 s and 1 s after each switch)"
    print(msg)
    return 0


def cmd_decode_eog(args) -> int:
    rec = read_eeg(args.eeg)
    if not any(abs(rec.fs_hz - r) / r < 0.02 for r in (128.0, 256.0)):
        print(f"note: sample rate {rec.fs_hz:.4g} Hz is not an EPOC rate (128 or 256 Hz); using it as read",
              file=sys.stderr)
    dec = eog_mod.make_eog_decoder(args.method, rec.fs_hz, rec.channels)
    chunk = max(1, int(round(rec.fs_hz)))
    events = []
    with CSVWriter(args.out, ["time", "direction"]) as w:
        for s in range(0, len(rec.times_s), chunk):
            evs = dec.push(rec.data_uV[s: s + chunk])
            w.rows([f"{rec.times_s[e.sample_index]:.6f}", e.direction] for e in evs)
            events.extend(evs)
    counts = {d: sum(e.direction == d for e in events) for d in eog_mod.DIRECTIONS}
    print(f"{args.method}: {len(events)} eye movements ("
          + ", ".join(f"{k} {v}" for k, v in counts.items()) + f") at {rec.fs_hz:.4g} Hz written to {args.out}; "
          f"{rec.n_missing} samples with gaps held, {rec.n_time_gaps} time jumps")
    if args.truth:
        truth = read_truth_csv(args.truth)
        timed = [eog_mod.EyeEvent(float(rec.times_s[e.sample_index]), e.direction, e.sample_index, e.amplitude_uV)
                 for e in events]
        print(score_eye_events(timed, truth).summary())
    return 0
