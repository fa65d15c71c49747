"""Pinhole cameras and a small ray-casting renderer for hands and objects.

Every primitive (capsule, ellipsoid, sphere, box) is intersected exactly with
the camera rays inside its projected bounding square, so occlusion between
fingers, palm, forearm and object is resolved per pixel by depth, and the
renderer knows which visible pixels are hand: that mask is the ground truth
against which skin segmentation is scored.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import lru_cache

import numpy as np

from mirror_neurons.data import raycast

HAND, SLEEVE, OBJECT = 1, 2, 3


@dataclass(frozen=True)
class Camera:
    """A pinhole camera.

    **Arguments:**

    - `position`: `(3,)` world position, metres.
    - `rotation`: `(3, 3)` world-to-camera rotation; camera x right, y down, z forward.
    - `focal`: focal length in pixels; `width`, `height`: image size.
    """

    position: np.ndarray
    rotation: np.ndarray
    focal: float
    width: int
    height: int

    def to_camera(self, points: np.ndarray) -> np.ndarray:
        """World points `(..., 3)` -> camera coordinates `(..., 3)`."""
        return _from_axes(np.asarray(points) - self.position, self.rotation)

    def project(self, points: np.ndarray) -> np.ndarray:
        """World points `(..., 3)` -> pixel coordinates `(..., 2)`."""
        c = self.to_camera(points)
        uv = self.focal * c[..., :2] / c[..., 2:3]
        return uv + np.array([self.width / 2.0, self.height / 2.0])

    def rays(self) -> np.ndarray:
        """Unit ray directions through every pixel centre, camera frame,
        `(H, W, 3)`, read-only (shared by every frame of the same optics)."""
        return _rays(self.width, self.height, float(self.focal))


@lru_cache(maxsize=16)
def _rays(width: int, height: int, focal: float) -> np.ndarray:
    u = (np.arange(width) + 0.5 - width / 2.0) / focal
    v = (np.arange(height) + 0.5 - height / 2.0) / focal
    d = np.stack(np.broadcast_arrays(u[None, :], v[:, None], np.ones((1, 1))), axis=-1)
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    d.flags.writeable = False
    return d


def look_at(
    target: np.ndarray,
    azimuth_deg: float,
    elevation_deg: float,
    distance: float,
    focal: float,
    size: int,
    offset_right: float = 0.0,
) -> Camera:
    """A camera on a sphere around `target`, looking at it; `offset_right`
    shifts it sideways (one eye of a parallel binocular rig)."""
    az, el = np.deg2rad(azimuth_deg), np.deg2rad(elevation_deg)
    eye = np.asarray(target) + distance * np.array(
        [np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)]
    )
    forward = (np.asarray(target) - eye) / distance
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    rotation = np.stack([right, down, forward])
    return Camera(eye + offset_right * right, rotation, focal, size, size)


@dataclass
class Scene:
    """Primitives in world coordinates, each with an RGB colour and a label."""

    capsules: list = field(default_factory=list)  # (a, b, r, rgb, label)
    ellipsoids: list = field(default_factory=list)  # (center, axes(3x3 cols), radii, rgb, label)
    spheres: list = field(default_factory=list)  # (center, r, rgb, label)
    boxes: list = field(default_factory=list)  # (center, axes(3x3 cols), half, rgb, label)


def _dots(x, y):
    """Dot products over the last axis of 3-vectors, broadcast, written out
    so that each one's rounding is its own whatever the shape of the batch
    (a matrix product's depends on the shape it is given)."""
    return x[..., 0] * y[..., 0] + x[..., 1] * y[..., 1] + x[..., 2] * y[..., 2]


def _from_axes(v, axes):
    """`axes @ v` for 3-vectors `v` `(..., 3)` and matrices `axes` `(..., 3, 3)`,
    row by row as `_dots`."""
    return np.stack([_dots(axes[..., k, :], v) for k in range(3)], axis=-1)


def _in_axes(v, axes):
    """`v @ axes`: the coordinates of `v` along the columns of `axes`, as `_from_axes`."""
    return np.stack([_dots(v, axes[..., :, k]) for k in range(3)], axis=-1)


def _rotated(rotation, axes):
    """`rotation @ axes` for `(3, 3)` `rotation` and `(..., 3, 3)` `axes`, as `_from_axes`."""
    return np.stack([_from_axes(axes[..., :, k], rotation) for k in range(3)], axis=-1)


def _capsule_terms(a, b, r):
    """What a ray / capsule intersection shares across rays, for capsules
    `a`-`b` `(..., 3)` of radius `r`, origin at the eye: `(ba, oa, baba,
    baoa, qc, end_a, end_b)`, with `end_a`, `end_b` the end balls' `|c|^2 - r^2`."""
    ba = b - a
    oa = -a
    baba = _dots(ba, ba)
    baoa = _dots(oa, ba)
    oaoa = _dots(oa, oa)
    rr = r * r
    return ba, oa, baba, baoa, baba * oaoa - baoa * baoa - rr * baba, oaoa - rr, _dots(b, b) - rr


def _hit_capsules(bard, rdoa, baba, baoa, qc, end_a, end_b):
    """Rays (origin 0, unit directions `rd`) / capsules, each ray against its
    own capsule: the ray's `rd @ (b - a)` and `rd @ -a` `(n,)`, and its
    capsule's terms (`_capsule_terms`, `(n,)` each) -> distances `(n,)`,
    inf on a miss. Elementwise, so gathering rays from many capsules changes
    no rounding."""
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    h = qb * qb - qa * qc
    with np.errstate(invalid="ignore", divide="ignore"):
        t_body = (-qb - np.sqrt(h)) / qa
        y = baoa + t_body * bard
        body = (h >= 0) & (y > 0) & (y < baba) & (t_body > 0)
        # End caps: the ball at a (y <= 0) or at b, where rd @ -b = rdoa - bard.
        at_a = y <= 0
        cb = np.where(at_a, rdoa, rdoa - bard)
        hc = cb * cb - np.where(at_a, end_a, end_b)
        t_cap = -cb - np.sqrt(hc)
        cap = ~body & (hc > 0) & (t_cap > 0)
    return np.where(body, t_body, np.where(cap, t_cap, np.inf))


def _capsule_normals(rd, t, a, ba, baba):
    """Unit normals where rays `rd` `(n, 3)` hit their capsules at distances
    `t`; `a`, `ba` `(n, 3)` and `baba` `(n,)` are each ray's capsule's."""
    p = t[:, None] * rd
    w = np.clip(_dots(p - a, ba) / baba, 0.0, 1.0)
    n = p - (a + w[:, None] * ba)
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


def _squares(camera: Camera, centers: np.ndarray, radii: np.ndarray):
    """The projected bounding squares `(n, 4)` `(v0, v1, u0, u1)` of spheres
    (centres `(n, 3)` in the camera frame, radii `(n,)`), clipped to the
    image, and which of them are kept `(n,)`: not empty, not reaching behind
    the eye. A square is not quite conservative off the optical axis (the
    projection of a sphere there is a little wider than `focal * radius /
    (z - radius)`); what it clips is part of the world as it is rendered."""
    h, w, f = camera.height, camera.width, camera.focal
    cz = centers[:, 2]
    kept = cz - radii > 1e-3
    cz = np.where(kept, cz, 1.0)
    u = f * centers[:, 0] / cz + w / 2.0
    v = f * centers[:, 1] / cz + h / 2.0
    rp = f * radii / np.where(kept, cz - radii, 1.0) + 1.0
    u0, u1 = np.maximum(np.trunc(u - rp), 0), np.minimum(np.trunc(u + rp) + 1, w)
    v0, v1 = np.maximum(np.trunc(v - rp), 0), np.minimum(np.trunc(v + rp) + 1, h)
    kept &= (u0 < u1) & (v0 < v1)
    return np.stack([v0, v1, u0, u1], axis=-1).astype(int), kept


#: The corners of a box about its centre, in units of its half extents.
_CORNERS = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)


