"""The renderer's per-pixel loops, compiled: each ray is tested against each
primitive whose image may hold it and a depth buffer keeps the nearest hit.

`render_frames` sets up each primitive's terms (per primitive, in numpy) and
these kernels do the per-pixel work that `render`, the reference painter,
does with whole-array numpy: the same float64 operations in the same order
(no fast-math, no fused multiply-adds), so the same bits. The tie rule is
the painter's: primitives are visited in order and a hit replaces the
buffer's only when strictly nearer, so the earlier primitive keeps a tie.

Compiled once per machine (numba's cache beside this file, or its user
cache when that is read-only).
"""

from __future__ import annotations

import math

import numba
import numpy as np

_jit = numba.njit(cache=True, error_model="numpy", nogil=True)


@_jit
def _dot(x0, x1, x2, y0, y1, y2):
    """A dot product of 3-vectors rounded as `render._dots`: `(x0 y0 + x1 y1) + x2 y2`."""
    return x0 * y0 + x1 * y1 + x2 * y2


@_jit
def _in_axes(x0, x1, x2, a):
    """`x @ a`: the coordinates of `x` along the columns of `a` (`render._in_axes`)."""
    return (_dot(x0, x1, x2, a[0, 0], a[1, 0], a[2, 0]),
            _dot(x0, x1, x2, a[0, 1], a[1, 1], a[2, 1]),
            _dot(x0, x1, x2, a[0, 2], a[1, 2], a[2, 2]))  # fmt: skip


@_jit
def _from_axes(a, x0, x1, x2):
    """`a @ x` (`render._from_axes`)."""
    return (_dot(a[0, 0], a[0, 1], a[0, 2], x0, x1, x2),
            _dot(a[1, 0], a[1, 1], a[1, 2], x0, x1, x2),
            _dot(a[2, 0], a[2, 1], a[2, 2], x0, x1, x2))  # fmt: skip


@_jit
def capsule_hits(rays, width, height, frame, squares, pa, pb, reach, ba, oa, terms, depth, owner):
    """Every capsule against the rays near its image, nearest hit kept.

    **Arguments:** `rays` `(H W, 3)` unit directions; capsule by capsule
    `(k, ...)`: `frame`, `squares` `(v0, v1, u0, u1)`, the ends' images
    `pa`, `pb` `(k, 2)`, `reach` (`render._stadium_pixels`'), `ba`, `oa`
    `(k, 3)` and `terms` `(k, 5)`: `baba, baoa, qc, end_a, end_b`
    (`render._capsule_terms`). `depth` (inf) and `owner` (-1), `(n H W,)`,
    are written: each pixel's nearest distance and its capsule.
    """
    for c in range(len(frame)):
        v0, v1, u0, u1 = squares[c, 0], squares[c, 1], squares[c, 2], squares[c, 3]
        ay, dy, ax, dx, rc = pa[c, 1], pb[c, 1] - pa[c, 1], pa[c, 0], pb[c, 0] - pa[c, 0], reach[c]
        b0, b1, b2 = ba[c, 0], ba[c, 1], ba[c, 2]
        o0, o1, o2 = oa[c, 0], oa[c, 1], oa[c, 2]
        baba, baoa, qc = terms[c, 0], terms[c, 1], terms[c, 2]
        end_a, end_b = terms[c, 3], terms[c, 4]
        base = frame[c] * (width * height)
        for row in range(v0, v1):
            # The part of the row within `reach` of the segment (as `_stadium_pixels`).
            y = row + 0.5
            if dy == 0.0:
                near = abs(y - ay) <= rc
                lo, hi = (0.0, 1.0) if near else (2.0, -1.0)
            else:
                s0, s1 = (y - rc - ay) / dy, (y + rc - ay) / dy
                lo, hi = min(s0, s1), max(s0, s1)
            lo, hi = max(lo, 0.0), min(hi, 1.0)
            if not lo <= hi:
                continue
            xa, xb = ax + lo * dx, ax + hi * dx
            first = max(int(math.ceil(min(xa, xb) - rc - 0.5)), u0)
            last = min(int(math.floor(max(xa, xb) + rc - 0.5)), u1 - 1)
            for col in range(first, last + 1):
                local = row * width + col
                r0, r1, r2 = rays[local, 0], rays[local, 1], rays[local, 2]
                bard = _dot(r0, r1, r2, b0, b1, b2)
                rdoa = _dot(r0, r1, r2, o0, o1, o2)
                t = _capsule_distance(bard, rdoa, baba, baoa, qc, end_a, end_b)
                pix = base + local
                if t < depth[pix]:
                    depth[pix] = t
                    owner[pix] = c


