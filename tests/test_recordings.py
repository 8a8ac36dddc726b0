"""Recording files: CSV and EDF readers/writers, and refusal of bad input with clear messages."""
import numpy as np
import pytest

from decoding.channels import EPOC_CHANNELS
from decoding.errors import RecordingError
from decoding.recordings import (read_edf, read_eeg, read_events_csv, read_metrics, read_truth_csv, write_edf,
                                 write_eeg_csv, write_metrics_csv, write_truth_csv)
from decoding.synthetic import synth_eeg, synth_metrics


@pytest.fixture(scope="module")
def rec():
    return synth_eeg(12, seed=3)


def test_eeg_csv_round_trip(tmp_path, rec):
    p = tmp_path / "eeg.csv"
    write_eeg_csv(p, rec.times_s, rec.data_uV)
    back = read_eeg(p)
    assert back.channels == EPOC_CHANNELS and back.fs_hz == pytest.approx(128.0)
    np.testing.assert_allclose(back.data_uV, rec.data_uV, atol=5e-4)
    assert back.n_time_gaps == 0 and back.n_missing == 0


def test_edf_round_trip(tmp_path, rec):
    p = tmp_path / "eeg.edf"
    write_edf(p, rec.data_uV, 128.0)
    back = read_eeg(p)
    assert back.channels == EPOC_CHANNELS and back.fs_hz == 128.0
    span = rec.data_uV.max(axis=0) - rec.data_uV.min(axis=0) + 2
    assert np.all(np.abs(back.data_uV - rec.data_uV).max(axis=0) <= span / 65535 + 1e-9)


def test_edf_with_prefixed_labels_and_extra_signals(tmp_path, rec):
    labels = ["COUNTER"] + [f"EEG {c}" for c in EPOC_CHANNELS]
    data = np.column_stack([np.arange(len(rec.data_uV)) % 128, rec.data_uV])
    p = tmp_path / "emotiv.edf"
    write_edf(p, data, 128.0, labels)
    back = read_edf(p)
    assert back.channels == EPOC_CHANNELS
    np.testing.assert_allclose(back.data_uV, rec.data_uV, atol=0.1)


def test_not_an_edf(tmp_path):
    p = tmp_path / "x.edf"
    p.write_bytes(b"hello" * 100)
    with pytest.raises(RecordingError, match="not an EDF"):
        read_eeg(p)


def write_rows(path, header, rows):
    path.write_text(",".join(header) + "\n" + "".join(",".join(map(str, r)) + "\n" for r in rows))


def eeg_rows(n=200, fs=128.0, flat=None):
    rng = np.random.default_rng(0)
    rows = []
    for i in range(n):
        vals = list(4200 + 10 * rng.standard_normal(14))
        if flat is not None:
            vals[EPOC_CHANNELS.index(flat)] = 4200.0
        rows.append([i / fs, *vals])
    return rows


@pytest.mark.parametrize("mutate,message", [
    (lambda h, r: (h[:1] + h[2:], [x[:1] + x[2:] for x in r]), "lacks channel column.*F7"),
    (lambda h, r: (["t"] + h[1:], r), "lacks a 'time' column"),
    (lambda h, r: (h, r[:50] + [r[49]] + r[51:]), "duplicate time"),
    (lambda h, r: (h, r[:50] + [r[60]] + r[51:]), "time goes backwards"),
    (lambda h, r: (h, r[:5] + [["", *r[5][1:]]] + r[6:]), "missing time"),
    (lambda h, r: (h, r[:5] + [[r[5][0], "abc", *r[5][2:]]] + r[6:]), "non-numeric value 'abc'"),
    (lambda h, r: (h, [x[:14] for x in r[:3]] + r[3:]), "fields"),
])
def test_bad_eeg_csv(tmp_path, mutate, message):
    header, rows = mutate(["time", *EPOC_CHANNELS], eeg_rows())
    p = tmp_path / "bad.csv"
    write_rows(p, header, rows)
    with pytest.raises(RecordingError, match=message):
        read_eeg(p)


