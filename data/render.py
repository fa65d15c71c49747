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


def _hit_capsule(rd, a, b, r):
    """Ray (origin 0) / capsule intersection; returns distance (inf on miss)
    and a function giving the normal at the rays selected by a mask (only
    the rays that win the depth test need one)."""
    ba = b - a
    oa = -a
    baba = ba @ ba
    bard = rd @ ba
    baoa = oa @ ba
    rdoa = rd @ oa
    oaoa = oa @ oa
    qa = baba - bard * bard
    qb = baba * rdoa - baoa * bard
    qc = baba * oaoa - baoa * baoa - r * r * baba
    h = qb * qb - qa * qc
    t = np.full(rd.shape[:-1], np.inf)
    with np.errstate(invalid="ignore", divide="ignore"):
        t_body = (-qb - np.sqrt(h)) / qa
        y = baoa + t_body * bard
        body = (h >= 0) & (y > 0) & (y < baba) & (t_body > 0)
        t = np.where(body, t_body, t)
        # End caps: spheres at a (y <= 0) or b.
        oc = np.where((y <= 0)[..., None], oa, -b)
        cb = np.einsum("...i,...i->...", rd, oc)
        cc = np.einsum("...i,...i->...", oc, oc) - r * r
        hc = cb * cb - cc
        t_cap = -cb - np.sqrt(hc)
        cap = ~body & (hc > 0) & (t_cap > 0)
        t = np.where(cap, t_cap, t)

    def normal(sel):
        p = t[sel][:, None] * rd[sel]  # selected rays hit: t is finite there
        w = np.clip(((p - a) @ ba) / baba, 0.0, 1.0)
        n = p - (a + w[:, None] * ba)
        return n / np.maximum(np.linalg.norm(n, axis=-1, keepdims=True), 1e-12)

    return t, normal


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


@dataclass(frozen=True)
class Lighting:
    """A directional light (camera frame, pointing from the surface to the light)."""

    direction: np.ndarray = field(default_factory=lambda: np.array([-0.3, -0.6, -0.75]))
    ambient: float = 0.5
    diffuse: float = 0.5


def render(
    scene: Scene, camera: Camera, background: np.ndarray, lighting: Lighting = Lighting()
) -> tuple[np.ndarray, np.ndarray]:
    """Renders `scene` over `background`.

    **Arguments:**

    - `scene`: primitives in world coordinates.
    - `camera`: the camera.
    - `background`: `(H, W, 3)` float RGB in [0, 255].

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

    def splat(center_cam, radius, rgb, label, hit_fn, *args):
        cz = center_cam[2]
        if cz - radius <= 1e-3:
            return
        u = camera.focal * center_cam[0] / cz + w / 2.0
        v = camera.focal * center_cam[1] / cz + h / 2.0
        rp = camera.focal * radius / (cz - radius) + 1.0
        u0, u1 = max(int(u - rp), 0), min(int(u + rp) + 1, w)
        v0, v1 = max(int(v - rp), 0), min(int(v + rp) + 1, h)
        if u0 >= u1 or v0 >= v1:
            return
        t, n = hit_fn(rays[v0:v1, u0:u1], *args)
        win = t < depth[v0:v1, u0:u1]
        if not win.any():
            return
        shade = lighting.ambient + lighting.diffuse * np.clip(n(win) @ light, 0.0, 1.0)
        depth[v0:v1, u0:u1][win] = t[win]
        image[v0:v1, u0:u1][win] = shade[:, None] * np.asarray(rgb)[None, :]
        labels[v0:v1, u0:u1][win] = label

    for a, b, r, rgb, label in scene.capsules:
        ac, bc = camera.to_camera(a), camera.to_camera(b)
        mid = 0.5 * (ac + bc)
        splat(mid, 0.5 * np.linalg.norm(bc - ac) + r, rgb, label, _hit_capsule, ac, bc, r)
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
