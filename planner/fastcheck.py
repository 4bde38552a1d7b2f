"""Compiled validity checks on the planner's lookup grid: one call per OMPL state or motion.

For: ``planner.rrt`` (the OMPL state validity checker and motion validator) and ``planner.guide`` (the grid
search), where the checks are most of the planning time: a motion of 2 m checked at 5 cm steps in pure
Python cost ~15 µs; here it costs about as much as the call itself (< 1 µs).
Consumes: the flat arrays of a ``planner.cost.ClearanceGrid`` (``valid``: 0 blocked, 1 free, 2 not filled
yet, 3 marginal; ``clear``: clearance at cell centres), a parameter vector (``params`` below) and an
optional local mask for this plan only: per fine cell, a lower bound on the distance from the cell's centre
to unknown space (``inf`` where it does not apply), which keeps points within the braking horizon away from
unknown space (``planner.horizon``).
Produces: result codes.  ``OK`` (1) valid; ``BLOCKED`` (0) some checked point is not; a negative code
``-(index + 1)``: the point's fine cell lies in a block that has not been filled yet (the caller fills the
block, ``ClearanceGrid.fill_at_index(index)``, and calls again).

The kernels keep the GIL: each call is about a microsecond, and releasing and retaking the GIL that
often can starve the other threads of the process (the companion's event loop, when planning runs in
a worker thread: 20 ms ticks late by p99 33–142 ms against 34–47 ms keeping it, on the loaded machine).

Soundness is the grid's (see ``planner.cost``): a point is valid in a free cell, or in a marginal cell when
``clearance(centre) - |point - centre| >= r_pt``; points along a motion are ``check_step_m`` apart.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

OK = 1
BLOCKED = 0

# indices into the parameter vector
P_LO = 0          # 0..2  grid lower corner (m)
P_HI = 3          # 3..5  grid upper corner (m)
P_INV = 6         # 1 / cell size
P_RES = 7         # cell size (m)
P_SX = 8          # flat stride of the first index
P_SY = 9          # flat stride of the second index
P_RPT = 10        # clearance a checked point needs (m)
P_INV_STEP = 11   # 1 / check_step_m
P_MAX_YAW = 12    # largest yaw change of one motion (rad, with a tiny tolerance)
P_TAN2 = 13       # tan^2 of the largest climb angle (with a tiny tolerance)
P_HZ0 = 14        # 14..16 first fine index (i, j, k) of the local mask
P_HZN = 17        # 17..19 its shape (0 = no mask)
P_RUNK = 20       # distance to unknown space a point inside the mask needs (m)
P_N = 21          # 21..23 grid shape in cells (indices are clamped to it)
N_PARAMS = 24


def make_params(lo, hi, res: float, shape, r_pt: float, check_step_m: float, max_yaw_rad: float,
                tan2_climb: float, mask_origin=(0, 0, 0), mask_shape=(0, 0, 0), mask_need_m: float = 0.0
                ) -> np.ndarray:
    p = np.zeros(N_PARAMS)
    p[P_LO:P_LO + 3] = lo
    p[P_HI:P_HI + 3] = hi
    p[P_INV] = 1.0 / res
    p[P_RES] = res
    p[P_SX] = int(shape[1]) * int(shape[2])
    p[P_SY] = int(shape[2])
    p[P_N:P_N + 3] = shape
    p[P_RPT] = r_pt
    p[P_INV_STEP] = 1.0 / check_step_m
    p[P_MAX_YAW] = max_yaw_rad
    p[P_TAN2] = tan2_climb
    p[P_HZ0:P_HZ0 + 3] = mask_origin
    p[P_HZN:P_HZN + 3] = mask_shape
    p[P_RUNK] = mask_need_m
    return p


@njit(cache=True)
def _mask_ok(P, mask, x, y, z, i, j, k):
    mi, mj, mk = i - int(P[14]), j - int(P[15]), k - int(P[16])
    if 0 <= mi < P[17] and 0 <= mj < P[18] and 0 <= mk < P[19]:
        d = mask[mi, mj, mk]
        if d < P[20] + 2.0 * P[7]:      # (cells far from unknown space need no square root)
            f = P[7]
            dx = x - (P[0] + (i + 0.5) * f)
            dy = y - (P[1] + (j + 0.5) * f)
            dz = z - (P[2] + (k + 0.5) * f)
            if d - math.sqrt(dx * dx + dy * dy + dz * dz) < P[20]:
                return False
    return True


@njit(cache=True)
def mask_ok(P, mask, x, y, z):
    """Whether a point keeps the distance to unknown space the local mask asks for."""
    if P[17] <= 0 or not (P[0] <= x <= P[3] and P[1] <= y <= P[4] and P[2] <= z <= P[5]):
        return True
    inv = P[6]
    return _mask_ok(P, mask, x, y, z, min(int((x - P[0]) * inv), int(P[21]) - 1),
                    min(int((y - P[1]) * inv), int(P[22]) - 1), min(int((z - P[2]) * inv), int(P[23]) - 1))


@njit(cache=True)
def _point(valid, clear, P, mask, x, y, z):
    if not (P[0] <= x <= P[3] and P[1] <= y <= P[4] and P[2] <= z <= P[5]):
        return BLOCKED
    inv = P[6]
    i = min(int((x - P[0]) * inv), int(P[21]) - 1)
    j = min(int((y - P[1]) * inv), int(P[22]) - 1)
    k = min(int((z - P[2]) * inv), int(P[23]) - 1)
    if P[17] > 0 and not _mask_ok(P, mask, x, y, z, i, j, k):
        return BLOCKED
    idx = i * int(P[8]) + j * int(P[9]) + k
    v = valid[idx]
    if v == 1:
        return OK
    if v == 3:
        f = P[7]
        dx = x - (P[0] + (i + 0.5) * f)
        dy = y - (P[1] + (j + 0.5) * f)
        dz = z - (P[2] + (k + 0.5) * f)
        if clear[idx] - math.sqrt(dx * dx + dy * dy + dz * dz) >= P[10]:
            return OK
        return BLOCKED
    if v == 2:
        return -(idx + 1)
    return BLOCKED


@njit(cache=True)
def point_code(valid, clear, P, mask, x, y, z):
    """The code of one state (position only)."""
    return _point(valid, clear, P, mask, x, y, z)


@njit(cache=True)
def motion_code(valid, clear, P, mask, ax, ay, az, ayaw, bx, by, bz, byaw):
    """The code of the straight motion a → b (yaw in radians, unwrapped): the yaw-change and climb-angle
    limits, then the points b, and every ``check_step_m`` from a (excluded) to b."""
    if abs(byaw - ayaw) > P[12]:
        return BLOCKED
    dx, dy, dz = bx - ax, by - ay, bz - az
    h2 = dx * dx + dy * dy
    if dz * dz > P[13] * h2 and dz * dz > 1e-18:
        return BLOCKED
    L = math.sqrt(h2 + dz * dz)
    n = int(L * P[11]) + 1
    # the far end first (where a growing tree usually fails), then the rest in order
    c = _point(valid, clear, P, mask, bx, by, bz)
    if c != OK:
        return c
    for t in range(1, n):
        u = t / n
        c = _point(valid, clear, P, mask, ax + dx * u, ay + dy * u, az + dz * u)
        if c != OK:
            return c
    return OK


@njit(cache=True)
def points_code(valid, clear, P, mask, pts, out):
    """Codes of many points at once (``out`` int64, one per point)."""
    for m in range(pts.shape[0]):
        out[m] = _point(valid, clear, P, mask, pts[m, 0], pts[m, 1], pts[m, 2])


EMPTY_MASK = np.full((1, 1, 1), np.inf, dtype=np.float32)


def warm_up() -> None:
    """Compile (or load from the cache) the kernels before the first plan."""
    valid = np.ones(8, dtype=np.uint8)
    mask_ok(make_params((0.0, 0.0, 0.0), (2.0, 2.0, 2.0), 1.0, (2, 2, 2), 0.1, 0.05, 1.0, 1.0), EMPTY_MASK,
            0.5, 0.5, 0.5)
    clear = np.ones(8, dtype=np.float32)
    P = make_params((0.0, 0.0, 0.0), (2.0, 2.0, 2.0), 1.0, (2, 2, 2), 0.1, 0.05, 1.0, 1.0)
    point_code(valid, clear, P, EMPTY_MASK, 0.5, 0.5, 0.5)
    motion_code(valid, clear, P, EMPTY_MASK, 0.5, 0.5, 0.5, 0.0, 1.5, 1.5, 1.5, 0.0)
    points_code(valid, clear, P, EMPTY_MASK, np.zeros((1, 3)), np.zeros(1, dtype=np.int64))
