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
        return (np.asarray(points) - self.position) @ self.rotation.T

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


def _capsule_terms(a, b, r):
    """What a ray / capsule intersection shares across rays: `(ba, oa, baba,
    baoa, qc)` for the capsule `a`-`b` of radius `r`, origin at the eye."""
    ba = b - a
    oa = -a
    baba = ba @ ba
    baoa = oa @ ba
    oaoa = oa @ oa
    return ba, oa, baba, baoa, baba * oaoa - baoa * baoa - r * r * baba


def _hit_capsules(rd, bard, rdoa, oa, minus_b, baba, baoa, qc, rr):
    """Rays (origin 0) / capsules, each ray against its own capsule: `rd`
    `(n, 3)`, the ray's `rd @ (b - a)` and `rd @ -a` `(n,)`, and its capsule's
    terms (`_capsule_terms`; `oa`, `minus_b` `(n, 3)`, the rest `(n,)`, `rr`
    the squared radius) -> distances `(n,)`, inf on a miss. Elementwise, so
    gathering rays from many capsules changes no rounding."""
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    h = qb * qb - qa * qc
    t = np.full(len(rd), np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_body = (-qb - np.sqrt(h)) / qa
        y = baoa + t_body * bard
        body = (h >= 0) & (y > 0) & (y < baba) & (t_body > 0)
        t = np.where(body, t_body, t)
        # End caps: spheres at a (y <= 0) or b.
        oc = np.where((y <= 0)[:, None], oa, minus_b)
        cb = np.einsum("...i,...i->...", rd, oc)
        cc = np.einsum("...i,...i->...", oc, oc) - rr
        hc = cb * cb - cc
        t_cap = -cb - np.sqrt(hc)
        cap = ~body & (hc > 0) & (t_cap > 0)
        t = np.where(cap, t_cap, t)
    return t


def _capsule_normals(rd, t, a, ba, baba):
    """Unit normals where rays `rd` `(n, 3)` hit their capsules at distances
    `t`; `a`, `ba` `(n, 3)` and `baba` `(n,)` are each ray's capsule's."""
    p = t[:, None] * rd
    w = np.clip(np.einsum("...i,...i->...", p - a, ba) / baba, 0.0, 1.0)
    n = p - (a + w[:, None] * ba)
    return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)


def _square(camera: Camera, center_cam: np.ndarray, radius: float):
    """The projected bounding square `(v0, v1, u0, u1)` of a sphere (camera
    frame), clipped to the image; None if empty or reaching behind the eye.
    It is not quite conservative off the optical axis (the projection of a
    sphere there is a little wider than `focal * radius / (z - radius)`);
    what it clips is part of the world as it is rendered."""
    h, w = camera.height, camera.width
    cz = center_cam[2]
    if cz - radius <= 1e-3:
        return None
    u = camera.focal * center_cam[0] / cz + w / 2.0
    v = camera.focal * center_cam[1] / cz + h / 2.0
    rp = camera.focal * radius / (cz - radius) + 1.0
    u0, u1 = max(int(u - rp), 0), min(int(u + rp) + 1, w)
    v0, v1 = max(int(v - rp), 0), min(int(v + rp) + 1, h)
    if u0 >= u1 or v0 >= v1:
        return None
    return v0, v1, u0, u1


