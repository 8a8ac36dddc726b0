"""Decoding benchmark: the 'Must show' figures, robustness sweeps and speed, in one run.

    .venv/bin/python bench/bench_decoding.py [--quick]

Prints: thought accuracy (causal filter, new session, after the first 2 s and 1 s after
each switch); eye-movement F1 and blink rejection for both EOG methods on default
synthetic data (drift about +/-100 uV over 5 min, a blink every few seconds); F1 against
background noise and against drift for both methods (where each breaks); and speed:
training vs hmmlearn on 60 s of 128 Hz metrics, the streaming HMM filter and the EOG
decoders against real time (batch, and pushed in 30 Hz control-tick chunks).
"""
from __future__ import annotations

import argparse
import logging
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

from decoding.eog import detect_eye_movements, make_eog_decoder  # noqa: E402
from decoding.hmm import HMMFilter, fit_hmm  # noqa: E402
from decoding.scoring import score_eye_events, thought_accuracy  # noqa: E402
from decoding.synthetic import synth_eeg, synth_metrics  # noqa: E402
from decoding.thoughts import ThoughtDecoder, train_thought_model  # noqa: E402

CALIB = [("disperse", 15), ("aggregate", 15), ("disperse", 15), ("aggregate", 15)]
TEST = [("aggregate", 20), ("disperse", 25), ("aggregate", 15), ("disperse", 30), ("aggregate", 20),
        ("disperse", 20), ("aggregate", 30), ("disperse", 20)]


def best_of(fn, repeat=5):
    times = []
    out = None
    for _ in range(repeat):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def thought_section(seeds, noise_levels):
    print("== Thought decoder (HMM, causal filter): accuracy on a new session ==")
    for rate in (2.0, 128.0):
        accs = []
        for s in seeds:
            _, X, cues = synth_metrics(CALIB, seed=s, rate_hz=rate)
            model, rep = train_thought_model(X, cues, seed=0)
            t, Y, truth = synth_metrics(TEST, seed=1000 + s, rate_hz=rate)
            _, th, _ = ThoughtDecoder(model).push(Y)
            accs.append(thought_accuracy(t, th, truth))
        print(f"  {rate:>5g} Hz, default noise: accuracy mean {100 * np.mean(accs):.2f}%  "
              f"min {100 * np.min(accs):.2f}%  over {len(seeds)} seeds")
    print("  accuracy vs per-sample metric noise (2 Hz):")
    for noise in noise_levels:
        accs, refused = [], 0
        for s in seeds:
            _, X, cues = synth_metrics(CALIB, seed=s, noise=noise)
            try:
                model, _ = train_thought_model(X, cues, seed=0)
            except ValueError:
                refused += 1
                continue
            t, Y, truth = synth_metrics(TEST, seed=1000 + s, noise=noise)
            accs.append(thought_accuracy(t, ThoughtDecoder(model).push(Y)[1], truth))
        acc = f"{100 * np.mean(accs):6.2f}%" if accs else "   n/a "
        print(f"    noise {noise:5.3f}: accuracy {acc}  (calibrations refused: {refused}/{len(seeds)})")


def eog_scores(seeds, duration, method, **kw):
    scores = []
    for s in seeds:
        rec = synth_eeg(duration, seed=s, **kw)
        scores.append(score_eye_events(detect_eye_movements(rec.data_uV, rec.fs_hz, method=method), rec.truth))
    tp, fp, fn = (sum(getattr(x, k) for x in scores) for k in ("tp", "fp", "fn"))
    f1 = 2 * tp / (2 * tp + fp + fn) if tp else 0.0
    blinks = sum(x.blinks for x in scores)
    rej = sum(x.blinks_rejected for x in scores)
    return f1, rej / blinks if blinks else 1.0, tp, fp, fn, blinks


def eog_section(seeds, duration, noise_levels, drifts):
    print(f"== Eye-movement decoder: {len(seeds)} x {duration:g} s synthetic, defaults "
          "(drift ~+/-100 uV over 5 min, blink every few s) ==")
    for method in ("robust", "paper"):
        f1, rej, tp, fp, fn, nb = eog_scores(seeds, duration, method)
        print(f"  {method:>6}: F1 {f1:.3f} (tp {tp}, fp {fp}, fn {fn}), blinks rejected {100 * rej:.1f}% of {nb}")
    print("  F1 / blink rejection vs background noise rms (uV), drift 100 uV:")
    print("    noise   robust F1  rej%    paper F1  rej%")
    for nz in noise_levels:
        r = eog_scores(seeds, duration, "robust", background_uV=nz)
        p = eog_scores(seeds, duration, "paper", background_uV=nz)
        print(f"    {nz:5.1f}   {r[0]:8.3f} {100 * r[1]:5.1f}    {p[0]:8.3f} {100 * p[1]:5.1f}")
    print("  F1 / blink rejection vs drift amplitude (uV per channel), noise 5 uV:")
    print("    drift   robust F1  rej%    paper F1  rej%")
    for dr in drifts:
        r = eog_scores(seeds, duration, "robust", drift_uV=dr)
        p = eog_scores(seeds, duration, "paper", drift_uV=dr)
        print(f"    {dr:5.0f}   {r[0]:8.3f} {100 * r[1]:5.1f}    {p[0]:8.3f} {100 * p[1]:5.1f}")
    print("  F1 / blink rejection vs blink share of eye events (drift 100 uV, noise 5 uV):")
    print("    blinks  per min   robust F1  rej%    paper F1  rej%")
    for bf in (0.3, 0.5, 0.7, 0.85):
        r = eog_scores(seeds, duration, "robust", blink_fraction=bf)
        p = eog_scores(seeds, duration, "paper", blink_fraction=bf)
        per_min = r[5] / (len(seeds) * duration / 60.0)
        print(f"    {bf:5.2f}  {per_min:7.1f}   {r[0]:8.3f} {100 * r[1]:5.1f}    {p[0]:8.3f} {100 * p[1]:5.1f}")
    print("  no drift, no blinks (the paper's own conditions):")
    for method in ("robust", "paper"):
        f1, *_ = eog_scores(seeds, duration, method, drift_uV=0.0, blink_fraction=0.0)
        print(f"    {method:>6}: F1 {f1:.3f}")


