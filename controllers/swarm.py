"""The Brain-Swarm Interface swarm law (Suresh & Schwager): pairwise potential plus a common drift.

For robot i of M with radius r the paper's law is

    dx_i/dt = sum_j f_ab(x_i, x_j) + v,
    f_ab(x_i, x_j) = a (x_j - x_i) / g_ij^2  -  b (x_j - x_i) / g_ij^3,   g_ij = |x_j - x_i| - 2r,

with a in m^2/s (attraction), b in m^3/s (repulsion) and v the common drift in m/s.
A pair balances where a g = b, i.e. at centre distance 2r + b/a.

The formula is singular at g = 0 and changes sign below it (repulsion turns into attraction),
which would pull overlapping robots into each other. Here the gap is floored at a small positive
``min_gap_m`` (below b/a, so the floor is on the repulsive side): a pair closer than 2r + min_gap_m
is pushed apart along the line joining them with the repulsion magnitude the law has at the floor,
never attracted. Coincident robots have no direction to be pushed along and contribute zero, so the
result is always finite. Everything is vectorised over the M^2 pairs (numpy only, in row blocks).
"""

from __future__ import annotations

import numpy as np

__all__ = ["potential_velocity", "pair_equilibrium_distance_m", "default_min_gap_m"]


def pair_equilibrium_distance_m(a: float, b: float, radius_m: float) -> float:
    """Centre distance at which the pair force vanishes: 2r + b/a (m), from a g = b.

    Why: it is the length scale of the formation; tests and gain presets are checked against it.
    """
    a, b, radius_m = _check_gains(a, b, radius_m)
    return 2.0 * radius_m + b / a


def default_min_gap_m(a: float, b: float, radius_m: float) -> float:
    """Default gap floor (m): min(0.1 r, 0.25 b/a), or 0.25 b/a for point robots (r = 0).

    Why: well below the equilibrium gap b/a, so the floored pair is always repulsive, and small
    against the robot size, so the law is unchanged wherever robots do not (nearly) touch.
    """
    a, b, radius_m = _check_gains(a, b, radius_m)
    quarter_equilibrium_gap_m = 0.25 * b / a
    if radius_m > 0.0:
        return min(0.1 * radius_m, quarter_equilibrium_gap_m)
    return quarter_equilibrium_gap_m


def potential_velocity(
    positions_m,
    a: float,
    b: float,
    radius_m: float,
    drift=(0.0, 0.0),
    *,
    min_gap_m: float | None = None,
) -> np.ndarray:
    """Velocity (M, 2) in m/s that the swarm law gives each robot at ``positions_m`` (M, 2) in m.

    a: attraction gain (m^2/s) > 0; b: repulsion gain (m^3/s) > 0; radius_m: robot radius r >= 0;
    drift: common velocity v (2,) in m/s added to every robot.
    min_gap_m: floor on the gap g = |x_j - x_i| - 2r (m); must lie in (0, b/a) so that the floor is
    repulsive. Default: ``default_min_gap_m``. Pairs closer than 2r + min_gap_m are pushed apart at
    the floor's repulsion magnitude (never attracted); coincident robots contribute zero.
    With M = 1 the result is just the drift.
    """
    x = np.asarray(positions_m, dtype=float)
    if x.ndim != 2 or x.shape[1] != 2:
        raise ValueError(f"positions_m must have shape (M, 2), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("positions_m contains NaN or inf")
    a, b, radius_m = _check_gains(a, b, radius_m)
    v = np.asarray(drift, dtype=float)
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        raise ValueError(f"drift must be a finite 2-vector in m/s, got {drift!r}")
    if min_gap_m is None:
        min_gap_m = default_min_gap_m(a, b, radius_m)
    min_gap_m = float(min_gap_m)
    if not (0.0 < min_gap_m < b / a):
        raise ValueError(f"min_gap_m must lie in (0, b/a = {b / a:.6g}) m, got {min_gap_m!r}")

    # Rows are processed in blocks whose (rows, M) temporaries stay near 64 KiB: larger arrays make
    # glibc map and trim fresh pages on every call, which measured ~3x slower at M = 128.
    rows_per_block = max(1, _BLOCK_ELEMENTS // max(x.shape[0], 1))
    out = np.empty_like(x)
    for start in range(0, x.shape[0], rows_per_block):
        stop = min(start + rows_per_block, x.shape[0])
        out[start:stop] = _pair_sum_m_s(x, start, stop, a, b, radius_m, min_gap_m)
    return out + v


_BLOCK_ELEMENTS = 8192


def _pair_sum_m_s(x: np.ndarray, start: int, stop: int, a: float, b: float, radius_m: float, min_gap_m: float) -> np.ndarray:
    """sum_j f_ab(x_i, x_j) (m/s) for robots i in [start, stop) against all robots x (M, 2).

    In-place arithmetic keeps three (B, M) temporaries; the matrix product avoids a (B, M, 2) one.
    """
    xi = x[start:stop]
    # Components of x_j - x_i, squared in place, then summed into the distance |x_j - x_i|.
    dist_m = x[None, :, 0] - xi[:, None, 0]
    coef_1_s = x[None, :, 1] - xi[:, None, 1]
    np.multiply(dist_m, dist_m, out=dist_m)
    np.multiply(coef_1_s, coef_1_s, out=coef_1_s)
    dist_m += coef_1_s
    np.sqrt(dist_m, out=dist_m)
    floored = dist_m < 2.0 * radius_m + min_gap_m
    # Gap g, floored; then the scalar a/g^2 - b/g^3 (1/s) multiplying (x_j - x_i); < 0 is repulsion.
    np.subtract(dist_m, 2.0 * radius_m, out=coef_1_s)
    np.maximum(coef_1_s, min_gap_m, out=coef_1_s)
    g_cubed = coef_1_s * coef_1_s
    g_cubed *= coef_1_s
    coef_1_s *= a
    coef_1_s -= b
    coef_1_s /= g_cubed
    own = np.arange(stop - start)
    coef_1_s[own, start + own] = 0.0  # a robot exerts no force on itself
    floored[own, start + own] = False
    if np.any(floored):
        # Below the floor keep the floor's force magnitude along the unit vector (not along
        # x_j - x_i, which fades to zero as robots merge): coef_floor (2r + min_gap) / |d|.
        # Coincident robots have no direction to be pushed along and get zero.
        coef_floor_1_s = (a * min_gap_m - b) / min_gap_m**3 * (2.0 * radius_m + min_gap_m)
        held = np.divide(coef_floor_1_s, dist_m, out=np.zeros_like(dist_m), where=dist_m > 0.0)
        np.copyto(coef_1_s, held, where=floored)
    # sum_j coef_ij (x_j - x_i) = (coef @ x)_i - (sum_j coef_ij) x_i.
    return coef_1_s @ x - coef_1_s.sum(axis=1)[:, None] * xi


def _check_gains(a: float, b: float, radius_m: float) -> tuple[float, float, float]:
    """Validate gains and radius: a > 0 (m^2/s), b > 0 (m^3/s), r >= 0 (m), all finite."""
    a, b, radius_m = float(a), float(b), float(radius_m)
    if not (np.isfinite(a) and a > 0.0):
        raise ValueError(f"attraction gain a must be finite and > 0 (m^2/s), got {a!r}")
    if not (np.isfinite(b) and b > 0.0):
        raise ValueError(f"repulsion gain b must be finite and > 0 (m^3/s), got {b!r}")
    if not (np.isfinite(radius_m) and radius_m >= 0.0):
        raise ValueError(f"radius_m must be finite and >= 0, got {radius_m!r}")
    return a, b, radius_m