@_jit
def _capsule_distance(bard, rdoa, baba, baoa, qc, end_a, end_b):
    """One ray / capsule distance, inf on a miss (`render._hit_capsules`)."""
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    h = qb * qb - qa * qc
    t_body = (-qb - np.sqrt(h)) / qa
    y = baoa + t_body * bard
    if h >= 0 and y > 0 and y < baba and t_body > 0:
        return t_body
    at_a = y <= 0
    cb = rdoa if at_a else rdoa - bard
    hc = cb * cb - (end_a if at_a else end_b)
    t_cap = -cb - np.sqrt(hc)
    if hc > 0 and t_cap > 0:
        return t_cap
    return np.inf


@_jit
def solid_hits(rays, width, height, frame, squares, center, axes, extent, box, skip, labels,
               hand, depth, owner):  # fmt: skip
    """Every ellipsoid (`box` False) or box against the rays of its square,
    nearest hit kept, as `capsule_hits`.

    **Arguments:** per solid `(k, ...)`: `frame`, `squares`, `center` `(k,
    3)`, `axes` `(k, 3, 3)` (columns) and `extent` `(k, 3)` (radii or half
    extents) in the camera frame, and `skip`: that the solid is hidden
    where `labels` `(n H W,)` (the kinds painted before) say `hand`
    (`render_frames`' `object_occludes` False). Writes `depth`, `owner`.
    """
    for s in range(len(frame)):
        v0, v1, u0, u1 = squares[s, 0], squares[s, 1], squares[s, 2], squares[s, 3]
        base = frame[s] * (width * height)
        a = axes[s]
        e0, e1, e2 = extent[s, 0], extent[s, 1], extent[s, 2]
        o0, o1, o2 = _in_axes(-center[s, 0], -center[s, 1], -center[s, 2], a)  # the eye
        for row in range(v0, v1):
            for col in range(u0, u1):
                local = row * width + col
                pix = base + local
                if skip[s] and labels[pix] == hand:
                    continue
                d0, d1, d2 = _in_axes(rays[local, 0], rays[local, 1], rays[local, 2], a)
                if box:
                    t = _box_distance(o0, o1, o2, d0, d1, d2, e0, e1, e2)
                else:
                    t = _ellipsoid_distance(o0 / e0, o1 / e1, o2 / e2, d0 / e0, d1 / e1, d2 / e2)
                if t < depth[pix]:
                    depth[pix] = t
                    owner[pix] = s


@_jit
def _ellipsoid_distance(o0, o1, o2, d0, d1, d2):
    """The ray `o + t d` / the unit sphere, inf on a miss (`render._hit_ellipsoid`)."""
    qa = _dot(d0, d1, d2, d0, d1, d2)
    qb = _dot(d0, d1, d2, o0, o1, o2)
    qc = _dot(o0, o1, o2, o0, o1, o2) - 1.0
    h = qb * qb - qa * qc
    t = (-qb - np.sqrt(h)) / qa
    return t if h >= 0 and t > 0 else np.inf


@_jit
def _nan_min(x, y):
    """`np.minimum`: NaN if either is."""
    return x if x != x or x < y else y


@_jit
def _nan_max(x, y):
    """`np.maximum`: NaN if either is."""
    return x if x != x or x > y else y


@_jit
def _slab(o, d, e):
    """One slab's entry and exit along the ray (`render._hit_box`'s `tmin`, `tmax`)."""
    inv = 1.0 / d
    t1 = (-e - o) * inv
    t2 = (e - o) * inv
    return _nan_min(t1, t2), _nan_max(t1, t2)


@_jit
def _box_distance(o0, o1, o2, d0, d1, d2, e0, e1, e2):
    """The ray `o + t d` / the box of half extents `e` about 0, inf on a
    miss (`render._hit_box`)."""
    n0, f0 = _slab(o0, d0, e0)
    n1, f1 = _slab(o1, d1, e1)
    n2, f2 = _slab(o2, d2, e2)
    t_near = _nan_max(_nan_max(n0, n1), n2)
    t_far = _nan_min(_nan_min(f0, f1), f2)
    return t_near if t_near <= t_far and t_near > 0 else np.inf


