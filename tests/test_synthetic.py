"""Synthetic sources: incremental = batch, seeded, plausible signals and ground truth."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from decoding.channels import EPOC_CHANNELS, METRICS
from decoding.errors import DecodingError
from decoding.synthetic import SyntheticEEG, SyntheticMetrics, parse_schedule, synth_eeg, synth_metrics

IDX = {c: i for i, c in enumerate(EPOC_CHANNELS)}


def eeg_with_events(seed=1):
    eeg = SyntheticEEG(128.0, seed)
    eeg.add_saccade(1.0, "left", amplitude_uV=300, dwell_s=1.0)
    eeg.add_blink(3.0, amplitude_uV=400, duration_s=0.3)
    eeg.add_saccade(4.0, "up", amplitude_uV=200, dwell_s=1.0)
    return eeg


@settings(max_examples=20, deadline=None)
@given(st.lists(st.integers(0, 300), min_size=1, max_size=20))
def test_eeg_in_chunks_equals_one_call(sizes):
    whole = eeg_with_events().generate(6 * 128)
    eeg = eeg_with_events()
    parts = [eeg.generate(n) for n in sizes]
    parts.append(eeg.generate(6 * 128 - eeg.n_generated))
    assert np.array_equal(np.vstack(parts)[: 6 * 128], whole)


def test_events_can_be_added_as_time_goes():
    eeg = SyntheticEEG(128.0, 3)
    before = eeg.generate_until(2.0)
    eeg.add_saccade(2.5, "right", amplitude_uV=300, dwell_s=0.5)
    after = eeg.generate_until(4.0)
    hd = after[:, IDX["F7"]] - after[:, IDX["F8"]]
    t = 2.0 + np.arange(len(after)) / 128
    plateau = hd[(t > 2.65) & (t < 3.0)].mean() - hd[t < 2.4].mean()
    assert plateau == pytest.approx(-300, abs=30)
    assert before.shape == (256, 14)
    with pytest.raises(DecodingError, match="before the next sample"):
        eeg.add_blink(1.0)


def test_seeded_and_reproducible():
    a, b, c = synth_eeg(20, seed=4), synth_eeg(20, seed=4), synth_eeg(20, seed=5)
    assert np.array_equal(a.data_uV, b.data_uV) and a.truth == b.truth
    assert not np.array_equal(a.data_uV, c.data_uV)


def test_eeg_levels_are_plausible():
    rec = synth_eeg(300, seed=2)
    x = rec.data_uV
    assert x.shape == (300 * 128, 14)
    assert np.all(np.abs(np.median(x, axis=0) - 4200) < 400)           # DC offsets ~4200 uV
    # line noise at 50 Hz present
    spec = np.abs(np.fft.rfft(x[:, IDX["O1"]] - x[:, IDX["O1"]].mean()))
    f = np.fft.rfftfreq(len(x), 1 / 128)
    assert spec[np.argmin(np.abs(f - 50))] > 20 * np.median(spec)
    # slow drift of about +/-100 uV over five minutes
    quiet = SyntheticEEG(128.0, 2, background_uV=0, line_uV=0, alpha_uV=0).generate(300 * 128)
    span = np.ptp(quiet, axis=0)
    assert np.all(span < 2 * 100 + 1) and np.median(span) > 50


def test_eye_events_have_plausible_channel_patterns():
    eeg = SyntheticEEG(128.0, 1, background_uV=0, line_uV=0, alpha_uV=0, drift_uV=0)
    eeg.add_saccade(1.0, "left", amplitude_uV=300, dwell_s=1.0)
    eeg.add_blink(3.0, amplitude_uV=400, duration_s=0.3)
    eeg.add_saccade(4.0, "down", amplitude_uV=200, dwell_s=1.0)
    x = eeg.generate(6 * 128) - eeg.dc_uV
    t = np.arange(len(x)) / 128
    h = x[:, IDX["F7"]] - x[:, IDX["F8"]]
    v = x[:, IDX["AF3"]] + x[:, IDX["AF4"]]
    look = (t > 1.2) & (t < 1.9)
    assert h[look].mean() == pytest.approx(300, rel=1e-6) and abs(v[look].mean()) < 0.15 * 300
    blink = (t > 3.1) & (t < 3.2)
    assert v[blink].max() > 700 and np.abs(h[blink]).max() < 0.1 * 400     # nearly equal on F7, F8
    assert x[blink, IDX["F7"]].max() > 100
    down = (t > 4.2) & (t < 4.9)
    assert v[down].mean() == pytest.approx(-200, rel=1e-6)
    kinds = [(tr.event, tr.direction) for tr in eeg.truth]
    assert kinds == [("saccade", "left"), ("blink", ""), ("saccade", "down")]


@settings(max_examples=20, deadline=None)
@given(st.lists(st.floats(0.1, 5.0), min_size=1, max_size=10))
def test_metrics_incremental_equals_batch(steps):
    def run(ends):
        g = SyntheticMetrics(4.0, 7, inactive_s=1.0, dropouts_per_min=10)
        out = []
        for i, t in enumerate(ends):
            g.set_thought("aggregate" if i % 2 else "disperse")
            out.append(g.generate_until(t))
        return np.concatenate([o[1] for o in out]), np.concatenate([o[2] for o in out])
    ends = np.cumsum(steps)
    # the same thought boundaries, with each segment generated in two pieces
    split = sorted(set(ends) | set(ends - np.asarray(steps) / 2))
    thoughts_at = lambda t: int(np.searchsorted(ends, t, side="left"))
    g = SyntheticMetrics(4.0, 7, inactive_s=1.0, dropouts_per_min=10)
    vals, cues = [], []
    for t in split:
        g.set_thought("aggregate" if thoughts_at(t - 1e-9) % 2 else "disperse")
        _, v, c = g.generate_until(t)
        vals.append(v)
        cues.append(c)
    a_vals, a_cues = run(ends)
    assert np.array_equal(np.concatenate(vals), a_vals, equal_nan=True)
    assert list(np.concatenate(cues)) == list(a_cues)


def test_metrics_follow_the_thought_with_drift_noise_and_nulls():
    times, X, cues = synth_metrics([("disperse", 60), ("aggregate", 60)], seed=3, rate_hz=2.0, inactive_s=10.0)
    assert len(times) == 240 and np.allclose(np.diff(times), 0.5)
    assert np.isnan(X[times < 10]).all()
    ok = ~np.isnan(X).any(axis=1)
    assert np.all((X[ok] >= 0) & (X[ok] <= 1))
    agg, dis = X[ok & (cues == "aggregate")].mean(axis=0), X[ok & (cues == "disperse")].mean(axis=0)
    assert agg[METRICS.index("engagement")] > dis[METRICS.index("engagement")] + 0.1
    assert agg[METRICS.index("meditation")] < dis[METRICS.index("meditation")] - 0.1
    # session-to-session drift: another seed has other means
    a = SyntheticMetrics(2.0, 1).means["aggregate"]
    b = SyntheticMetrics(2.0, 2).means["aggregate"]
    assert np.abs(a - b).max() > 0.01
    assert np.std(np.diff(X[ok][:, 0])) > 0.01                          # per-sample noise


def test_schedule_parsing():
    assert parse_schedule("disperse:15, aggregate:7.5") == [("disperse", 15.0), ("aggregate", 7.5)]
    for bad in ("", "think:10", "disperse", "disperse:-1", "disperse:x"):
        with pytest.raises(DecodingError, match="schedule"):
            parse_schedule(bad)