def test_constant_or_empty_channel_is_refused(tmp_path):
    p = tmp_path / "flat.csv"
    write_rows(p, ["time", *EPOC_CHANNELS], eeg_rows(flat="AF4"))
    with pytest.raises(RecordingError, match="channel AF4 is constant"):
        read_eeg(p)
    # a flat channel the decoder does not use is fine
    write_rows(p, ["time", *EPOC_CHANNELS], eeg_rows(flat="O1"))
    assert read_eeg(p).n_missing == 0
    rows = eeg_rows()
    for r in rows:
        r[1 + EPOC_CHANNELS.index("F8")] = "null"
    write_rows(p, ["time", *EPOC_CHANNELS], rows)
    with pytest.raises(RecordingError, match="F8 has no data"):
        read_eeg(p)


def test_nan_samples_and_time_gaps_are_counted(tmp_path):
    rows = eeg_rows(400)
    rows[10][1] = ""
    rows[11][1] = "NaN"
    for r in rows[300:]:
        r[0] += 2.0                                 # a 2 s hole in the recording
    p = tmp_path / "gaps.csv"
    write_rows(p, ["time", *EPOC_CHANNELS], rows)
    back = read_eeg(p)
    assert back.n_missing == 2 and back.n_time_gaps == 1 and np.isnan(back.data_uV[10, 0])


def test_metrics_csv_round_trip_and_nulls(tmp_path):
    times, X, cues = synth_metrics([("disperse", 10), ("aggregate", 10)], seed=1, inactive_s=3)
    p = tmp_path / "m.csv"
    write_metrics_csv(p, times, X, cues)
    back = read_metrics(p, require_cue=True)
    np.testing.assert_allclose(back.values, X, atol=1e-6)
    assert list(back.cues) == list(cues) and back.n_missing >= 6
    assert "null" not in p.read_text() and ",,," in p.read_text()


@pytest.mark.parametrize("header,rows,message", [
    (["time", "engagement", "meditation"], [[0, 0.1, 0.2], [1, 0.2, 0.3]], "lacks column.*excitement"),
    (["time", "engagement", "meditation", "excitement"], [[0, 0.1, 0.2, 0.3], [1, 0.2, 0.3, 0.4]], "lacks column.*cue"),
    (["time", "engagement", "meditation", "excitement", "cue"], [[0, 0.1, 0.2, 0.3, "think"], [1, .2, .3, .4, "disperse"]],
     "unknown cue"),
    (["time", "engagement", "meditation", "excitement", "cue"], [[0, 1.5, 0.2, 0.3, "disperse"], [1, .2, .3, .4, "disperse"]],
     r"\[0, 1\]"),
    (["time", "engagement", "meditation", "excitement", "cue"], [[0, "", "", "", "disperse"], [1, "null", "", "", "disperse"]],
     "every metric value is missing"),
    (["time", "engagement", "meditation", "excitement", "cue"], [[1, .1, .2, .3, "disperse"], [0, .2, .3, .4, "disperse"]],
     "backwards"),
])
def test_bad_metrics(tmp_path, header, rows, message):
    p = tmp_path / "m.csv"
    write_rows(p, header, rows)
    with pytest.raises(RecordingError, match=message):
        read_metrics(p, require_cue=True)


def test_missing_or_empty_file(tmp_path):
    with pytest.raises(RecordingError, match="file not found"):
        read_metrics(tmp_path / "nope.csv")
    (tmp_path / "e.csv").write_text("")
    with pytest.raises(RecordingError, match="empty"):
        read_eeg(tmp_path / "e.csv")
    (tmp_path / "h.csv").write_text("time,engagement,meditation,excitement\n")
    with pytest.raises(RecordingError, match="no data rows"):
        read_metrics(tmp_path / "h.csv")


def test_truth_and_events_files(tmp_path, rec):
    p = tmp_path / "truth.csv"
    write_truth_csv(p, rec.truth)
    back = read_truth_csv(p)
    assert [(t.event, t.direction) for t in back] == [(t.event, t.direction) for t in rec.truth]
    np.testing.assert_allclose([t.time_s for t in back], [t.time_s for t in rec.truth], atol=1e-6)
    e = tmp_path / "events.csv"
    e.write_text("time,direction\n")
    assert read_events_csv(e) == []
    e.write_text("time,direction\n1.5,left\n2.25,up\n")
    assert [(x.time_s, x.direction) for x in read_events_csv(e)] == [(1.5, "left"), (2.25, "up")]
