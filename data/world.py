# Longer than 400 lines: every parameter of the world beside its source, so each is read where it is
# declared.
"""The simulated grasping world: objects, grasps, people, movements, cameras.

(Longer than 400 lines on purpose: every parameter that shapes hands,
reaches and cameras sits beside its source in this one table of the world.)

Ground truth the model must recover lives here: the affordance of each object
(`AFFORDANCES`), the grasp posture each person forms on it, and the joint
angles of every frame. The world is meant to be honest rather than easy: the
hand is seen from every side, the object hides fingers at the moment of
grasping, the two grasps approach from different directions (power from the
side, precision from above), and people differ in hand size, skin tone and
posture habits.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from mirror_neurons.data.hand import (
    CHANNEL_INDEX,
    GLOVE_CHANNELS,
    HandShape,
    clip_to_range,
    pose_hand,
    rot_x,
    rot_y,
    rot_z,
)
from mirror_neurons.data.render import HAND, OBJECT, SLEEVE, Camera, Lighting, Scene, look_at
from mirror_neurons.data.support.bisection import bisect

GRASPS = ("power", "precision")
OBJECTS = ("small_sphere", "large_sphere", "box")

#: p(grasp | object), the canonical neurons' ground truth, in `GRASPS` order.
AFFORDANCES = {
    "small_sphere": (0.0, 1.0),
    "large_sphere": (1.0, 0.0),
    "box": (0.5, 0.5),
}


@dataclass(frozen=True)
class ObjectSpec:
    """A graspable object resting on the table (z = 0)."""

    name: str
    kind: str  # "sphere" or "box"
    size: tuple  # sphere: (radius,); box: half extents (x, y, z)
    rgb: tuple

    @property
    def center(self) -> np.ndarray:
        return np.array([0.0, 0.0, self.size[0] if self.kind == "sphere" else self.size[2]])

    @property
    def grip_radius(self) -> float:
        """Half the width a hand closes across."""
        return self.size[0] if self.kind == "sphere" else self.size[0]


OBJECT_SPECS = {
    "small_sphere": ObjectSpec("small_sphere", "sphere", (0.021,), (60.0, 150.0, 75.0)),
    "large_sphere": ObjectSpec("large_sphere", "sphere", (0.046,), (55.0, 85.0, 175.0)),
    "box": ObjectSpec("box", "box", (0.029, 0.029, 0.05), (70.0, 120.0, 165.0)),
}


@dataclass(frozen=True)
class Subject:
    """One person: hand shape, skin, posture habits and movement noise.

    **Arguments:**

    - `offsets`: `(23,)` degrees added to every grasp posture (a habit).
    - `tuck`: whether ring and little fingers fold away in a precision grip.
    - `noise_deg`: trial-to-trial scatter of the final posture.
    """

    name: str
    shape: HandShape
    skin_rgb: tuple
    offsets: np.ndarray
    tuck: bool
    noise_deg: float
    side_deg: float  # where around the table the person stands (azimuth)


@dataclass(frozen=True)
class People:
    """The population people (and the learner) are drawn from, each person
    once (`make_subject`); every range is uniform.

    - `scale`: hand size relative to the model hand (`data.hand`). The
      default's +-12 % spans roughly the 5th-95th percentiles of adult hand
      length, men and women pooled (about 16-20.5 cm around 18.5 cm:
      Pheasant & Haslegrave, Bodyspace, 3rd ed., 2006, table 10.1); an
      approximation, not a fit.
    - `finger_radius`: metres (finger breadth about 16-18 mm at the
      proximal joint, ibid.).
    - `tuck`: the chance that a person folds ring and little fingers away in
      a precision grip (assumption: no measurement of the habit's share).
    - `offset_sd`: degrees, a person's habitual offset on every glove channel
      (assumption).
    - `noise_deg`: trial-to-trial scatter of a person's final posture
      (assumption).
    - `side_deg`: where around the table a person stands, as an azimuth:
      the direction people approach the object from (assumption).
    - `finger_scale`: the digits' length relative to the palm
      (`HandShape.finger_scale`); the default, None, gives everyone the
      model hand's proportions. Drawn last, so that a population without it
      draws everything else as before.
    """

    scale: tuple = (0.88, 1.12)
    finger_radius: tuple = (0.0078, 0.0092)
    tuck: float = 0.5
    offset_sd: float = 4.0
    noise_deg: tuple = (2.0, 4.0)
    side_deg: tuple = (255.0, 285.0)
    finger_scale: tuple | None = None


def make_subject(rng: np.random.Generator, name: str, people: People = People()) -> Subject:
    scale = float(rng.uniform(*people.scale))
    shape = HandShape(scale=scale, finger_radius=float(rng.uniform(*people.finger_radius)))
    tones = np.array([[226.0, 178.0, 146.0], [205.0, 150.0, 115.0], [168.0, 112.0, 82.0]])
    w = rng.dirichlet(np.ones(3))
    skin = tuple(float(x) for x in w @ tones)
    offsets = rng.normal(0.0, people.offset_sd, len(GLOVE_CHANNELS))
    tuck = bool(rng.random() < people.tuck)
    noise_deg = float(rng.uniform(*people.noise_deg))
    side_deg = float(rng.uniform(*people.side_deg))
    if people.finger_scale is not None:
        shape = replace(shape, finger_scale=float(rng.uniform(*people.finger_scale)))
    return Subject(
        name=name,
        shape=shape,
        skin_rgb=skin,
        offsets=offsets,
        tuck=tuck,
        noise_deg=noise_deg,
        side_deg=side_deg,
    )


def posture_of(**kw) -> np.ndarray:
    """A glove posture `(23,)` from named angles (degrees; `fingers_mcp`,
    `fingers_pip`, `fingers_dip` set the four fingers' joint at once), 0 elsewhere;
    angles given as arrays of one shape `(...)` make a posture each, `(..., 23)`."""
    out = np.zeros(np.broadcast_shapes(*map(np.shape, kw.values())) + (len(GLOVE_CHANNELS),))
    for k, v in kw.items():
        if k in ("fingers_mcp", "fingers_pip", "fingers_dip"):
            for f in ("index", "middle", "ring", "little"):
                out[..., CHANNEL_INDEX[f"{f}_{k.split('_')[1]}"]] = v
        else:
            out[..., CHANNEL_INDEX[k]] = v
    return out


OPEN = posture_of(
    thumb_cmc=5,
    thumb_mcp=5,
    thumb_ip=5,
    fingers_mcp=12,
    fingers_pip=12,
    fingers_dip=6,
    thumb_abduction=35,
    thumb_rotation=20,
    index_abduction=5,
    ring_abduction=5,
    little_abduction=8,
    palm_arch=3,
)
PRESHAPE = posture_of(
    thumb_cmc=0,
    thumb_mcp=0,
    thumb_ip=0,
    fingers_mcp=2,
    fingers_pip=5,
    fingers_dip=2,
    thumb_abduction=60,
    thumb_rotation=45,
    index_abduction=12,
    ring_abduction=10,
    little_abduction=16,
    palm_arch=5,
)


def grasp_posture(grasp: str, closure, subject: Subject) -> np.ndarray:
    """The final posture of `grasp` at `closure` in [0, 1], `(23,)` degrees
    (an array of closures `(N,)`: a posture each, `(N, 23)`)."""
    c = closure
    if grasp == "power":
        p = posture_of(
            fingers_mcp=20 + 55 * c,
            fingers_pip=25 + 70 * c,
            fingers_dip=15 + 45 * c,
            thumb_cmc=15 + 30 * c,
            thumb_mcp=10 + 35 * c,
            thumb_ip=10 + 45 * c,
            thumb_abduction=45,
            thumb_rotation=55,
            index_abduction=2,
            ring_abduction=2,
            little_abduction=3,
            palm_arch=10 + 12 * c,
            wrist_flexion=10,
        )
    elif grasp == "precision":
        p = posture_of(
            index_mcp=20 + 35 * c,
            index_pip=15 + 45 * c,
            index_dip=8 + 20 * c,
            middle_mcp=22 + 35 * c,
            middle_pip=18 + 45 * c,
            middle_dip=8 + 20 * c,
            thumb_cmc=10 + 25 * c,
            thumb_mcp=5 + 20 * c,
            thumb_ip=5 + 20 * c,
            thumb_abduction=50,
            thumb_rotation=75,
            index_abduction=3,
            ring_abduction=4,
            little_abduction=6,
            palm_arch=8,
            wrist_flexion=-15,
        )
        tucked = (55.0, 75.0, 40.0) if subject.tuck else (18.0, 22.0, 12.0)
        for f in ("ring", "little"):
            for j, v in zip(("mcp", "pip", "dip"), tucked, strict=True):
                p[..., CHANNEL_INDEX[f"{f}_{j}"]] = v + 15 * c * subject.tuck
    else:
        raise ValueError(f"unknown grasp {grasp!r}; expected one of {GRASPS}")
    return p + subject.offsets


def _grip_point(grasp: str, angles: np.ndarray, shape: HandShape, radius: float):
    """Where the object centre sits in the hand frame, and the contact error."""
    geo = pose_hand(angles, shape)
    return _grip_of(grasp, geo.fingertips, geo.capsule_r, geo.palm_radii, shape, radius)


def _grip_of(grasp: str, tips, capsule_r, palm_radii, shape: HandShape, radius: float):
    """`_grip_point` of posed hands' fingertips `(..., 5, 3)`, their capsule
    radii and palm radii: centres `(..., 3)`, errors `(...)`, thumb-to-index pads."""
    if grasp == "precision":
        pad = tips[..., 0, :] - tips[..., 1, :]  # thumb to index
        between = 0.5 * (tips[..., 1, :] + tips[..., 2, :])
        width = np.linalg.norm(between - tips[..., 0, :], axis=-1)
        center = 0.5 * (tips[..., 0, :] + between)
        return center, width - 2.0 * (radius + 0.8 * capsule_r[-1]), pad
    # Power: the object rests against the palm under the proximal phalanges.
    center = np.array([0.062 * shape.scale, 0.0, palm_radii[2] + radius])
    dist = np.linalg.norm(tips[..., 1:, :] - center, axis=-1).mean(axis=-1)
    return center, dist - (radius + capsule_r[4]), None


def fit_closure(grasp: str, subject: Subject, radius: float, noise: np.ndarray) -> np.ndarray:
    """Closes `grasp` on an object of grip radius `radius` (bisection on closure)."""

    def open_at(closures):  # closing more shrinks the aperture (precision) or the wrap (power)
        geo = pose_hand(
            clip_to_range(grasp_posture(grasp, closures, subject) + noise), subject.shape
        )
        _, err, _ = _grip_of(
            grasp, geo.fingertips, geo.capsule_r, geo.palm_radii, subject.shape, radius
        )
        return err > 0

    closure = bisect(open_at, 0.0, 1.3, steps=18)
    return clip_to_range(grasp_posture(grasp, closure, subject) + noise)


def _frame(x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
    return np.stack([x, y, z], axis=-1)  # columns are the hand axes in the world


def grasp_orientation(grasp: str, approach_deg: float, rng: np.random.Generator) -> np.ndarray:
    """World orientation of the hand at the end of a grasp, `(3, 3)`.

    Columns are the hand's distal, radial (thumb) and palmar axes in the world.
    For a right hand that frame is left-handed, so the matrix is a rotation
    times a reflection (determinant -1); the renderer only needs orthonormal
    columns. Power grasps come from the side, palm facing the object, thumb
    up; precision grips come from above, palm down, pitched forward.
    """
    a = np.deg2rad(approach_deg)
    toward = np.array([-np.cos(a), -np.sin(a), 0.0])  # from the person to the object
    left = np.array([-toward[1], toward[0], 0.0])
    up = np.array([0.0, 0.0, 1.0])
    if grasp == "power":
        base = _frame(toward, up, left)
        tilt = rot_z(rng.normal(0.0, 12.0)) @ rot_x(rng.normal(0.0, 10.0))
    else:
        base = _frame(toward, left, -up)
        tilt = rot_y(rng.normal(35.0, 8.0)) @ rot_x(rng.normal(0.0, 10.0))
    return base @ tilt


def min_jerk(s: np.ndarray) -> np.ndarray:
    """The minimum-jerk profile of the normalised time `s` (clipped to [0, 1])."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10 - 15 * s + 6 * s**2)


def _axis_angle(v: np.ndarray) -> np.ndarray:
    """Rotation matrices `(..., 3, 3)` from rotation vectors `(..., 3)` (radians)."""
    theta = np.linalg.norm(v, axis=-1, keepdims=True)
    k = v / np.maximum(theta, 1e-12)
    kx = np.zeros(v.shape[:-1] + (3, 3))
    kx[..., 0, 1], kx[..., 0, 2], kx[..., 1, 2] = -k[..., 2], k[..., 1], -k[..., 0]
    kx = kx - np.swapaxes(kx, -1, -2)
    th = theta[..., None]
    return np.eye(3) + np.sin(th) * kx + (1 - np.cos(th)) * (kx @ kx)


class Trajectory(NamedTuple):
    """A hand movement: per frame `angles (T, 23)` degrees, `rotation (T, 3, 3)`
    (hand axes as columns, world) and `wrist (T, 3)` world position, metres."""

    angles: np.ndarray
    rotation: np.ndarray
    wrist: np.ndarray


def transport(
    grasp: str,
    obj: ObjectSpec,
    subject: Subject,
    final: np.ndarray,
    approach_deg: float,
    progress: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """The hand's carriage to its grasp of `obj`, ending with the posture
    `final`: per frame its rotation and wrist position, from a start behind
    and above, with a spin that unwinds, as `progress` (0 -> 1 a frame)
    goes. -> `(rotation (T, 3, 3), wrist (T, 3))`."""
    rot_final = grasp_orientation(grasp, approach_deg, rng)
    center_h, _, _ = _grip_point(grasp, final, subject.shape, obj.grip_radius)
    target = obj.center.copy()
    if obj.kind == "box" and grasp == "precision":
        target[2] += 0.4 * obj.size[2]  # pinch the upper part of the box
    wrist_final = target - rot_final @ center_h
    a = np.deg2rad(approach_deg)
    back = np.array([np.cos(a), np.sin(a), 0.0])
    start_offset = 0.16 * back + np.array([0.0, 0.0, 0.06 + 0.03 * rng.random()])
    wrist = wrist_final + (1.0 - progress)[:, None] * start_offset
    spin = rng.normal(0.0, 0.35, 3)
    rotation = _axis_angle((1.0 - progress)[:, None] * spin) @ rot_final
    return rotation, wrist


def grasp_trajectory(
    grasp: str,
    obj: ObjectSpec,
    subject: Subject,
    rng: np.random.Generator,
    n_frames: int = 15,
    approach_deg: float | None = None,
    molding: float = 0.0,
) -> Trajectory:
    """Reach, preshape and close `grasp` on `obj`, ending closed on it.

    The fingers open, take a preshape over the first 55 % of the movement,
    then close on the object. `molding` in [0, 1] is how far that preshape
    has already moved toward the grasp's final posture: at 0 (the default)
    every grasp passes through one preshape, so only the closing frames,
    where the object hides the fingers, tell the grasps apart; above 0 the
    hand anticipates the grasp during the reach, as people's hands are
    reported to mold gradually to the object (Santello & Soechting, 1998).
    It draws nothing: the same `rng` gives the same trial otherwise."""
    if not 0.0 <= molding <= 1.0:
        raise ValueError(f"molding must be in [0, 1], not {molding!r}")
    if approach_deg is None:
        approach_deg = subject.side_deg + rng.normal(0.0, 12.0)
    noise = rng.normal(0.0, subject.noise_deg, len(GLOVE_CHANNELS))
    final = fit_closure(grasp, subject, obj.grip_radius, noise)
    t = np.linspace(0.0, 1.0, n_frames)
    # The hand arrives slightly before the fingers finish closing; the last
    # frames hold the completed grasp.
    rotation, wrist = transport(grasp, obj, subject, final, approach_deg, min_jerk(t / 0.85), rng)

    open_ = OPEN + subject.offsets * 0.5 + rng.normal(0.0, 3.0, len(GLOVE_CHANNELS))
    pre = PRESHAPE + subject.offsets * 0.5 + rng.normal(0.0, 3.0, len(GLOVE_CHANNELS))
    pre = pre + molding * (final - pre)
    s1 = min_jerk(t / 0.55)[:, None]
    s2 = min_jerk((t - 0.55) / 0.35)[:, None]
    angles = np.where(t[:, None] < 0.55, open_ + s1 * (pre - open_), pre + s2 * (final - pre))
    angles = angles + tremor(rng, n_frames, 0.8)
    return Trajectory(clip_to_range(angles), rotation, wrist)


def tremor(rng: np.random.Generator, n: int, sd: float) -> np.ndarray:
    """Physiological tremor: `(n, 23)` degrees of smoothed Gaussian noise of sd `sd`."""
    x = rng.normal(0.0, sd, (n + 2, len(GLOVE_CHANNELS)))
    return (x[:-2] + x[1:-1] + x[2:]) / np.sqrt(3.0)


def babble_trajectory(subject: Subject, rng: np.random.Generator, n_frames: int = 20) -> Trajectory:
    """Motor babbling: smooth random movements through random postures and
    hand orientations, including grasp-like closures."""
    n_keys = 3
    keys = []
    for _ in range(n_keys):
        kind = rng.random()
        if kind < 0.35:
            g = GRASPS[rng.integers(2)]
            k = grasp_posture(g, rng.uniform(0.0, 1.3), subject)
        else:
            # Finger synergies: one closure per finger spread over its joints.
            k = np.zeros(len(GLOVE_CHANNELS))
            for f in ("thumb", "index", "middle", "ring", "little"):
                c = rng.uniform(-0.1, 1.05)
                names = ("cmc", "mcp", "ip") if f == "thumb" else ("mcp", "pip", "dip")
                scale = (50, 60, 75) if f == "thumb" else (85, 100, 75)
                for j, sc in zip(names, scale, strict=True):
                    k[CHANNEL_INDEX[f"{f}_{j}"]] = c * sc + rng.normal(0, 8)
            for ch, (lo, hi) in {
                "thumb_abduction": (0, 70),
                "thumb_rotation": (0, 90),
                "index_abduction": (-10, 20),
                "ring_abduction": (-10, 15),
                "little_abduction": (-10, 30),
                "palm_arch": (0, 25),
                "wrist_flexion": (-40, 40),
                "wrist_abduction": (-15, 25),
            }.items():
                k[CHANNEL_INDEX[ch]] = rng.uniform(lo, hi)
        keys.append(clip_to_range(k))
    t = np.linspace(0.0, n_keys - 1, n_frames)
    seg = np.minimum(t.astype(int), n_keys - 2)
    s = min_jerk(t - seg)[:, None]
    keys = np.array(keys)
    angles = keys[seg] + s * (keys[seg + 1] - keys[seg]) + tremor(rng, n_frames, 0.8)

    g = GRASPS[rng.integers(2)]
    rot0 = grasp_orientation(g, rng.uniform(0.0, 360.0), rng) @ _axis_angle(rng.normal(0, 0.5, 3))
    spin = rng.normal(0.0, 0.6, 3)
    rotation = _axis_angle(np.linspace(0.0, 1.0, n_frames)[:, None] * spin) @ rot0
    center = np.array([0.0, 0.0, 0.06]) + rng.normal(0.0, 0.02, 3)
    drift = rng.normal(0.0, 0.04, 3)
    palm_mid = np.array([0.06, 0.0, 0.0]) * subject.shape.scale
    lin = np.linspace(-0.5, 0.5, n_frames)[:, None]
    wrist = center + lin * drift - np.einsum("tij,j->ti", rotation, palm_mid)
    return Trajectory(clip_to_range(angles), rotation, wrist)


def hand_scene(
    traj: Trajectory, frame: int, subject: Subject, obj: ObjectSpec | None, object_yaw: float = 0.0
) -> Scene:
    """The scene of one frame: hand (skin), forearm (sleeve) and the object."""
    return hand_scenes(traj, subject, obj, object_yaw, frames=[frame])[0]


def hand_scenes(
    traj: Trajectory,
    subject: Subject,
    obj: ObjectSpec | None,
    object_yaw: float = 0.0,
    frames=None,
) -> list[Scene]:
    """The scenes of `frames` of `traj` (all by default), as `hand_scene`'s,
    the hand posed once for them all."""
    frames = np.arange(len(traj.angles)) if frames is None else np.asarray(frames)
    geo = pose_hand(traj.angles[frames], subject.shape)
    rot, wrist = traj.rotation[frames], traj.wrist[frames]

    def placed(points):  # hand frame (T, ..., 3) -> world
        return wrist.reshape(wrist.shape[:1] + (1,) * (points.ndim - 2) + (3,)) + np.einsum(
            "tij,t...j->t...i", rot, points
        )

    a, b = placed(geo.capsule_a), placed(geo.capsule_b)
    palm = placed(np.broadcast_to(geo.palm_center, (len(frames), 3)))
    arm = np.einsum("tij,tj->ti", rot, geo.forearm_dir)
    skin = subject.skin_rgb
    s = subject.shape.scale
    scenes = []
    for k in range(len(frames)):
        scene = Scene()
        scene.capsules.extend(
            (ak, bk, r, skin, HAND) for ak, bk, r in zip(a[k], b[k], geo.capsule_r, strict=True)
        )
        scene.ellipsoids.append((palm[k], rot[k], geo.palm_radii, skin, HAND))
        w, d = wrist[k], arm[k]
        # A short bare wrist, then the sleeve.
        scene.capsules.append((w + 0.012 * s * d, w - 0.01 * s * d, 0.024 * s, skin, HAND))
        scene.capsules.append(
            (w + 0.035 * s * d, w + 0.22 * d, 0.034 * s, (45.0, 50.0, 78.0), SLEEVE)
        )
        if obj is not None:
            if obj.kind == "sphere":
                scene.spheres.append((obj.center, obj.size[0], obj.rgb, OBJECT))
            else:
                scene.boxes.append(
                    (obj.center, rot_z(object_yaw), np.array(obj.size), obj.rgb, OBJECT)
                )
        scenes.append(scene)
    return scenes


@dataclass(frozen=True)
class RigConfig:
    """Cameras on a circle around the table.

    **Arguments:**

    - `viewpoints`: azimuths (degrees) of the demonstration viewpoints.
    - `elevation`: their elevation (degrees above the table), or
      `elevations`, one per viewpoint (None: `elevation` for all).
    - `distance` (metres), `focal` (pixels), `size` (pixels a side): the
      camera; the default's field of view is 2 atan(64 / 175) = 40 degrees,
      a webcam's (assumption: the study's rig is not described).
    - `baseline`: distance between the two eyes of the binocular rig, metres
      (65 mm, the human interpupillary mean: Dodgson 2004, Proc SPIE 5291).
    - `babble_elevation`: the range of elevations of the learner's own
      views of its hand, one random camera pose a sequence (assumption).
    """

    viewpoints: tuple = (0.0, 60.0, 120.0, 180.0, 240.0, 300.0)
    elevation: float = 30.0
    elevations: tuple | None = None
    distance: float = 0.55
    focal: float = 175.0
    size: int = 128
    baseline: float = 0.065
    target: tuple = (0.0, 0.0, 0.06)
    cameras: tuple = ("left", "right")
    jitter_deg: float = 4.0
    babble_elevation: tuple = (12.0, 65.0)

    def __post_init__(self):
        if self.elevations is not None and len(self.elevations) != len(self.viewpoints):
            raise ValueError(
                f"elevations must give one elevation per viewpoint ({len(self.viewpoints)}), "
                f"not {len(self.elevations)}"
            )

    def elevation_of(self, viewpoint: int) -> float:
        """Demonstration viewpoint `viewpoint`'s elevation, degrees."""
        return self.elevation if self.elevations is None else float(self.elevations[viewpoint])


def rig_cameras(
    config: RigConfig, azimuth: float, elevation: float, rng: np.random.Generator
) -> dict[str, Camera]:
    """One binocular rig pose (with a little placement jitter) -> {eye: Camera}."""
    az = azimuth + rng.normal(0.0, config.jitter_deg)
    el = elevation + rng.normal(0.0, config.jitter_deg / 2)
    target = np.array(config.target) + rng.normal(0.0, 0.008, 3)
    sign = {"left": -0.5, "right": 0.5}
    return {
        eye: look_at(
            target, az, el, config.distance, config.focal, config.size, sign[eye] * config.baseline
        )
        for eye in config.cameras
    }


@dataclass(frozen=True)
class LightingPool:
    """Per-sequence lighting variation: the ambient share of the light and
    the key light's elevation in the camera frame, uniform in their ranges
    (assumption: an indoor room lit from above)."""

    ambient: tuple = (0.42, 0.55)
    elevation: tuple = field(default=(-0.9, -0.4))

    def draw(self, rng: np.random.Generator) -> Lighting:
        amb = float(rng.uniform(*self.ambient))
        d = np.array([rng.uniform(-0.6, 0.6), rng.uniform(*self.elevation), -0.7])
        return Lighting(direction=d, ambient=amb, diffuse=1.0 - amb)


#: The named worlds: a design's changes from the default. `shifted` is a
#: test bed we did not tune on: another lab's cameras, people and room,
#: each change one a real recording could make, fixed before any model was
#: fitted to it. Its values are assumptions, chosen to differ from the
#: default's where labs differ, not measurements; the default's own sources
#: are beside its parameters above.
#: Each entry is a set of `data.simulate.SimulationConfig` fields.
WORLDS: dict[str, dict] = {
    "default": {},
    "shifted": dict(
        rig=RigConfig(
            # The training viewpoint v0 behind the people's shoulder and
            # above (they stand at azimuths 235-305), so it shows mostly the
            # back of the hand; the new ones around the table at other
            # heights; a farther camera with a longer lens and a larger
            # image (field of view 2 atan(80 / 250) = 35 degrees).
            viewpoints=(265.0, 325.0, 25.0, 95.0, 150.0, 205.0),
            elevations=(55.0, 20.0, 40.0, 15.0, 35.0, 60.0),
            distance=0.75,
            focal=250.0,
            size=160,
            jitter_deg=6.0,
            babble_elevation=(5.0, 80.0),
        ),
        # Another population: a wider spread of hand sizes and proportions,
        # stronger personal habits (most fold ring and little fingers away in
        # a precision grip), more scatter, and more directions of approach.
        people=People(
            scale=(0.84, 1.16),
            tuck=0.75,
            offset_sd=6.0,
            noise_deg=(2.5, 5.0),
            side_deg=(235.0, 305.0),
            finger_scale=(0.92, 1.08),
        ),
        # A dimmer room, its light from anywhere between grazing and overhead.
        lighting=LightingPool(ambient=(0.30, 0.50), elevation=(-1.0, -0.15)),
    ),
}
