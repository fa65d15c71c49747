"""Bisection that asks its question of several candidates at once.

A bisection of `steps` halvings asks one question per halving, each of the
answer to the one before. When a question costs a call whose price hardly
grows with the number of candidates (the hand's kinematics, vectorised over
postures), it is cheaper to ask it of every midpoint the next `depth`
halvings could reach, `2**depth - 1` of them, in one call, and then walk down
that tree. The walk visits exactly the midpoints the halvings one at a time
would, computed by the same arithmetic, so the result is the same number.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def bisect(
    above: Callable[[np.ndarray], np.ndarray], lo: float, hi: float, steps: int, depth: int = 5
) -> float:
    """The midpoint of [lo, hi] after `steps` halvings, each keeping the
    upper half `(x, hi)` where `above(x)` holds and the lower `(lo, x)`
    otherwise, x being the interval's midpoint `0.5 * (lo + hi)`.

    `above` is given the midpoints of k <= `depth` halvings at once, a
    `(2**k - 1,)` float array in breadth-first order, and returns a boolean
    array of the same shape; the answer is the one the halvings asked one
    at a time would reach, to the bit."""
    if steps < 0 or depth < 1:
        raise ValueError(f"need steps >= 0 and depth >= 1, not {steps} and {depth}")
    while steps > 0:
        levels = min(depth, steps)
        # The tree's midpoints, breadth first: node i's halves are 2i + 1 (upper), 2i + 2 (lower).
        mids, row = [], [(lo, hi)]
        for _ in range(levels):
            below = []
            for a, b in row:
                m = 0.5 * (a + b)
                mids.append(m)
                below += [(m, b), (a, m)]
            row = below
        up = np.asarray(above(np.array(mids)), bool)
        i = 0
        for _ in range(levels):
            lo, hi, i = (mids[i], hi, 2 * i + 1) if up[i] else (lo, mids[i], 2 * i + 2)
        steps -= levels
    return 0.5 * (lo + hi)
