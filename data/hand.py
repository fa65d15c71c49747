"""A kinematic human hand: 23 glove channels in, capsules and a palm out.

The hand frame has its origin at the wrist; ``x`` points to the fingers
(distal), ``y`` to the thumb side (radial, right hand), ``z`` out of the palm
(palmar), so flexion turns a finger from ``+x`` towards ``+z``. Lengths are in
metres, angles in degrees, matching a data glove's export.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

FINGERS = ("thumb", "index", "middle", "ring", "little")

#: The 15 finger flexion joints the model uses (spec order).
FLEXION_JOINTS = (
    "thumb_cmc",
    "thumb_mcp",
    "thumb_ip",
    "index_mcp",
    "index_pip",
    "index_dip",
    "middle_mcp",
    "middle_pip",
    "middle_dip",
    "ring_mcp",
    "ring_pip",
    "ring_dip",
    "little_mcp",
    "little_pip",
    "little_dip",
)

#: Further glove channels: abductions, thumb rotation, palm arch, wrist.
EXTRA_CHANNELS = (
    "thumb_abduction",
    "thumb_rotation",
    "index_abduction",
    "ring_abduction",
    "little_abduction",
    "palm_arch",
    "wrist_flexion",
    "wrist_abduction",
)

#: All 23 channels of the simulated glove, in export order.
GLOVE_CHANNELS = FLEXION_JOINTS + EXTRA_CHANNELS
CHANNEL_INDEX = {name: i for i, name in enumerate(GLOVE_CHANNELS)}

#: The hand's inclination, as an inertial sensor on the back of the glove
#: reads it: the elevation above the horizontal of the hand's distal
#: (wrist to fingers), radial (thumb side) and palmar axes, degrees. Unlike
#: an orientation in the camera's frame, it does not change when the viewer
#: walks around the table.
INCLINATION_CHANNELS = ("distal_elevation", "radial_elevation", "palmar_elevation")


def motor_channels(inclination: bool = False) -> tuple[str, ...]:
    """The motor files' columns a motor state is made of: the 15 flexion
    joints, and the `INCLINATION_CHANNELS` if asked for."""
    return FLEXION_JOINTS + (INCLINATION_CHANNELS if inclination else ())


def inclination(rotation: np.ndarray) -> np.ndarray:
    """`INCLINATION_CHANNELS` in degrees, `(..., 3)`, of hand orientations
    `(..., 3, 3)` whose columns are the distal, radial and palmar axes in a
    world frame with z up."""
    return np.degrees(np.arcsin(np.clip(rotation[..., 2, :], -1.0, 1.0)))


#: Anatomical range of every channel, degrees (lower, upper).
JOINT_RANGES = {
    "thumb_cmc": (-10.0, 60.0),
    "thumb_mcp": (-10.0, 70.0),
    "thumb_ip": (-10.0, 85.0),
    "index_mcp": (-15.0, 95.0),
    "index_pip": (0.0, 110.0),
    "index_dip": (0.0, 85.0),
    "middle_mcp": (-15.0, 95.0),
    "middle_pip": (0.0, 110.0),
    "middle_dip": (0.0, 85.0),
    "ring_mcp": (-15.0, 95.0),
    "ring_pip": (0.0, 110.0),
    "ring_dip": (0.0, 85.0),
    "little_mcp": (-15.0, 95.0),
    "little_pip": (0.0, 110.0),
    "little_dip": (0.0, 85.0),
    "thumb_abduction": (0.0, 70.0),
    "thumb_rotation": (0.0, 90.0),
    "index_abduction": (-15.0, 25.0),
    "ring_abduction": (-15.0, 20.0),
    "little_abduction": (-15.0, 35.0),
    "palm_arch": (0.0, 30.0),
    "wrist_flexion": (-60.0, 60.0),
    "wrist_abduction": (-20.0, 30.0),
}
RANGE_LOW = np.array([JOINT_RANGES[c][0] for c in GLOVE_CHANNELS])
RANGE_HIGH = np.array([JOINT_RANGES[c][1] for c in GLOVE_CHANNELS])


@dataclass(frozen=True)
class HandShape:
    """Segment lengths and radii of one person's hand, metres.

    **Arguments:**

    - `scale`: overall size relative to an average adult hand.
    - `finger_radius`: radius of the proximal segment of index..little.
    - `finger_scale`: the digits' length relative to the palm's (1: the
      model hand's proportions).
    """

    scale: float = 1.0
    finger_radius: float = 0.0085
    finger_scale: float = 1.0

    # (metacarpal or proximal, middle, distal) per finger; the thumb's first
    # segment is its metacarpal, which flexes at the CMC joint.
    lengths = {
        "thumb": (0.046, 0.032, 0.028),
        "index": (0.042, 0.025, 0.021),
        "middle": (0.047, 0.029, 0.023),
        "ring": (0.044, 0.028, 0.022),
        "little": (0.035, 0.020, 0.019),
    }
    # Knuckle (MCP) positions on the palm, hand frame, before scaling.
    knuckles = {
        "index": (0.086, 0.026, 0.0),
        "middle": (0.089, 0.008, 0.0),
        "ring": (0.085, -0.010, 0.0),
        "little": (0.077, -0.027, 0.0),
    }
    thumb_cmc = (0.018, 0.020, 0.008)
    radius_ratio = {"thumb": 1.15, "index": 1.0, "middle": 1.05, "ring": 0.95, "little": 0.85}
    rest_splay_deg = {"index": 6.0, "middle": 0.0, "ring": -6.0, "little": -13.0}
    palm_center = (0.046, 0.0, 0.002)
    palm_radii = (0.050, 0.042, 0.0135)


class HandGeometry(NamedTuple):
    """Primitives of a posed hand in the hand frame (leading batch dims `...`).

    - `capsule_a`, `capsule_b`: `(..., 15, 3)` segment end points, finger order
      thumb..little, proximal to distal.
    - `capsule_r`: `(15,)` radii.
    - `palm_center`: `(3,)`, `palm_radii`: `(3,)` of the palm ellipsoid (axis-aligned).
    - `forearm_dir`: `(..., 3)` unit vector from the wrist along the forearm.
    - `fingertips`: `(..., 5, 3)`.
    """

    capsule_a: np.ndarray
    capsule_b: np.ndarray
    capsule_r: np.ndarray
    palm_center: np.ndarray
    palm_radii: np.ndarray
    forearm_dir: np.ndarray
    fingertips: np.ndarray


def _rot(axis: int, deg: np.ndarray) -> np.ndarray:
    """Rotation matrices about a coordinate axis, `(...,)` degrees -> `(..., 3, 3)`."""
    a = np.deg2rad(np.asarray(deg, dtype=float))
    c, s = np.cos(a), np.sin(a)
    out = np.zeros(a.shape + (3, 3))
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    out[..., axis, axis] = 1.0
    out[..., i, i] = c
    out[..., j, j] = c
    out[..., i, j] = -s
    out[..., j, i] = s
    return out


def rot_x(deg):
    return _rot(0, deg)


def rot_y(deg):
    return _rot(1, deg)


def rot_z(deg):
    return _rot(2, deg)


def _flex(deg):
    # Flexion turns +x towards +z (the palm side): a rotation about -y.
    return rot_y(-np.asarray(deg, dtype=float))


#: How far the palm arch cups each finger's knuckle (index, middle, ring, little).
_ARCH_GAIN = np.array([0.0, 0.0, 0.4, 1.0])


def clip_to_range(angles: np.ndarray) -> np.ndarray:
    """Clips `(..., 23)` glove angles to the anatomical ranges."""
    return np.clip(angles, RANGE_LOW, RANGE_HIGH)


def pose_hand(angles: np.ndarray, shape: HandShape = HandShape()) -> HandGeometry:
    """Forward kinematics of the hand.

    The five digits are posed together: each is a chain of three flexion
    joints from a base frame (the thumb's set by abduction, opposition and
    a palmar tilt; a finger's by its splay, abduction and the palm arch).

    **Arguments:**

    - `angles`: `(..., 23)` glove channels in degrees, order `GLOVE_CHANNELS`.
    - `shape`: the person's hand.

    **Returns:** a `HandGeometry` in the hand frame, metres.
    """
    angles = np.asarray(angles, dtype=float)
    assert angles.shape[-1] == len(GLOVE_CHANNELS), angles.shape
    batch = angles.shape[:-1]

    def ch(name):
        return angles[..., CHANNEL_INDEX[name]]

    s = shape.scale
    thumb_rotation = ch("thumb_rotation")
    thumb_base = (
        rot_z(30.0 + 0.6 * ch("thumb_abduction"))
        @ rot_y(-(10.0 + 0.45 * thumb_rotation))
        @ rot_x(20.0 + 0.8 * thumb_rotation)
    )
    fingers = FINGERS[1:]
    abduction = np.stack(
        [ch("index_abduction"), np.zeros(batch), -ch("ring_abduction"), -ch("little_abduction")],
        axis=-1,
    )
    # The palm arch cups the ulnar side of the palm towards the palm side.
    arch = ch("palm_arch")[..., None] * _ARCH_GAIN
    splay = np.array([shape.rest_splay_deg[f] for f in fingers])
    base = np.concatenate(
        [thumb_base[..., None, :, :], rot_z(splay + abduction) @ rot_x(-arch)], axis=-3
    )
    knuckles = np.array([shape.knuckles[f] for f in fingers]) * s + np.zeros(batch + (4, 3))
    knuckles[..., 2] += s * 0.012 * np.sin(np.deg2rad(arch))
    p = np.concatenate(
        [np.broadcast_to(np.array(shape.thumb_cmc) * s, batch + (1, 3)), knuckles], axis=-2
    )
    flexion = _flex(angles[..., : len(FLEXION_JOINTS)].reshape(batch + (5, 3)))
    reach = s * (np.array([shape.lengths[f] for f in FINGERS]) * shape.finger_scale)
    frame, a_pts, b_pts = base, [], []
    for seg in range(3):
        frame = frame @ flexion[..., seg, :, :]
        q = p + reach[:, seg, None] * frame[..., :, 0]
        a_pts.append(p)
        b_pts.append(q)
        p = q
    taper = np.array([[1.0 - k * seg for seg in range(3)] for k in (0.1,) + (0.09,) * 4])
    ratio = np.array([shape.radius_ratio[f] for f in FINGERS])[:, None]
    wrist = rot_y(-ch("wrist_flexion")) @ rot_z(ch("wrist_abduction"))
    # The palm is fixed in the hand frame; wrist angles swing the forearm.
    forearm_dir = np.einsum("...ji,j->...i", wrist, np.array([-1.0, 0.0, 0.0]))
    return HandGeometry(
        capsule_a=np.stack(a_pts, axis=-2).reshape(batch + (15, 3)),
        capsule_b=np.stack(b_pts, axis=-2).reshape(batch + (15, 3)),
        capsule_r=(shape.finger_radius * ratio * taper).reshape(-1) * s,
        palm_center=np.array(shape.palm_center) * s,
        palm_radii=np.array(shape.palm_radii) * s,
        forearm_dir=forearm_dir,
        fingertips=p,
    )