def _within_corners(camera: Camera, squares, kept, center, axes, extent):
    """`squares` and `kept` (`_squares`'s) cut to the pixels whose centres
    lie within a pixel of the projections of the corners of each solid's
    box (centres `(n, 3)`, axes `(n, 3, 3)` and half extents `(n, 3)` in
    the camera frame) where all eight are in front of the eye. A solid lies
    in its box and the image of a box in front of the eye in the hull of
    its corners' images, so the cut drops only pixels that cannot see it."""
    corners = center[:, None, :] + np.einsum("nij,knj->nki", axes, _CORNERS[:, None] * extent[None])
    z = corners[..., 2]
    front = (z > 1e-3).all(axis=-1)
    z = np.where(front[:, None], z, 1.0)
    u = camera.focal * corners[..., 0] / z + camera.width / 2.0
    v = camera.focal * corners[..., 1] / z + camera.height / 2.0
    cut = np.stack([np.floor(v.min(-1)) - 1, np.floor(v.max(-1)) + 2,
                    np.floor(u.min(-1)) - 1, np.floor(u.max(-1)) + 2], axis=-1)  # fmt: skip
    cut = np.where(front[:, None], cut, squares).astype(int)
    v0, u0 = np.maximum(squares[:, 0], cut[:, 0]), np.maximum(squares[:, 2], cut[:, 2])
    v1, u1 = np.minimum(squares[:, 1], cut[:, 1]), np.minimum(squares[:, 3], cut[:, 3])
    return np.stack([v0, v1, u0, u1], axis=-1), kept & (v0 < v1) & (u0 < u1)


