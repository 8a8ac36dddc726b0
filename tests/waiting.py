"""Polling helper for the real-time tests (twin, hardware trial)."""
import time


def wait_for(predicate, timeout_s: float = 1.0, step_s: float = 0.0005) -> float | None:
    """Seconds until predicate() holds, or None on timeout."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout_s:
        if predicate():
            return time.monotonic() - t0
        time.sleep(step_s)
    return None
