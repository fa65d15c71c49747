"""Bisection on candidates at once (`data.support.bisection`): the same
number, to the bit, as the halvings asked one at a time."""

import numpy as np
import pytest

from mirror_neurons.data.support.bisection import bisect


def one_at_a_time(above, lo, hi, steps):
    """The textbook bisection, one question per halving."""
    for _ in range(steps):
        x = 0.5 * (lo + hi)
        lo, hi = (x, hi) if above(x) else (lo, x)
    return 0.5 * (lo + hi)


@pytest.mark.parametrize("depth", [1, 2, 3, 5, 7])
@pytest.mark.parametrize("steps", [0, 1, 4, 10, 18, 23])
def test_the_tree_walk_is_the_halvings_to_the_bit(steps, depth):
    rng = np.random.default_rng(steps * 10 + depth)
    for _ in range(20):
        lo, hi = sorted(rng.uniform(-50.0, 50.0, 2))
        root = rng.uniform(lo - 1.0, hi + 1.0)  # also outside: the result sits at a bound
        asked = []

        def above(xs, root=root, asked=asked):
            asked.append(len(xs))
            return xs < root

        got = bisect(above, lo, hi, steps, depth)
        assert got == one_at_a_time(lambda x, root=root: x < root, lo, hi, steps)
        # One call per `depth` halvings, each of the tree's midpoints.
        full, rest = divmod(steps, depth)
        assert asked == [2**depth - 1] * full + ([2**rest - 1] if rest else [])


def test_a_question_that_is_no_threshold_still_walks_the_same_path():
    """The walk follows the answers wherever they lead (a question not monotone in x)."""
    wiggle = lambda x: np.sin(37.0 * np.asarray(x)) > 0.1  # noqa: E731
    for depth in (2, 4, 6):
        assert bisect(wiggle, 0.0, 3.0, 17, depth) == one_at_a_time(wiggle, 0.0, 3.0, 17)


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError, match=r"^need steps >= 0 and depth >= 1, not 3 and 0$"):
        bisect(lambda xs: xs > 0, 0.0, 1.0, 3, depth=0)
    with pytest.raises(ValueError, match=r"^need steps >= 0 and depth >= 1, not -1 and 5$"):
        bisect(lambda xs: xs > 0, 0.0, 1.0, -1)
