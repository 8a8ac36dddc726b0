"""Emotiv EPOC channel labels and the eye-movement channels, in the headset's order."""
from __future__ import annotations

from collections.abc import Sequence

from decoding.errors import RecordingError

#: The 14 EPOC channels in the order the headset streams them (10-20 labels).
EPOC_CHANNELS: tuple[str, ...] = (
    "AF3", "F7", "F3", "FC5", "T7", "P7", "O1", "O2", "P8", "T8", "FC6", "F4", "F8", "AF4",
)

#: Channels the EOG decoder reads: F7 - F8 is horizontal gaze, AF3 + AF4 vertical gaze.
EOG_CHANNELS: tuple[str, ...] = ("AF3", "F7", "F8", "AF4")

#: Sample rates the EPOC family streams (EPOC/EPOC+ 128 Hz, EPOC X optionally 256 Hz).
EPOC_RATES_HZ: tuple[float, ...] = (128.0, 256.0)

#: The three performance metrics the thought decoder uses, in model column order.
METRICS: tuple[str, ...] = ("engagement", "meditation", "excitement")

#: The two thoughts: cue labels in calibration files and decoded labels.
THOUGHTS: tuple[str, ...] = ("disperse", "aggregate")


def channel_indices(labels: Sequence[str], wanted: Sequence[str] = EOG_CHANNELS) -> list[int]:
    """Column index of each wanted channel in ``labels``; raises if one is missing."""
    index = {label: i for i, label in enumerate(labels)}
    missing = [w for w in wanted if w not in index]
    if missing:
        raise RecordingError(
            f"missing channel(s) {', '.join(missing)} (have {', '.join(labels) or 'none'}); "
            f"the eye-movement decoder needs {', '.join(wanted)}"
        )
    return [index[w] for w in wanted]
