"""What a camera records of a rendered image: each value plus independent
Gaussian read noise, rounded and clipped to 8 bits.

Two ways of drawing the same noise (`SENSORS`, the default first):

- `quantile`: each value's noise is the Gaussian quantile at the centre of
  one of 65,536 equal slices of probability, the slice drawn from 16 random
  bits, two values to a 32-bit word of the generator and each frame in
  whole words (a table look-up, compiled: `_quantile_record`). Its distribution is
  the Gaussian's cut at +-4.17 SD (the outermost slices' centres, beyond
  which a Gaussian falls with probability 3e-5), in steps far below the
  8-bit rounding.
- `normal`: NumPy's float64 Gaussian (the ziggurat) for every value: the
  sensor of simulator versions before 7, whose recordings it writes to the
  byte, at several times the cost.

Either way the draws run in the images' order, so that frames drawn one by
one or a sequence at once see the same noise.
"""

from __future__ import annotations

from functools import lru_cache
from statistics import NormalDist

import numba
import numpy as np

#: The sensors (`SimulationConfig.sensor`), the default first.
SENSORS = ("quantile", "normal")
#: Bits of each value's draw under `quantile`.
QUANTILE_BITS = 16


@lru_cache(maxsize=1)
def _quantiles() -> np.ndarray:
    """The standard Gaussian's quantiles at the centres of 2^16 equal slices
    of probability, `(65536,)` float64, read-only."""
    n = 1 << QUANTILE_BITS
    inv = NormalDist().inv_cdf
    q = np.array([inv((i + 0.5) / n) for i in range(n // 2)])
    table = np.concatenate([q, -q[::-1]])  # exactly symmetric
    table.flags.writeable = False
    return table


def record(images: np.ndarray, noise_sd: float, rng: np.random.Generator, sensor: str = SENSORS[0]):
    """Rendered `images` `(..., H, W, 3)` (float RGB) as `sensor` records them
    with read noise of SD `noise_sd` -> uint8 BGR (OpenCV's channel order),
    the same shape, contiguous."""
    if sensor == "quantile":
        # Each frame's values take whole 32-bit words, so that frames drawn
        # one by one draw what the sequence draws at once.
        values = int(np.prod(images.shape[-3:]))
        frames = images.size // values if values else 0
        words = rng.integers(0, 1 << 32, (frames, -(-values // 2)), dtype=np.uint32)
        bits = words.astype("<u4").view("<u2")[:, :values].reshape(images.shape)
        out = np.empty(images.shape, np.uint8)
        rgb = np.ascontiguousarray(images, float).reshape(-1, 3)
        _quantile_record(rgb, bits.reshape(-1, 3), noise_sd * _quantiles(), out.reshape(-1, 3))
        return out
    if sensor == "normal":
        noisy = rng.normal(0.0, noise_sd, images.shape)
        noisy += images  # in place: the same sums as images + noise
        np.clip(np.rint(noisy, out=noisy), 0, 255, out=noisy)
        return noisy[..., ::-1].astype(np.uint8, order="C")  # RGB -> BGR in the one copy
    raise ValueError(f"sensor must be one of {', '.join(SENSORS)}, not {sensor!r}")


@numba.njit(cache=True, error_model="numpy", nogil=True)
def _quantile_record(rgb, bits, noise, bgr):
    """`bgr[i, 2 - c] = clip(rint(rgb[i, c] + noise[bits[i, c]]), 0, 255)`."""
    for i in range(rgb.shape[0]):
        for c in range(3):
            v = np.rint(rgb[i, c] + noise[bits[i, c]])
            bgr[i, 2 - c] = min(max(v, 0.0), 255.0)
