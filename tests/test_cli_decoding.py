"""The decoding commands end to end: synth -> train -> decode, and bad input -> one line, exit 2."""
import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from decoding.recordings import read_events_csv, read_truth_csv
from decoding.scoring import score_eye_events, thought_accuracy

try:
    from bsi_mj.cli import main as _main
except ImportError:                     # the main CLI module is not there: test our commands alone
    _main = None


def run(argv):
    if _main is not None:
        return _main([str(a) for a in argv])
    import argparse

    from bsi_mj import cli_decoding
    from bsi_mj.errors import UsageError
    parser = argparse.ArgumentParser(prog="bsi-mj")
    cli_decoding.register(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args([str(a) for a in argv])
    try:
        return int(args.handler(args) or 0)
    except UsageError as exc:
        print(f"bsi-mj: error: {exc}", file=sys.stderr)
        return 2


def read_csv(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def thought_files(tmp_path_factory):
    d = tmp_path_factory.mktemp("thought")
    calib, model, test = d / "calib.csv", d / "model.json", d / "test.csv"
    assert run(["synth", "metrics", "--schedule", "disperse:15,aggregate:15,disperse:15,aggregate:15",
                "--seed", 1, "--out", calib]) == 0
    assert run(["synth", "metrics", "--schedule", "aggregate:20,disperse:20,aggregate:20,disperse:20",
                "--seed", 2, "--out", test]) == 0
    return d, calib, model, test


def test_train_and_decode_thought(thought_files, capsys):
    d, calib, model, test = thought_files
    rows = read_csv(calib)
    assert list(rows[0]) == ["time", "engagement", "meditation", "excitement", "cue"]
    assert {r["cue"] for r in rows} == {"aggregate", "disperse"}
    capsys.readouterr()
    assert run(["train", "--metrics", calib, "--out", model]) == 0
    out = capsys.readouterr().out
    for word in ("iterations:", "converged", "log-likelihood:", "state 0", "state 1", "thought assignment", "match score"):
        assert word in out
    assert json.loads(model.read_text())["version"] == 1
    states = d / "states.csv"
    assert run(["decode", "thought", "--model", model, "--metrics", test, "--out", states]) == 0
    got = read_csv(states)
    truth = read_csv(test)
    assert list(got[0]) == ["time", "thought", "p_aggregate"] and len(got) == len(truth)
    times = np.array([float(r["time"]) for r in got])
    acc = thought_accuracy(times, [r["thought"] for r in got], [r["cue"] for r in truth])
    assert acc >= 0.95
    p = np.array([float(r["p_aggregate"]) for r in got])
    assert np.all((p >= 0) & (p <= 1)) and np.all((p > 0.5) == np.array([r["thought"] == "aggregate" for r in got]))
    assert "accuracy vs cue" in capsys.readouterr().out


@pytest.mark.parametrize("fmt", ["csv", "edf"])
def test_synth_and_decode_eog(tmp_path, fmt, capsys):
    eeg, truth, events = tmp_path / f"eeg.{fmt}", tmp_path / "truth.csv", tmp_path / "events.csv"
    assert run(["synth", "eeg", "--duration", 120, "--seed", 4, "--out", eeg, "--events", truth]) == 0
    assert run(["decode", "eog", "--eeg", eeg, "--out", events, "--truth", truth]) == 0
    assert "F1" in capsys.readouterr().out
    rows = read_csv(events)
    assert rows and list(rows[0]) == ["time", "direction"]
    assert {r["direction"] for r in rows} <= {"left", "right", "up", "down"}
    score = score_eye_events(read_events_csv(events), read_truth_csv(truth))
    assert score.f1 >= 0.95 and score.blink_rejection >= 0.95
    paper = tmp_path / "paper.csv"
    assert run(["decode", "eog", "--eeg", eeg, "--out", paper, "--method", "paper"]) == 0
    assert read_csv(paper) != rows


def test_console_script(tmp_path):
    exe = Path(sys.executable).with_name("bsi-mj")
    if not exe.exists():
        pytest.skip("console script not installed")
    calib = tmp_path / "c.csv"
    ok = subprocess.run([exe, "synth", "metrics", "--schedule", "disperse:30", "--out", calib],
                        capture_output=True, text=True)
    assert ok.returncode == 0
    bad = subprocess.run([exe, "train", "--metrics", calib, "--out", tmp_path / "m.json"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "only one cue" in bad.stderr
    assert "Traceback" not in bad.stderr


def _write(path, text):
    path.write_text(text)
    return path


@pytest.mark.parametrize("case,message", [
    ("one_cue", "only one cue"),
    ("short", "shorter than 2 cycles"),
    ("flat", "is constant"),
    ("missing_cue_column", "lacks column"),
    ("bad_schedule", "bad schedule entry"),
    ("no_file", "file not found"),
])
def test_bad_calibrations_exit_2(tmp_path, capsys, case, message):
    calib = tmp_path / "calib.csv"
    if case == "one_cue":
        run(["synth", "metrics", "--schedule", "aggregate:60", "--out", calib])
    elif case == "short":
        run(["synth", "metrics", "--schedule", "disperse:30,aggregate:30", "--out", calib])
    elif case == "flat":
        run(["synth", "metrics", "--schedule", "disperse:15,aggregate:15,disperse:15,aggregate:15", "--out", calib])
        rows = read_csv(calib)
        lines = ["time,engagement,meditation,excitement,cue"] + [
            f"{r['time']},{r['engagement']},0.5,{r['excitement']},{r['cue']}" for r in rows]
        _write(calib, "\n".join(lines) + "\n")
    elif case == "missing_cue_column":
        run(["synth", "metrics", "--schedule", "disperse:15,aggregate:15,disperse:15,aggregate:15",
             "--no-cue", "--out", calib])
    elif case == "bad_schedule":
        assert run(["synth", "metrics", "--schedule", "relax:10", "--out", calib]) == 2
        assert message in capsys.readouterr().err
        return
    elif case == "no_file":
        calib = tmp_path / "nothing.csv"
    capsys.readouterr()
    model = tmp_path / "model.json"
    assert run(["train", "--metrics", calib, "--out", model]) == 2
    err = capsys.readouterr().err
    assert message in err and err.startswith("bsi-mj: error:") and err.count("\n") == 1
    assert not model.exists()


def test_bad_eeg_and_model_exit_2(tmp_path, thought_files, capsys):
    _, calib, model, test = thought_files
    eeg = tmp_path / "eeg.csv"
    assert run(["synth", "eeg", "--duration", 10, "--out", eeg]) == 0
    lines = eeg.read_text().splitlines()
    header = lines[0].split(",")
    keep = [i for i, h in enumerate(header) if h != "AF4"]
    no_af4 = _write(tmp_path / "noaf4.csv", "\n".join(",".join(l.split(",")[i] for i in keep) for l in lines) + "\n")
    shuffled = _write(tmp_path / "shuf.csv", "\n".join([lines[0], lines[2], lines[1]] + lines[3:]) + "\n")
    dup = _write(tmp_path / "dup.csv", "\n".join([lines[0], lines[1], lines[1]] + lines[2:]) + "\n")
    capsys.readouterr()
    for path, message in ((no_af4, "AF4"), (shuffled, "backwards"), (dup, "duplicate time")):
        assert run(["decode", "eog", "--eeg", path, "--out", tmp_path / "ev.csv"]) == 2
        assert message in capsys.readouterr().err
    # a model of another version
    run(["train", "--metrics", calib, "--out", model])
    d = json.loads(model.read_text())
    d["version"] = 2
    old = _write(tmp_path / "v2.json", json.dumps(d))
    capsys.readouterr()
    assert run(["decode", "thought", "--model", old, "--metrics", test, "--out", tmp_path / "s.csv"]) == 2
    assert "version 2" in capsys.readouterr().err


def test_dead_metric_stream_is_refused_at_decode(tmp_path, thought_files, capsys):
    _, calib, model, test = thought_files
    run(["train", "--metrics", calib, "--out", model])
    rows = read_csv(test)
    dead = _write(tmp_path / "dead.csv", "time,engagement,meditation,excitement\n" + "".join(
        f"{r['time']},{r['engagement']},{r['meditation']},0.4\n" for r in rows))
    capsys.readouterr()
    assert run(["decode", "thought", "--model", model, "--metrics", dead, "--out", tmp_path / "s.csv"]) == 2
    assert "'excitement' is constant" in capsys.readouterr().err


def test_train_reports_the_iteration_cap(thought_files, tmp_path, capsys):
    _, calib, _, _ = thought_files
    capsys.readouterr()
    assert run(["train", "--metrics", calib, "--out", tmp_path / "m.json", "--max-iter", 1, "--tol", 1e-12]) == 0
    out = capsys.readouterr().out
    assert "iterations: 1 (iteration cap (1) reached" in out
    assert json.loads((tmp_path / "m.json").read_text())["training"]["converged"] is False
