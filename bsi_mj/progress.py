"""A one-line terminal progress bar for long runs (redrawn in place on a terminal)."""
from __future__ import annotations

import sys
import time
from typing import TextIO


class ProgressBar:
    """Shows a fraction done and a status text, at most a few times a second.

    On a terminal the line is redrawn in place; elsewhere (logs, CI) a line is printed at
    every 10% so the output stays short.
    """

    def __init__(self, label: str, stream: TextIO | None = None, enabled: bool = True, width: int = 24) -> None:
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.width = width
        self._tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._last_draw = 0.0
        self._last_decile = -1

    def update(self, fraction: float, status: str = "") -> None:
        if not self.enabled:
            return
        fraction = min(max(fraction, 0.0), 1.0)
        now = time.monotonic()
        decile = int(fraction * 10)
        if self._tty:
            if now - self._last_draw < 0.2 and fraction < 1.0:
                return
            filled = int(round(fraction * self.width))
            bar = "#" * filled + "." * (self.width - filled)
            self.stream.write(f"\r{self.label} [{bar}] {100 * fraction:5.1f}% {status}\x1b[K")
            self.stream.flush()
        elif decile > self._last_decile:
            self.stream.write(f"{self.label} {100 * fraction:5.1f}% {status}\n")
            self.stream.flush()
        self._last_draw = now
        self._last_decile = max(self._last_decile, decile)

    def finish(self, message: str) -> None:
        if not self.enabled:
            return
        if self._tty:
            self.stream.write("\r\x1b[K")
        self.stream.write(f"{self.label}: {message}\n")
        self.stream.flush()
