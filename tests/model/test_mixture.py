"""Mixture densities (`model.mixture`) against scipy."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import stats

from mirror_neurons.model.mixture import (
    cell_logpdf_columns,
    mixture_logpdf,
)


@pytest.mark.parametrize("per_frame", [False, True])
def test_mixture_logpdf_matches_scipy(per_frame):
    """Extra variance (the map's noise) one per dimension, or one per frame
    and dimension (a frame-dependent noise)."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(6, 3))
    w = np.array([0.2, 0.5, 0.3])
    loc = rng.normal(size=(3, 3))
    scale = rng.uniform(0.5, 2.0, size=(3, 3))
    extra = rng.uniform(0.05, 0.5, size=(6, 3)) if per_frame else np.array([0.1, 0.2, 0.3])
    rows = np.broadcast_to(extra, x.shape)
    ref = np.log(
        [
            sum(
                w[k] * stats.multivariate_normal(loc[k], np.diag(scale[k] ** 2 + e)).pdf(xi)
                for k in range(3)
            )
            for xi, e in zip(x, rows, strict=True)
        ]
    )
    ours = mixture_logpdf(
        jnp.asarray(x),
        jnp.log(w),
        jnp.asarray(loc),
        jnp.asarray(scale),
        jnp.asarray(extra[:, None, :] if per_frame else extra),
    )
    np.testing.assert_allclose(ours, ref, rtol=1e-5)
    # Frames as columns (recognition's layout): (D, N) in, (C, N) out.
    cells = cell_logpdf_columns(
        jnp.asarray(x).T,
        jnp.log(w)[None].repeat(2, 0),
        jnp.asarray(loc)[None].repeat(2, 0),
        jnp.asarray(scale)[None].repeat(2, 0),
        jnp.asarray(extra).T if per_frame else jnp.asarray(extra),
    )
    np.testing.assert_allclose(cells[1], ref, rtol=1e-5)