@_jit
def _shade(image, labels, pix, n0, n1, n2, rgb, label, light, ambient, diffuse):
    """Paints pixel `pix` with unit normal `n` lit by `light` (`render._shading`)."""
    lit = ambient + diffuse * min(max(_dot(n0, n1, n2, light[0], light[1], light[2]), 0.0), 1.0)
    for c in range(3):
        image[pix, c] = lit * rgb[c]
    labels[pix] = label


@_jit
def _unit(n0, n1, n2):
    """`n / max(|n|, 1e-12)`, `|n|` summed as `np.linalg.norm`'s: `(n0^2 + n1^2) + n2^2`."""
    norm = max(np.sqrt(n0 * n0 + n1 * n1 + n2 * n2), 1e-12)
    return n0 / norm, n1 / norm, n2 / norm


@_jit
def capsule_paint(rays, width, height, owner, depth, a, ba, baba, rgb, label, light, ambient,
                  diffuse, image, labels):  # fmt: skip
    """Shades every pixel `capsule_hits` gave a capsule (`owner` >= 0) at
    its distance `depth` (`render._capsule_normals`, `render._shading`):
    `image` `(n H W, 3)` and `labels` `(n H W,)` are written."""
    size = width * height
    for pix in range(len(owner)):
        c = owner[pix]
        if c < 0:
            continue
        local = pix % size
        t = depth[pix]
        p0, p1, p2 = t * rays[local, 0], t * rays[local, 1], t * rays[local, 2]
        a0, a1, a2 = a[c, 0], a[c, 1], a[c, 2]
        b0, b1, b2 = ba[c, 0], ba[c, 1], ba[c, 2]
        w = min(max(_dot(p0 - a0, p1 - a1, p2 - a2, b0, b1, b2) / baba[c], 0.0), 1.0)
        n0, n1, n2 = _unit(p0 - (a0 + w * b0), p1 - (a1 + w * b1), p2 - (a2 + w * b2))
        _shade(image, labels, pix, n0, n1, n2, rgb[c], label[c], light, ambient, diffuse)


@_jit
def solid_paint(rays, width, height, owner, nearest, center, axes, extent, box, rgb, label, light,
                ambient, diffuse, depth, image, labels):  # fmt: skip
    """Paints every pixel whose nearest solid (`solid_hits`' `owner`,
    `nearest`) is strictly nearer than `depth`: its distance into `depth`,
    its shade (`render._hit_ellipsoid`'s or `render._hit_box`'s normal) into
    `image` and its label into `labels`."""
    size = width * height
    for pix in range(len(owner)):
        s = owner[pix]
        if s < 0 or not nearest[pix] < depth[pix]:
            continue
        local = pix % size
        t = nearest[pix]
        depth[pix] = t
        a = axes[s]
        e0, e1, e2 = extent[s, 0], extent[s, 1], extent[s, 2]
        o0, o1, o2 = _in_axes(-center[s, 0], -center[s, 1], -center[s, 2], a)
        d0, d1, d2 = _in_axes(rays[local, 0], rays[local, 1], rays[local, 2], a)
        if box:
            n0, n1, n2 = _from_axes(a, *_box_face(o0, o1, o2, d0, d1, d2, e0, e1, e2))
        else:
            # The hit in the unit sphere's space, over the radii, back to the camera's axes.
            m0 = (o0 / e0 + t * (d0 / e0)) / e0
            m1 = (o1 / e1 + t * (d1 / e1)) / e1
            m2 = (o2 / e2 + t * (d2 / e2)) / e2
            n0, n1, n2 = _unit(*_from_axes(a, m0, m1, m2))
        _shade(image, labels, pix, n0, n1, n2, rgb[s], label[s], light, ambient, diffuse)


@_jit
def _box_face(o0, o1, o2, d0, d1, d2, e0, e1, e2):
    """The box's outward normal where the ray enters it, in its own axes:
    the axis of the latest entry (the first on a tie, as `np.argmax`),
    against the ray (`render._hit_box`'s `normal`)."""
    n = (_slab(o0, d0, e0)[0], _slab(o1, d1, e1)[0], _slab(o2, d2, e2)[0])
    d = (d0, d1, d2)
    face = 0
    for k in (1, 2):
        if n[face] != n[face]:
            break
        if n[k] > n[face] or n[k] != n[k]:
            face = k
    sign = -np.sign(d[face])
    return (sign if face == 0 else 0.0, sign if face == 1 else 0.0, sign if face == 2 else 0.0)
