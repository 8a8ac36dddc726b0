"""EOG decoders: the paper's algorithms as published, the robust default, streaming = batch."""
import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from scipy import signal

from decoding.channels import EPOC_CHANNELS
from decoding.eog import PaperEOGDecoder, RobustEOGDecoder, detect_eye_movements, make_eog_decoder
from decoding.errors import DecodingError, RecordingError
from decoding.scoring import score_eye_events
from decoding.synthetic import SyntheticEEG, synth_eeg

AF3, F7, F8, AF4 = (EPOC_CHANNELS.index(c) for c in ("AF3", "F7", "F8", "AF4"))


def literal_paper(x, fs):
    """Algorithms 1 and 2 written out plainly, as a reference for the streaming version."""
    tau, w = int(5 * fs), int(fs)
    base = x[:tau].mean(axis=0)
    sos = signal.butter(8, 4, fs=fs, output="sos")
    out = []
    for k in range(len(x) // w):
        seg = signal.sosfilt(sos, x[k * w:(k + 1) * w] - base, axis=0)
        u, v = seg[:, F7] - seg[:, F8], seg[:, AF3] + seg[:, AF4]
        for arr, name, h in ((u, "left", 200), (-u, "right", 200), (v, "up", (150, 250)), (-v, "down", (150, 250))):
            out += [(k * w + int(i), name) for i in signal.find_peaks(arr, height=h, distance=w - 1)[0]]
    return sorted(out)


@pytest.fixture(scope="module")
def recording():
    return synth_eeg(60, seed=11)


@pytest.mark.parametrize("fs", [128.0, 256.0])
def test_paper_method_is_the_published_algorithm(fs):
    rec = synth_eeg(40, seed=5, fs_hz=fs)
    events = detect_eye_movements(rec.data_uV, fs, method="paper")
    assert sorted((e.sample_index, e.direction) for e in events) == literal_paper(rec.data_uV, fs)
    assert len(events) > 5
    dec = PaperEOGDecoder(fs)
    assert dec.tau == int(5 * fs) and dec.w == int(fs)       # 640 and 128 samples at 128 Hz


@settings(max_examples=15, deadline=None)
@given(method=st.sampled_from(["robust", "paper"]), sizes=st.lists(st.integers(1, 700), min_size=1, max_size=30))
def test_streaming_equals_batch(recording, method, sizes):
    x = recording.data_uV.copy()
    x[3000:3010, AF3] = np.nan                       # a gap on the way
    batch = detect_eye_movements(x, 128.0, method=method)
    dec = make_eog_decoder(method, 128.0)
    got, pos, i = [], 0, 0
    while pos < len(x):
        n = sizes[i % len(sizes)]
        got += dec.push(x[pos: pos + n])
        pos += n
        i += 1
    assert got == batch
    assert dec.n_gap_samples == 10


def held_gazes(phases, direction, fs=128.0, dwell=1.6):
    """One held gaze per second-window, onset at k + phase: spans window boundaries."""
    eeg = SyntheticEEG(fs, seed=2, drift_uV=0.0)
    t = 6.0
    for ph in phases:
        eeg.add_saccade(t + ph, direction, dwell_s=dwell)
        t += 4.0
    return eeg, eeg.generate(int((t + 2) * fs))


@pytest.mark.parametrize("direction", ["left", "right", "up", "down"])
def test_window_boundaries_cause_no_false_or_double_detections(direction):
    phases = np.linspace(0.0, 0.95, 12)
    eeg, x = held_gazes(phases, direction)
    for chunk in (1, 4, 128, 333):                  # any alignment of chunks as well
        dec = RobustEOGDecoder(128.0)
        events = [e for s in range(0, len(x), chunk) for e in dec.push(x[s: s + chunk])]
        assert [e.direction for e in events] == [direction] * len(phases)
        assert score_eye_events(events, eeg.truth).f1 == 1.0
    paper = detect_eye_movements(x, 128.0, method="paper")
    assert len(paper) > len(phases)                 # the windowed original counts holds twice


def test_blinks_are_rejected_and_leave_no_down():
    eeg = SyntheticEEG(128.0, seed=4, drift_uV=0.0)
    for k in range(10):
        eeg.add_blink(6.0 + 2.0 * k, amplitude_uV=450.0, duration_s=0.22)
    x = eeg.generate(30 * 128)
    dec = RobustEOGDecoder(128.0)
    assert dec.push(x) == [] and dec.n_blinks == 10
    paper = detect_eye_movements(x, 128.0, method="paper")
    assert {e.direction for e in paper} == {"down"}          # the Butterworth's ringing trough


def test_drift_breaks_the_paper_baseline_but_not_the_default():
    rec = synth_eeg(300, seed=8, drift_uV=150.0)
    robust = score_eye_events(detect_eye_movements(rec.data_uV, 128.0), rec.truth)
    paper = score_eye_events(detect_eye_movements(rec.data_uV, 128.0, method="paper"), rec.truth)
    assert robust.f1 >= 0.95 and robust.blink_rejection >= 0.95
    assert paper.f1 < 0.6


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_must_show_default_settings(seed):
    """Default synthetic data: drift about +/-100 uV over 5 min, a blink every few seconds."""
    rec = synth_eeg(300, seed=seed)
    n_blinks = sum(t.event == "blink" for t in rec.truth)
    assert n_blinks >= 50                                        # one every ~5 s or more often
    drift = rec.data_uV[:, F7] - np.median(rec.data_uV[:, F7])
    score = score_eye_events(detect_eye_movements(rec.data_uV, 128.0), rec.truth)
    assert score.f1 >= 0.95, score.summary()
    assert score.blink_rejection >= 0.95, score.summary()
    assert np.ptp(drift) > 100


def test_256_hz_recording():
    rec = synth_eeg(120, seed=6, fs_hz=256.0)
    score = score_eye_events(detect_eye_movements(rec.data_uV, 256.0), rec.truth)
    assert score.f1 >= 0.95 and score.blink_rejection >= 0.95


def test_events_are_causal_a_prefix_gives_a_prefix(recording):
    x = recording.data_uV
    whole = detect_eye_movements(x, 128.0)
    for n in (1000, 3333, 5000):
        part = detect_eye_movements(x[:n], 128.0)
        assert part == [e for e in whole if e.sample_index < n]


def test_gaps_are_held_and_counted(recording):
    x = recording.data_uV.copy()
    x[:50] = np.nan                                    # before the first sample: skipped
    x[2000:2064, F8] = np.nan                          # half a second missing on one channel
    dec = RobustEOGDecoder(128.0)
    events = dec.push(x)
    assert dec.n_gap_samples == 114
    assert score_eye_events(events, recording.truth).f1 > 0.9
    assert all(e.sample_index >= 50 for e in events)


def test_missing_channel_and_bad_parameters():
    with pytest.raises(RecordingError, match="missing channel.*F8"):
        RobustEOGDecoder(128.0, channels=[c for c in EPOC_CHANNELS if c != "F8"])
    with pytest.raises(DecodingError, match="unknown EOG parameter"):
        make_eog_decoder("robust", 128.0, threshold=3)
    with pytest.raises(DecodingError, match="unknown EOG method"):
        make_eog_decoder("magic", 128.0)
    with pytest.raises(DecodingError, match="too low"):
        RobustEOGDecoder(10.0)


def test_paper_method_with_one_continuous_filter(recording):
    x = recording.data_uV
    cont = detect_eye_movements(x, 128.0, method="paper", restart_filter_each_window=False)
    sos = signal.butter(8, 4, fs=128.0, output="sos")
    base = x[:640].mean(axis=0)
    xf = signal.sosfilt(sos, x[: len(x) // 128 * 128] - base, axis=0)
    u = xf[:, F7] - xf[:, F8]
    lefts = [k * 128 + int(i) for k in range(len(x) // 128)
             for i in signal.find_peaks(u[k * 128:(k + 1) * 128], height=200, distance=127)[0]]
    assert [e.sample_index for e in cont if e.direction == "left"] == lefts
    assert cont != detect_eye_movements(x, 128.0, method="paper")


def test_every_constant_is_a_parameter(recording):
    x = recording.data_uV
    hi = detect_eye_movements(x, 128.0, method="paper", horizontal_uV=5000.0)
    assert hi and all(e.direction in ("up", "down") for e in hi)
    robust = detect_eye_movements(x, 128.0, vertical_low_uV=400.0, vertical_high_uV=2000.0)
    assert any(e.direction in ("left", "right") for e in robust)
    assert sum(e.direction in ("up", "down") for e in robust) >= 5    # blinks now read as "up"
    assert all(e.direction != "down" for e in robust)


def test_filter_kernel_shortcut_equals_public_sosfilt(recording, monkeypatch):
    import decoding.eog as eog

    fast = detect_eye_movements(recording.data_uV, 128.0)
    x = recording.data_uV[:, [F7, F8]]
    sos = RobustEOGDecoder(128.0).sos
    a = eog.StreamingSOS(sos, x[0])
    ya = np.vstack([a(x[s: s + 50]) for s in range(0, len(x), 50)])
    monkeypatch.setattr(eog, "_SOSFILT_KERNEL", None)
    assert detect_eye_movements(recording.data_uV, 128.0) == fast
    b = eog.StreamingSOS(sos, x[0])
    yb = np.vstack([b(x[s: s + 77]) for s in range(0, len(x), 77)])
    ref, _ = signal.sosfilt(sos, x, axis=0, zi=signal.sosfilt_zi(sos)[:, :, None] * x[0][None, None, :])
    assert np.array_equal(ya, yb) and np.array_equal(ya, ref)


def test_recovers_from_an_electrode_jump():
    """A sudden 300 uV step on F7 (electrode pop): the baseline may not lock out."""
    rec = synth_eeg(120, seed=9)
    x = rec.data_uV.copy()
    x[30 * 128:, F7] += 300.0
    events = detect_eye_movements(x, 128.0)
    late = [e for e in events if e.time_s > 50]
    truth = [t for t in rec.truth if t.time_s > 49]
    score = score_eye_events(late, truth)
    assert score.f1 >= 0.95, score.summary()
    early = [e for e in events if 30 <= e.time_s <= 50]
    assert len(early) < len([t for t in rec.truth if 30 <= t.time_s <= 50 and t.event == "saccade"]) + 3