def speed_section(repeat):
    print("== Speed ==")
    logging.getLogger("hmmlearn").setLevel(logging.ERROR)
    sched = [("disperse", 15), ("aggregate", 15), ("disperse", 15), ("aggregate", 15)]
    _, X, cues = synth_metrics(sched, seed=3, rate_hz=128.0, dropouts_per_min=0.0)
    ours_s, (model, rep) = best_of(lambda: fit_hmm(X, seed=0), repeat)
    ll_ours = model.score(X)
    line = f"  train 60 s of 128 Hz metrics ({len(X)} x 3): ours {1000 * ours_s:.1f} ms, {rep.n_iter} iterations ({rep.stop_reason})"
    print(line)
    try:
        from hmmlearn.hmm import GaussianHMM as RefHMM
    except ImportError:
        print("  hmmlearn not installed: no comparison")
    else:
        for label, kw in (("hmmlearn defaults (n_iter=10, tol=1e-2)", {}),
                          (f"hmmlearn to convergence (n_iter=200, tol=1e-4)", {"n_iter": 200, "tol": 1e-4})):
            ref_s, ref = best_of(lambda: RefHMM(2, "full", random_state=0, **kw).fit(X), repeat)
            ll_ref = ref.score(X)
            print(f"    vs {label}: {1000 * ref_s:.1f} ms, {ref.monitor_.iter} iterations -> ours is "
                  f"{ref_s / ours_s:.1f}x faster; log-likelihood ours {ll_ours:.2f} vs {ll_ref:.2f} "
                  f"({100 * (ll_ours - ll_ref) / abs(ll_ref):+.4f}%)")
        # EM alone, same start, same number of iterations (hmmlearn's fit above includes
        # scikit-learn's K-means, which dominates its time on this machine)
        init, _ = fit_hmm(X, seed=0, max_iter=1)
        em_ours, _ = best_of(lambda: fit_hmm(X, init=init, max_iter=12, tol=0.0), repeat)

        def em_ref():
            r = RefHMM(2, "full", init_params="", n_iter=12, tol=-1.0)
            r.startprob_, r.transmat_, r.means_, r.covars_ = init.startprob, init.transmat, init.means, init.covars
            return r.fit(X)
        em_theirs, _ = best_of(em_ref, repeat)
        print(f"    EM only, 12 iterations from the same start: ours {1000 * em_ours:.1f} ms, hmmlearn "
              f"{1000 * em_theirs:.1f} ms -> {em_theirs / em_ours:.1f}x")
    T = len(X)
    filt_s, _ = best_of(lambda: HMMFilter(model).push(X), repeat)
    print(f"  HMM filter, one push of {T} obs (60 s at 128 Hz): {1000 * filt_s:.1f} ms = "
          f"{60.0 / filt_s:.0f}x real time")

    def ticks():
        f = HMMFilter(model)
        for s in range(0, T, 4):          # ~30 Hz ticks at 128 Hz: 4 observations per push
            f.push(X[s: s + 4])
    tick_s, _ = best_of(ticks, max(1, repeat // 2))
    print(f"  HMM filter pushed 4 obs at a time (30 Hz ticks): {60.0 / tick_s:.0f}x real time "
          f"({1e6 * tick_s / (T / 4):.0f} us per push)")
    rec = synth_eeg(300, seed=1)
    for method in ("robust", "paper"):
        dur_s, _ = best_of(lambda: detect_eye_movements(rec.data_uV, 128.0, method=method), repeat)
        n = len(rec.data_uV)

        def chunked():
            d = make_eog_decoder(method, 128.0)
            for s in range(0, n, 4):
                d.push(rec.data_uV[s: s + 4])
        ch_s, _ = best_of(chunked, max(1, repeat // 2))
        print(f"  EOG {method:>6}, 300 s at 128 Hz: batch {1000 * dur_s:.1f} ms = {300 / dur_s:.0f}x real time; "
              f"30 Hz ticks {300 / ch_s:.0f}x real time ({1e6 * ch_s / (n / 4):.0f} us per push)")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer seeds and sweep points")
    args = ap.parse_args(argv)
    if args.quick:
        seeds, dur, noise, drift, rep = [1, 2], 300.0, [5, 15, 30], [0, 100, 300], 3
        mnoise = [0.03, 0.08]
    else:
        seeds, dur, noise, drift, rep = [1, 2, 3, 4, 5], 300.0, [2.5, 5, 10, 15, 20, 30, 40], \
            [0, 50, 100, 200, 400, 800], 7
        mnoise = [0.03, 0.05, 0.08, 0.12, 0.16]
    t0 = time.perf_counter()
    thought_section(seeds, mnoise)
    eog_section(seeds, dur, noise, drift)
    speed_section(rep)
    print(f"(benchmark took {time.perf_counter() - t0:.1f} s)")


if __name__ == "__main__":
    main()
