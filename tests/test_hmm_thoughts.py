"""Thought decoding: calibration checks, the paper's state-to-thought rule, accuracy, persistence."""
import json

import numpy as np
import pytest

from decoding.errors import CalibrationError, ModelError
from decoding.hmm_io import FORMAT, VERSION, load_model, model_to_dict, save_model
from decoding.scoring import scored_mask, thought_accuracy
from decoding.synthetic import synth_metrics
from decoding.thoughts import ThoughtDecoder, assign_states, check_calibration, train_thought_model

CALIB = [("disperse", 15), ("aggregate", 15), ("disperse", 15), ("aggregate", 15)]
TEST = [("aggregate", 20), ("disperse", 25), ("aggregate", 15), ("disperse", 30), ("aggregate", 20)]


def trained(seed=1, rate=2.0):
    _, X, cues = synth_metrics(CALIB, seed=seed, rate_hz=rate)
    return train_thought_model(X, cues, seed=0)


def test_assignment_follows_the_cues_whichever_state_is_which():
    cues = np.array(["disperse"] * 10 + ["aggregate"] * 10, dtype=object)
    gamma = np.zeros((20, 2))
    gamma[:10, 1] = gamma[10:, 0] = 0.9
    gamma[:10, 0] = gamma[10:, 1] = 0.1
    a = assign_states(gamma, cues)
    assert a.state_thoughts == ["aggregate", "disperse"] and a.score == pytest.approx(0.9)
    b = assign_states(gamma[:, ::-1], cues)
    assert b.state_thoughts == ["disperse", "aggregate"] and b.score == pytest.approx(0.9)


@pytest.mark.parametrize("seed", [1, 2, 3, 4, 5])
def test_accuracy_on_a_new_session_at_least_95_percent(seed):
    model, report = trained(seed)
    assert report.converged and model.match_score > 0.95
    times, X, truth = synth_metrics(TEST, seed=100 + seed)       # another session (other drift)
    _, thoughts, p_agg = ThoughtDecoder(model).push(X)
    assert thought_accuracy(times, thoughts, truth) >= 0.95
    assert np.all((p_agg >= 0) & (p_agg <= 1))


def test_accuracy_at_128_hz_with_leading_inactive_stream():
    model, _ = trained(7, rate=128.0)
    times, X, truth = synth_metrics(TEST, seed=70, rate_hz=128.0, inactive_s=10.0)
    assert np.isnan(X[times < 10]).all()
    dec = ThoughtDecoder(model)
    _, thoughts, _ = dec.push(X)
    assert dec.filter.n_missing >= 1280
    ok = times >= 10.0
    assert thought_accuracy(times[ok], thoughts[ok], truth[ok]) >= 0.95


def test_scored_mask_skips_start_and_a_second_after_each_switch():
    t = np.arange(0, 10, 0.5)
    truth = np.array(["disperse"] * 10 + ["aggregate"] * 10, dtype=object)
    mask = scored_mask(t, truth)
    assert not mask[t < 2].any() and not mask[(t >= 5) & (t < 6)].any()
    assert mask[(t >= 2) & (t < 5)].all() and mask[t >= 6].all()


def test_calibration_with_one_cue_is_refused():
    _, X, cues = synth_metrics([("disperse", 60)], seed=1)
    with pytest.raises(CalibrationError, match="only one cue"):
        train_thought_model(X, cues)


def test_calibration_shorter_than_two_cycles_is_refused():
    _, X, cues = synth_metrics([("disperse", 30), ("aggregate", 30)], seed=1)
    with pytest.raises(CalibrationError, match="shorter than 2 cycles"):
        train_thought_model(X, cues)


def test_constant_metric_is_refused():
    _, X, cues = synth_metrics(CALIB, seed=1)
    X[:, 1] = 0.5
    with pytest.raises(CalibrationError, match="'meditation' is constant"):
        check_calibration(X, cues)


def test_cues_unrelated_to_the_signal_give_no_model():
    _, X, cues = synth_metrics(CALIB, seed=1)
    rng = np.random.default_rng(0)
    shuffled = np.array([["disperse", "aggregate"][i] for i in (np.arange(len(cues)) // 10 % 2)], dtype=object)
    X = X[rng.permutation(len(X))]            # thoughts no longer follow the cue blocks
    with pytest.raises(CalibrationError, match="do not follow the cues"):
        train_thought_model(X, shuffled)


def test_gaps_in_calibration_are_skipped_and_counted():
    _, X, cues = synth_metrics(CALIB, seed=3, dropouts_per_min=6.0)
    n_nan = int(np.isnan(X).any(axis=1).sum())
    assert n_nan > 5
    model, report = train_thought_model(X, cues)
    assert report.n_missing == n_nan and model.training["n_missing"] == n_nan
    assert np.all(np.isfinite(model.hmm.means))


def test_model_json_round_trip_is_exact(tmp_path):
    model, _ = trained(2)
    path = tmp_path / "model.json"
    save_model(path, model)
    d = json.loads(path.read_text())
    assert d["format"] == FORMAT and d["version"] == VERSION and d["n_states"] == 2
    back = load_model(path)
    for name in ("startprob", "transmat", "means", "covars"):
        assert np.array_equal(getattr(back.hmm, name), getattr(model.hmm, name))
    assert back.state_thoughts == model.state_thoughts
    _, X, _ = synth_metrics(TEST, seed=9)
    assert np.array_equal(ThoughtDecoder(back).push(X)[0], ThoughtDecoder(model).push(X)[0])


@pytest.mark.parametrize("edit,message", [
    (lambda d: d.update(version=99), "version 99"),
    (lambda d: d.update(format="other"), "not a bsi-mj thought model"),
    (lambda d: d.update(means=[[0.1, 0.2], [0.3, 0.4]]), "means have shape"),
    (lambda d: d.update(covars=[[[1, 0, 0], [0, 1, 0], [0, 0, 1]]]), "covars has shape"),
    (lambda d: d["transmat"].__setitem__(0, [0.9, 0.9]), "transmat row"),
    (lambda d: d.update(covars=[[[1, 2, 0], [2, 1, 0], [0, 0, 1]]] * 2), "not positive definite"),
    (lambda d: d.pop("means"), "lacks field 'means'"),
    (lambda d: d.update(state_thoughts=["aggregate", "aggregate"]), "state_thoughts"),
])
def test_bad_model_files_fail_clearly(tmp_path, edit, message):
    model, _ = trained(2)
    d = model_to_dict(model)
    edit(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(ModelError, match=message):
        load_model(path)


def test_model_file_that_is_not_json(tmp_path):
    p = tmp_path / "m.json"
    p.write_text("{not json")
    with pytest.raises(ModelError, match="not valid JSON"):
        load_model(p)
