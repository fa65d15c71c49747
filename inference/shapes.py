"""The few array sizes compiled programs see.

XLA compiles one program per shape of its inputs. Recordings of one design
differ a little in how many frames and sequences each fit, recognition or
check reads, so without care every fit compiles its own programs. Two ways
make shapes repeat, rows masked or dropped where padded:

- a fit's data, which one program must see whole, are padded up to the
  next size of one ladder (`bucket`): four sizes per octave, so a padded
  array is at most a quarter larger than the rows it holds;
- work done row by row (the map's readings, recognition, residuals) runs
  in blocks of a fixed number of rows (`row_blocks`), one program for
  every number of rows; so does work done draw by draw (the map's
  readings, in blocks of `DRAW_BLOCK` draws), and recognition reads its
  sequences' frames padded to a multiple of `TIME_BLOCK`.
"""

from __future__ import annotations

import numpy as np

#: The smallest padded size.
SMALLEST = 8
#: Sizes per doubling (the ladder's rungs are `m * 2**e` for m in 8, 10, 12, 14).
RUNGS = 4


def bucket(n: int) -> int:
    """The smallest size of the ladder that holds `n` rows (`n` itself when
    it is 0)."""
    if n <= 0:
        return 0
    if n <= SMALLEST:
        return SMALLEST
    octave = 1 << (int(n - 1).bit_length() - 1)  # the power of two below n
    step = max(octave // RUNGS, 1)
    return -(-n // step) * step


def pad_rows(x, size: int, fill=0):
    """`x` with rows of `fill` appended up to `size` along its first axis
    (numpy; `x` itself when it has `size` rows already)."""
    x = np.asarray(x)
    extra = size - x.shape[0]
    if extra < 0:
        raise ValueError(f"{x.shape[0]} rows do not fit in {size}")
    if extra == 0:
        return x
    return np.concatenate([x, np.full((extra,) + x.shape[1:], fill, x.dtype)])


#: Rows per block of work done row by row: the map's readings and residuals
#: of frames, and recognition's sequences.
FRAME_BLOCK = 512
SEQUENCE_BLOCK = 64
#: Draws per block of the map's readings.
DRAW_BLOCK = 50
#: Recognition pads a sequence's frames to a multiple of this (masked).
TIME_BLOCK = 16


def time_steps(t: int) -> int:
    """The frames recognition reads of sequences of `t` frames: `t` rounded
    up to a multiple of `TIME_BLOCK` (0 stays 0)."""
    return -(-t // TIME_BLOCK) * TIME_BLOCK


def row_blocks(n: int, block: int) -> list[slice]:
    """The rows `[0, n)` in consecutive slices of at most `block` rows, each
    to be padded to `block` (`pad_rows`) and computed by one program."""
    return [slice(i, min(i + block, n)) for i in range(0, n, block)]


def in_blocks(fn, arrays: tuple, block: int, axis: int = 0, fill=0) -> np.ndarray:
    """`fn(*arrays)` computed on their rows (aligned on the first axis) in
    blocks of exactly `block` rows, the last padded with `fill` (`row_blocks`,
    one program for any number of rows): the blocks' outputs, padding
    dropped, joined along their rows' `axis`."""
    arrays = tuple(np.asarray(a) for a in arrays)
    parts = []
    for rows in row_blocks(len(arrays[0]), block):
        out = np.asarray(fn(*(pad_rows(a[rows], block, fill) for a in arrays)))
        parts.append(np.take(out, np.arange(rows.stop - rows.start), axis=axis))
    return np.concatenate(parts, axis=axis) if parts else np.asarray(fn(*arrays))