def _square(camera: Camera, center_cam: np.ndarray, radius: float):
    """One sphere's `_squares`: `(v0, v1, u0, u1)`, or None."""
    square, kept = _squares(camera, np.asarray(center_cam)[None], np.array([radius]))
    return tuple(int(x) for x in square[0]) if kept[0] else None


def _runs(lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Runs of `lengths` laid end to end: for each element, its run and its
    place in the run (`[2, 0, 3]` -> `[0, 0, 2, 2, 2]`, `[0, 1, 0, 1, 2]`)."""
    run = np.repeat(np.arange(len(lengths)), lengths)
    return run, np.arange(len(run)) - np.repeat(np.cumsum(lengths) - lengths, lengths)


def _stadium(camera: Camera, a, b, r):
    """The images `pa`, `pb` `(k, 2)` of capsules' ends `a`, `b` `(k, 3)`
    (camera frame) of radii `r` `(k,)`, and the reach `(k,)` about the
    segment between them within which their images lie (`_stadium_pixels`)."""
    f, c0 = camera.focal, np.array([camera.width / 2.0, camera.height / 2.0])
    pa, pb = f * a[:, :2] / a[:, 2:] + c0, f * b[:, :2] / b[:, 2:] + c0
    reach = (
        np.maximum.reduce(
            [f * r * np.linalg.norm(e, axis=-1) / (e[:, 2] * (e[:, 2] - r)) for e in (a, b)]
        )
        + 1.0
    )
    return pa, pb, reach


def _stadium_pixels(camera: Camera, a, b, r, squares):
    """The pixels of each capsule's square whose centres may see the capsule.

    A capsule is the convex hull of its end balls, so its image lies in the
    hull of theirs; a ball of radius r at c projects within
    `focal * r * |c| / (c_z (c_z - r))` of its centre's image. So the
    capsule's image lies within that reach (plus a pixel) of the segment
    between its ends' images: a row's pixels are those within the reach,
    in x, of the part of the segment within the reach in y.

    **Arguments:** `a`, `b` `(k, 3)` ends (camera frame), `r` `(k,)`, and
    `squares` `(k, 4)` (`_square`'s).

    **Returns:** `(rows, cols, capsule)`, each `(n,)`, row by row within a
    capsule and capsule by capsule.
    """
    pa, pb, reach = _stadium(camera, a, b, r)
    v0, v1, u0, u1 = squares.T
    cap, k = _runs(v1 - v0)
    row = v0[cap] + k
    y = row + 0.5
    ay, dy, ax, dx, rc = pa[cap, 1], (pb - pa)[cap, 1], pa[cap, 0], (pb - pa)[cap, 0], reach[cap]
    with np.errstate(divide="ignore", invalid="ignore"):
        s0, s1 = (y - rc - ay) / dy, (y + rc - ay) / dy
    flat = dy == 0.0  # a level segment: all of it or none
    near = np.abs(y - ay) <= rc
    lo = np.where(flat, np.where(near, 0.0, 2.0), np.minimum(s0, s1))
    hi = np.where(flat, np.where(near, 1.0, -1.0), np.maximum(s0, s1))
    lo, hi = np.maximum(lo, 0.0), np.minimum(hi, 1.0)
    xa, xb = ax + lo * dx, ax + hi * dx
    first = np.maximum(np.ceil(np.minimum(xa, xb) - rc - 0.5), u0[cap]).astype(int)
    last = np.minimum(np.floor(np.maximum(xa, xb) + rc - 0.5), u1[cap] - 1).astype(int)
    run, k = _runs(np.where(lo <= hi, np.maximum(last - first + 1, 0), 0))
    return row[run], first[run] + k, cap[run]


def _hit_ellipsoid(rd, center, axes, radii):
    """Rays (origin 0) `rd` `(..., 3)` / ellipsoids (camera frame), each ray
    against its own or all against one: centres `(..., 3)`, axes `(..., 3,
    3)` (columns) and radii `(..., 3)`, broadcast -> distances `(...)`, inf
    on a miss, and `normal(sel)`, the unit normals where the mask `sel` hits."""
    # In the ellipsoid's unit-sphere space the ray is o' + t d'.
    o = _in_axes(-center, axes) / radii
    d = _in_axes(rd, axes) / radii
    qa = _dots(d, d)
    qb = _dots(d, o)
    qc = _dots(o, o) - 1.0
    h = qb * qb - qa * qc
    with np.errstate(invalid="ignore"):
        t = (-qb - np.sqrt(h)) / qa
    t = np.where((h >= 0) & (t > 0), t, np.inf)

    def normal(sel):
        shape = d.shape
        local = np.broadcast_to(o, shape)[sel] + t[sel][:, None] * d[sel]
        n = _from_axes(local / np.broadcast_to(radii, shape)[sel], _rows(axes, shape, sel))
        return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)

    return t, normal


def _hit_box(rd, center, axes, half):
    """Ray / box intersection, as `_hit_ellipsoid` (`half`: half extents)."""
    o = _in_axes(-center, axes)
    d = _in_axes(rd, axes)
    with np.errstate(divide="ignore", invalid="ignore"):
        inv = 1.0 / d
        t1 = (-half - o) * inv
        t2 = (half - o) * inv
    tmin = np.minimum(t1, t2)
    tmax = np.maximum(t1, t2)
    t_near = tmin.max(axis=-1)
    t_far = tmax.min(axis=-1)
    hit = (t_near <= t_far) & (t_near > 0)
    t = np.where(hit, t_near, np.inf)

    def normal(sel):
        face = np.argmax(tmin[sel], axis=-1)
        sign = -np.sign(np.take_along_axis(d[sel], face[:, None], axis=-1))
        n = np.zeros((len(face), 3))
        np.put_along_axis(n, face[:, None], sign, axis=-1)
        return _from_axes(n, _rows(axes, d.shape, sel))

    return t, normal


def _rows(axes, shape, sel):
    """The `(3, 3)` matrices `axes` of the rays `sel` of a batch of `shape + (3,)`."""
    return np.broadcast_to(axes, shape[:-1] + (3, 3))[sel]


def _nearest(pix, t, order, size):
    """Which of the hits `(pix, t, order)` `(n,)` each pixel shows: the
    nearest, the least `order` on a tie (as painting them in that order with
    a strict depth test leaves it), on an image of `size` pixels."""
    depth = np.full(size, np.inf)
    np.minimum.at(depth, pix, t)
    nearest = np.isfinite(t) & (t == depth[pix])
    owner = np.full(size, np.iinfo(np.int64).max)
    np.minimum.at(owner, pix[nearest], order[nearest])
    return nearest & (order == owner[pix])


def _capsules_in_view(camera: Camera, a, b, r):
    """The capsules `a`-`b` `(k, 3)` (world) of radii `r` whose bounding
    squares are kept (`_squares`) -> `(kept, a, b, r, squares)`: their
    indices, ends (camera frame), radii and squares."""
    ac, bc = camera.to_camera(a), camera.to_camera(b)
    squares, kept = _squares(camera, 0.5 * (ac + bc), 0.5 * np.linalg.norm(bc - ac, axis=-1) + r)
    kept = np.flatnonzero(kept)
    return kept, ac[kept], bc[kept], r[kept], squares[kept]


def _nearest_capsules(camera: Camera, a, b, r, frame, n_frames: int):
    """The capsules' nearest hit per pixel of `n_frames` frames, the earlier
    capsule on a tie.

    **Arguments:** `a`, `b` `(k, 3)` ends (world), `r` `(k,)` radii and
    `frame` `(k,)` the frame each capsule is in.

    **Returns:** `(pixels, t, normals, capsule)` of the pixels hit: flat
    indices into the frames laid end to end `(n,)`, distances `(n,)`, unit
    normals `(n, 3)` (camera frame) and the capsule shown `(n,)`.
    """
    kept, a, b, r, squares = _capsules_in_view(camera, a, b, r)
    ba, oa, baba, baoa, qc, end_a, end_b = _capsule_terms(a, b, r)
    rows, cols, which = _stadium_pixels(camera, a, b, r, squares)
    per = np.bincount(which, minlength=len(kept))
    local = rows * camera.width + cols
    pix = np.repeat(frame[kept], per) * (camera.width * camera.height) + local
    rd = camera.rays().reshape(-1, 3)[local]

    def each(x):  # the capsule's x for each of its pixels (`which` runs capsule by capsule)
        return np.repeat(x, per, axis=0)

    t = _hit_capsules(
        _dots(rd, each(ba)), _dots(rd, each(oa)), *map(each, (baba, baoa, qc, end_a, end_b))
    )
    win = _nearest(pix, t, which, n_frames * camera.width * camera.height)
    k = which[win]
    normals = _capsule_normals(rd[win], t[win], a[k], ba[k], baba[k])
    return pix[win], t[win], normals, kept[k]


@dataclass(frozen=True)
class Lighting:
    """A directional light (camera frame, pointing from the surface to the light)."""

    direction: np.ndarray = field(default_factory=lambda: np.array([-0.3, -0.6, -0.75]))
    ambient: float = 0.5
    diffuse: float = 0.5


def _columns(rows: list) -> list[np.ndarray]:
    """Primitives' tuples -> one array per field."""
    return [np.array(field) for field in zip(*rows, strict=True)]


def _shading(lighting: Lighting):
    light = lighting.direction / np.linalg.norm(lighting.direction)

    def shade(normals, rgb):
        return (lighting.ambient + lighting.diffuse * np.clip(_dots(normals, light), 0.0, 1.0))[
            :, None
        ] * np.asarray(rgb, dtype=float)

    return shade


def render(
    scene: Scene,
    camera: Camera,
    background: np.ndarray,
    lighting: Lighting = Lighting(),
    object_occludes: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Renders `scene` over `background`, one primitive after another (the
    reference `render_frames` is held to).

    Primitives are painted in order (capsules, ellipsoids, spheres, boxes),
    each over the rays of its projected bounding square and with a strict
    depth test. The capsules, most of a hand, are intersected all at once
    and only on the rays near their image (`_stadium_pixels`); the others
    (a few per frame) on their whole square.

    **Arguments:**

    - `scene`: primitives in world coordinates.
    - `camera`: the camera.
    - `background`: `(H, W, 3)` float RGB in [0, 255].
    - `object_occludes`: False draws `OBJECT` primitives behind the hand
      (never over a `HAND` pixel), a diagnostic of what occlusion costs.

    **Returns:** `(image, labels)`: `(H, W, 3)` float RGB and `(H, W)` uint8 labels
    of the visible surface (0 background, `HAND`, `SLEEVE`, `OBJECT`).
    """
    h, w = camera.height, camera.width
    rays = camera.rays()
    depth = np.full((h, w), np.inf)
    image = background.copy()
    labels = np.zeros((h, w), np.uint8)
    shade = _shading(lighting)
    rot = camera.rotation

    def paint(pix, t, normals, rgb, label):
        depth.reshape(-1)[pix] = t
        image.reshape(-1, 3)[pix] = shade(normals, rgb)
        labels.reshape(-1)[pix] = label

    if scene.capsules:
        a, b, r, rgb, label = _columns(scene.capsules)
        pix, t, normals, k = _nearest_capsules(camera, a, b, r, np.zeros(len(r), int), 1)
        paint(pix, t, normals, rgb[k], label[k])

    def splat(center_cam, radius, rgb, label, hit_fn, *args):
        square = _square(camera, center_cam, radius)
        if square is None:
            return
        v0, v1, u0, u1 = square
        t, n = hit_fn(rays[v0:v1, u0:u1], *args)
        win = t < depth[v0:v1, u0:u1]
        if label == OBJECT and not object_occludes:
            win &= labels[v0:v1, u0:u1] != HAND
        if win.any():
            pix = np.arange(v0, v1)[:, None] * w + np.arange(u0, u1)
            paint(pix[win], t[win], n(win), rgb, label)

    for center, axes, radii, rgb, label in scene.ellipsoids:
        cc, ac = camera.to_camera(center), _rotated(rot, axes)
        splat(cc, radii.max(), rgb, label, _hit_ellipsoid, cc, ac, radii)
    for center, r, rgb, label in scene.spheres:
        cc = camera.to_camera(center)
        splat(cc, r, rgb, label, _hit_ellipsoid, cc, np.eye(3), np.full(3, r))
    for center, axes, half, rgb, label in scene.boxes:
        cc, ac = camera.to_camera(center), _rotated(rot, axes)
        splat(cc, np.linalg.norm(half), rgb, label, _hit_box, cc, ac, half)
    return image, labels


def render_frames(
    scenes: list[Scene],
    camera: Camera,
    background: np.ndarray,
    lighting: Lighting = Lighting(),
    object_occludes: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Renders each of `scenes` over `background`, all at once: what `render`
    gives for each of them, to the bit.

    The frames are laid end to end: every capsule of every frame is
    intersected in one batch, then each further kind of primitive
    (ellipsoids, spheres, boxes) in one batch over the rays of its squares,
    each pixel showing the nearest of a kind, the earlier on a tie, where
    it is strictly nearer than what the kinds before left (painting them in
    order). With `object_occludes` False, an `OBJECT` primitive is dropped
    where the kinds before it left `HAND`, which is `render`'s rule when no
    hand primitive shares a kind with the object's (as in the world's scenes).

    **Returns:** `(images, labels)`: `(T, H, W, 3)` float RGB and `(T, H, W)`
    uint8 labels, as `render`'s.
    """
    n, h, w = len(scenes), camera.height, camera.width
    size = n * h * w
    depth = np.full(size, np.inf)
    labels = np.zeros(size, np.uint8)
    image = np.tile(np.asarray(background, dtype=float).reshape(-1, 3), (n, 1))
    light = lighting.direction / np.linalg.norm(lighting.direction)
    lit = (light, float(lighting.ambient), float(lighting.diffuse))
    rays = camera.rays().reshape(-1, 3)
    owner = np.empty(size, np.int64)

    def gathered(kind):
        rows = [(k, *p) for k, scene in enumerate(scenes) for p in getattr(scene, kind)]
        return _columns(rows) if rows else None

    capsules = gathered("capsules")
    if capsules is not None:
        # The first kind: its nearest hits are the depth buffer's.
        frame, a, b, r, rgb, label = capsules
        kept, a, b, r, squares = _capsules_in_view(camera, a, b, r)
        ba, oa, baba, baoa, qc, end_a, end_b = _capsule_terms(a, b, r)
        pa, pb, reach = _stadium(camera, a, b, r)
        owner.fill(-1)
        terms = np.stack([baba, baoa, qc, end_a, end_b], axis=-1)
        raycast.capsule_hits(rays, w, h, frame[kept], squares, pa, pb, reach, ba, oa, terms,
                             depth, owner)  # fmt: skip
        raycast.capsule_paint(rays, w, h, owner, depth, a, ba, baba, rgb[kept].astype(float),
                              label[kept], *lit, image, labels)  # fmt: skip

    nearest = np.empty(size)
    rot = camera.rotation

    def solids(frame, center, axes, extent, bound, rgb, label, box):
        squares, kept = _within_corners(camera, *_squares(camera, center, bound), center, axes,
                                        extent)  # fmt: skip
        kept = np.flatnonzero(kept)
        nearest.fill(np.inf)
        owner.fill(-1)
        center, axes, extent = center[kept], axes[kept], extent[kept]
        label = label[kept]
        hidden = (label == OBJECT) & (not object_occludes)
        raycast.solid_hits(rays, w, h, frame[kept], squares[kept], center, axes, extent, box,
                           hidden, labels, HAND, nearest, owner)  # fmt: skip
        raycast.solid_paint(rays, w, h, owner, nearest, center, axes, extent, box,
                            rgb[kept].astype(float), label, *lit, depth, image, labels)  # fmt: skip

    ellipsoids = gathered("ellipsoids")
    if ellipsoids is not None:
        frame, center, axes, radii, rgb, label = ellipsoids
        solids(frame, camera.to_camera(center), _rotated(rot, axes), radii, radii.max(axis=-1),
               rgb, label, False)  # fmt: skip
    spheres = gathered("spheres")
    if spheres is not None:
        frame, center, r, rgb, label = spheres
        solids(frame, camera.to_camera(center), np.broadcast_to(np.eye(3), (len(r), 3, 3)),
               np.repeat(r[:, None], 3, axis=1), r, rgb, label, False)  # fmt: skip
    boxes = gathered("boxes")
    if boxes is not None:
        frame, center, axes, half, rgb, label = boxes
        solids(frame, camera.to_camera(center), _rotated(rot, axes), half,
               np.linalg.norm(half, axis=-1), rgb, label, True)  # fmt: skip
    return image.reshape(n, h, w, 3), labels.reshape(n, h, w)


def table_background(camera: Camera, table_rgb, wall_rgb, table_radius: float = 0.6) -> np.ndarray:
    """The table top (plane z = 0 within `table_radius`) and a wall behind, `(H, W, 3)`."""
    d_world = camera.rays() @ camera.rotation  # camera -> world directions
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -camera.position[2] / d_world[..., 2]
    hit = camera.position[None, None, :] + t[..., None] * d_world
    on_table = (t > 0) & (np.linalg.norm(hit[..., :2], axis=-1) < table_radius)
    fade = np.clip(1.0 - 0.35 * np.where(on_table, t, 0.0), 0.6, 1.0)
    grad = np.linspace(1.05, 0.85, camera.height)[:, None, None]
    bg = np.where(
        on_table[..., None], fade[..., None] * np.asarray(table_rgb), grad * np.asarray(wall_rgb)
    )
    return bg.astype(float)