def _runs(lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Runs of `lengths` laid end to end: for each element, its run and its
    place in the run (`[2, 0, 3]` -> `[0, 0, 2, 2, 2]`, `[0, 1, 0, 1, 2]`)."""
    run = np.repeat(np.arange(len(lengths)), lengths)
    return run, np.arange(len(run)) - np.repeat(np.cumsum(lengths) - lengths, lengths)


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
    f, c0 = camera.focal, np.array([camera.width / 2.0, camera.height / 2.0])
    pa, pb = f * a[:, :2] / a[:, 2:] + c0, f * b[:, :2] / b[:, 2:] + c0
    reach = (
        np.maximum.reduce(
            [f * r * np.linalg.norm(e, axis=-1) / (e[:, 2] * (e[:, 2] - r)) for e in (a, b)]
        )
        + 1.0
    )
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
    """Ray / ellipsoid intersection, as `_hit_capsule`: distance and normals."""
    # In the ellipsoid's unit-sphere space the ray is o' + t d'.
    o = (-center) @ axes / radii
    d = rd @ axes / radii
    qa = np.einsum("...i,...i->...", d, d)
    qb = d @ o
    qc = o @ o - 1.0
    h = qb * qb - qa * qc
    with np.errstate(invalid="ignore"):
        t = (-qb - np.sqrt(h)) / qa
    t = np.where((h >= 0) & (t > 0), t, np.inf)

    def normal(sel):
        local = o + t[sel][:, None] * d[sel]
        n = (local / radii) @ axes.T
        return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)

    return t, normal


def _hit_box(rd, center, axes, half):
    """Ray / box intersection, as `_hit_capsule`: distance and normals."""
    o = (-center) @ axes
    d = rd @ axes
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
        return n @ axes.T

    return t, normal


def _nearest_capsules(camera: Camera, capsules: list):
    """The capsules' nearest hit per pixel, the earlier capsule on a tie (as
    painting them in order with a strict depth test leaves it).

    **Arguments:** `capsules`, the scene's `(a, b, r, rgb, label)` in world
    coordinates.

    **Returns:** `(pixels, t, normals, rgb, labels)` of the pixels hit: flat
    indices `(n,)`, distances `(n,)`, unit normals `(n, 3)` (camera frame),
    colours `(n, 3)` and labels `(n,)`.
    """
    kept = []
    for a, b, r, rgb, label in capsules:
        ac, bc = camera.to_camera(a), camera.to_camera(b)
        square = _square(camera, 0.5 * (ac + bc), 0.5 * np.linalg.norm(bc - ac) + r)
        if square is not None:
            kept.append((ac, bc, r, square, rgb, label))
    if not kept:
        return (np.zeros(0, int), np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3)), 0)
    a, b, r, squares, rgb, label = (np.array(x) for x in zip(*kept, strict=True))
    terms = [_capsule_terms(*c[:3]) for c in kept]
    ba, oa = (np.array([x[i] for x in terms]) for i in (0, 1))
    baba, baoa, qc = (np.array([x[i] for x in terms]) for i in (2, 3, 4))
    rows, cols, which = _stadium_pixels(camera, a, b, r, squares)
    pix = rows * camera.width + cols
    rd = camera.rays().reshape(-1, 3)[pix]
    # The ray products as each capsule's whole square computes them (a
    # matrix product's rounding depends on the shape it is given), so that
    # every distance is the one the capsule alone would give.
    bard, rdoa = np.empty(len(pix)), np.empty(len(pix))
    ends = np.cumsum(np.bincount(which, minlength=len(kept)))
    for k, (v0, v1, u0, u1) in enumerate(squares):
        at = slice(ends[k - 1] if k else 0, ends[k])
        local = (rows[at] - v0) * (u1 - u0) + cols[at] - u0
        square_rays = camera.rays()[v0:v1, u0:u1]
        bard[at] = (square_rays @ ba[k]).reshape(-1)[local]
        rdoa[at] = (square_rays @ oa[k]).reshape(-1)[local]
    t = _hit_capsules(
        rd, bard, rdoa, oa[which], -b[which], baba[which], baoa[which], qc[which], (r * r)[which]
    )
    depth = np.full(camera.width * camera.height, np.inf)
    np.minimum.at(depth, pix, t)
    nearest = np.isfinite(t) & (t == depth[pix])
    owner = np.full(len(depth), len(kept))
    np.minimum.at(owner, pix[nearest], which[nearest])
    win = nearest & (which == owner[pix])
    k = which[win]
    normals = _capsule_normals(rd[win], t[win], a[k], ba[k], baba[k])
    return pix[win], t[win], normals, rgb[k].astype(float), label[k]


@dataclass(frozen=True)
class Lighting:
    """A directional light (camera frame, pointing from the surface to the light)."""

    direction: np.ndarray = field(default_factory=lambda: np.array([-0.3, -0.6, -0.75]))
    ambient: float = 0.5
    diffuse: float = 0.5


def render(
    scene: Scene,
    camera: Camera,
    background: np.ndarray,
    lighting: Lighting = Lighting(),
    object_occludes: bool = True,
) -> tuple[np.ndarray, np.ndarray]:
    """Renders `scene` over `background`.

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
    light = lighting.direction / np.linalg.norm(lighting.direction)
    rot = camera.rotation

    def paint(pix, t, normals, rgb, label):
        shade = lighting.ambient + lighting.diffuse * np.clip(normals @ light, 0.0, 1.0)
        depth.reshape(-1)[pix] = t
        image.reshape(-1, 3)[pix] = shade[:, None] * np.asarray(rgb)
        labels.reshape(-1)[pix] = label

    if scene.capsules:
        paint(*_nearest_capsules(camera, scene.capsules))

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
        cc, ac = camera.to_camera(center), rot @ axes
        splat(cc, radii.max(), rgb, label, _hit_ellipsoid, cc, ac, radii)
    for center, r, rgb, label in scene.spheres:
        cc = camera.to_camera(center)
        splat(cc, r, rgb, label, _hit_ellipsoid, cc, np.eye(3), np.full(3, r))
    for center, axes, half, rgb, label in scene.boxes:
        cc, ac = camera.to_camera(center), rot @ axes
        splat(cc, np.linalg.norm(half), rgb, label, _hit_box, cc, ac, half)
    return image, labels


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
