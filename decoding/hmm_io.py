"""Thought models as versioned JSON: readable, diffable, checked on load."""
from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from decoding.channels import METRICS, THOUGHTS
from decoding.errors import ModelError
from decoding.hmm import GaussianHMM
from decoding.thoughts import ThoughtModel

FORMAT = "bsi-mj-thought-hmm"
VERSION = 1


def model_to_dict(model: ThoughtModel) -> dict:
    h = model.hmm
    return {
        "format": FORMAT,
        "version": VERSION,
        "features": list(model.features),
        "n_states": h.n_states,
        "state_thoughts": list(model.state_thoughts),
        "match_score": model.match_score,
        "startprob": h.startprob.tolist(),
        "transmat": h.transmat.tolist(),
        "means": h.means.tolist(),
        "covars": h.covars.tolist(),
        "training": model.training,
    }


def save_model(path: str | Path, model: ThoughtModel) -> None:
    """Write the model as indented JSON (floats at full precision: reload is exact)."""
    Path(path).write_text(json.dumps(model_to_dict(model), indent=2, default=_jsonable) + "\n")


def _jsonable(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"cannot write {type(x).__name__} to JSON")


def model_from_dict(d: dict, source: str = "model") -> ThoughtModel:
    """Rebuild and validate a model; every problem is a ModelError naming the field."""
    if not isinstance(d, dict) or d.get("format") != FORMAT:
        raise ModelError(f"{source} is not a bsi-mj thought model (format {d.get('format') if isinstance(d, dict) else None!r}); "
                         "train one with 'bsi-mj train'")
    if d.get("version") != VERSION:
        raise ModelError(f"{source} is model format version {d.get('version')!r}; this bsi-mj reads version "
                         f"{VERSION}: retrain it with 'bsi-mj train'")
    try:
        features = tuple(d["features"])
        m = int(d["n_states"])
        thoughts = list(d["state_thoughts"])
        arrays = {k: np.array(d[k], dtype=float) for k in ("startprob", "transmat", "means", "covars")}
        match = float(d.get("match_score", float("nan")))
    except KeyError as exc:
        raise ModelError(f"{source} lacks field {exc.args[0]!r}; retrain it with 'bsi-mj train'") from None
    except (TypeError, ValueError) as exc:
        raise ModelError(f"{source} has a malformed field ({exc}); retrain it with 'bsi-mj train'") from None
    if features != METRICS:
        raise ModelError(f"{source} uses features {list(features)}, expected {list(METRICS)}")
    if len(thoughts) != m or any(t not in THOUGHTS for t in thoughts) or set(thoughts) != set(THOUGHTS):
        raise ModelError(f"{source}: state_thoughts must list {m} entries covering {list(THOUGHTS)}, got {thoughts}")
    means = arrays["means"]
    if means.shape != (m, len(METRICS)):
        raise ModelError(f"{source}: means have shape {means.shape}, expected ({m}, {len(METRICS)})")
    hmm = GaussianHMM(arrays["startprob"], arrays["transmat"], means, arrays["covars"])
    return ThoughtModel(hmm, thoughts, match, features, dict(d.get("training", {})))


def load_model(path: str | Path) -> ThoughtModel:
    """Read a model written by :func:`save_model`; ModelError on any mismatch."""
    p = Path(path)
    try:
        text = p.read_text()
    except OSError as exc:
        raise ModelError(f"cannot read model {p}: {exc.strerror}") from None
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ModelError(f"{p} is not valid JSON (line {exc.lineno}): {exc.msg}") from None
    return model_from_dict(d, str(p))
