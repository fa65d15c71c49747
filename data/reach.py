"""How a hand reaches for an object and closes on it.

Two reaches, by name (`REACHES`):

- **`human`**, the default: calibrated on what is measured about people
  (`ReachTiming` holds every number beside its source). The hand's
  posture is a grasp-independent path plus a grasp-specific part whose
  share grows over the reach as a logistic of normalised time (Ansuini et
  al. 2015; Santello, Flanders & Soechting 2002), finger spread earlier
  than the flexion pattern (Schettino, Adamovich & Poizner 2003); on the
  way the hand opens past the object, to a maximum grip aperture (MGA)
  whose size and timing depend on the grasp and the object (Jeannerod
  1984; Gentilucci et al. 1991; Marteniuk et al. 1990; Sivak 1989; Hu et
  al. 2005), then closes on it at contact.
- **`late-closure`**, the simulator's reach before version 4 (kept as
  `world.grasp_trajectory`): one preshape for both grasps over the first
  55 % of the movement, the grasp formed only in the closing frames, where
  the object hides the fingers; `molding` moves its preshape toward the
  grasp (Santello & Soechting 1998's gradual molding, as a knob).

`anticipation` scales the human curve: 1 is the measured one, 0 none (the
grasp-specific share stays 0 until contact, the MGA is the mean of the two
grasps'), above 1 earlier than people. The share at normalised time tau is
`f(tau) ** (1 / anticipation)`, with `f` the logistic rescaled to run from
0 at the onset to 1 at contact.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mirror_neurons.data import world
from mirror_neurons.data.hand import CHANNEL_INDEX, GLOVE_CHANNELS, clip_to_range, pose_hand
from mirror_neurons.data.support.bisection import bisect

#: The reaches `mirror simulate --reach` knows.
REACHES = ("human", "late-closure")
#: The range of `anticipation` (1 = the human curve).
ANTICIPATION_RANGE = (0.0, 3.0)

#: The channels that match the object early: finger spread (Schettino et
#: al. 2003, about 45 % of movement time).
EARLY_CHANNELS = (
    "index_abduction",
    "ring_abduction",
    "little_abduction",
)


@dataclass(frozen=True)
class ReachTiming:
    """The shape and timing of the human reach, in normalised time (0 at
    the movement's onset, 1 at contact).

    **Arguments:**

    - `flexion_midpoint`, `flexion_scale`: the logistic of the flexion
      pattern's grasp-specific share. Fitted to the grip aperture's
      between-object difference in Ansuini et al. 2015 (PLoS ONE
      e0120432; 848 trials): 0.02, 0.08, 0.21, 0.38, 0.57, 0.70, 0.83, 0.93
      of its value at contact at 10, 25, 40, ..., 90 %; midpoint near 57 %,
      scale near 15 %. The grasp-specific flexion matters in the second
      half of the reach (Santello, Flanders & Soechting 2002, J Neurosci
      22:1426).
    - `spread_midpoint`, `spread_scale`: the same for `EARLY_CHANNELS`.
      Finger spread matches the object at about 45 % of movement time
      (Schettino, Adamovich & Poizner 2003, Exp Brain Res 151:158); the
      scale is an assumption, the flexion's.
    - `contact`: the fraction of a sequence's frames at which the hand
      touches the object; the frames after it hold the grasp. An
      assumption (a recording stops shortly after contact), as before.
    - `mga_time`: (grasp, normalised time of the MGA). About two thirds of
      the reach (Hu, Osu, Okada, Goodale & Kawato 2005, Exp Brain Res),
      earlier in a precision grip than in a whole-hand grasp (Gentilucci
      et al. 1991, Neuropsychologia 29:361); closure starts at 60-75 % of
      movement time (Jeannerod 1984, J Motor Behav 16:235).
    - `mga_time_per_m`: how much later the MGA comes per metre of object
      width: later for larger objects (Gentilucci et al. 1991; the slope,
      0.01 per cm, is an assumption).
    - `mga_width`: (grasp, (slope, intercept in m)): the MGA against the
      object's width. In pad opposition it exceeds the object and grows
      about 0.8 mm per mm (Marteniuk et al. 1990, Can J Psychol 44:303;
      Sivak 1989, in MacKenzie & Iberall 1994); in palm opposition it is
      larger and less size-dependent (Sivak 1989; the numbers, 0.55 and
      6 cm, are an assumption in that direction; the pad's intercept,
      3.5 cm, is one too).
    """

    flexion_midpoint: float = 0.57
    flexion_scale: float = 0.15
    spread_midpoint: float = 0.45
    spread_scale: float = 0.15
    contact: float = 0.9
    mga_time: tuple = (("power", 0.70), ("precision", 0.62))
    mga_time_per_m: float = 1.0
    mga_width: tuple = (("power", (0.55, 0.06)), ("precision", (0.8, 0.035)))


#: The hand at rest before a reach: loosely flexed, thumb and index pads
#: close together (about 1 cm apart), as in the reach-to-grasp protocols
#: cited, which start from a pinch (Jeannerod 1984; Ansuini et al. 2015).
REST = world.posture_of(
    thumb_cmc=30,
    thumb_mcp=20,
    thumb_ip=20,
    fingers_mcp=40,
    fingers_pip=50,
    fingers_dip=20,
    thumb_abduction=60,
    thumb_rotation=70,
    palm_arch=5,
)


def share(tau: np.ndarray, midpoint: float, scale: float, anticipation: float = 1.0) -> np.ndarray:
    """The grasp-specific share at normalised times `tau` in [0, 1]: the
    logistic rescaled to 0 at the onset and 1 at contact, raised to
    `1 / anticipation` (0: none before contact)."""
    tau = np.clip(np.asarray(tau, float), 0.0, 1.0)
    lo, hi, x = (1.0 / (1.0 + np.exp(-(v - midpoint) / scale)) for v in (0.0, 1.0, tau))
    f = (x - lo) / (hi - lo)
    if anticipation == 0.0:
        return (tau >= 1.0).astype(float)
    return f ** (1.0 / anticipation)


def aperture(angles: np.ndarray, shape) -> float:
    """The grip aperture: thumb tip to index tip, metres."""
    tips = pose_hand(angles, shape).fingertips
    return float(np.linalg.norm(tips[0] - tips[1]))


def mga_target(grasp: str, width: float, timing: ReachTiming) -> tuple[float, float]:
    """(normalised time, aperture in m) of the MGA of `grasp` on an object
    `width` across."""
    slope, intercept = dict(timing.mga_width)[grasp]
    when = dict(timing.mga_time)[grasp] + timing.mga_time_per_m * (width - 0.05)
    return float(np.clip(when, 0.3, 0.9)), slope * width + intercept


def human_reach(
    grasp: str,
    obj: world.ObjectSpec,
    subject: world.Subject,
    rng: np.random.Generator,
    n_frames: int = 15,
    anticipation: float = 1.0,
    timing: ReachTiming = ReachTiming(),
    approach_deg: float | None = None,
) -> world.Trajectory:
    """The human-calibrated reach of `grasp` on `obj` (see the module).

    The posture at normalised time tau is

        start + c(tau) (generic - start)            grasp-independent
              + s(tau) * (final - generic)          grasp-specific, per channel
              + b_o(tau) k (open - generic)         the object's opening
              + b_g(tau) d e_thumb                  the grasp's thumb

    with `start` the `REST` posture, `generic` the mean of the subject's two
    grasps at mid closure (with untucked fingers), `c` a minimum-jerk profile, `s` the `share` of
    each channel, `b_o` and `b_g` bumps (0 at onset and contact) peaking at
    the object's and the grasp's MGA times (`mga_target`), `k` solved so
    that the two grasps' mean aperture at the object's time is their mean
    MGA, and `d` (the thumb's abduction, within 40 degrees either way) so
    that this grasp's aperture at its time is its own MGA.

    So the 15 flexion angles differ between two grasps of one object by
    exactly `s(tau)` of their difference at contact (up to the trials'
    noise): the opening that makes the MGA is the object's, not the grasp's.
    The thumb alone cannot then make the grasps' MGAs differ as people's do
    (palm opposition opens wider and later than pad opposition); what that
    costs is measured in `reports/findings.md` ("Our world") and by
    `tests/data/test_reach.py`."""
    lo, hi = ANTICIPATION_RANGE
    if not lo <= anticipation <= hi:
        raise ValueError(f"anticipation must be in [{lo:g}, {hi:g}], not {anticipation!r}")
    if approach_deg is None:
        approach_deg = subject.side_deg + rng.normal(0.0, 12.0)
    n_ch = len(GLOVE_CHANNELS)
    noise = rng.normal(0.0, subject.noise_deg, n_ch)
    final = world.fit_closure(grasp, subject, obj.grip_radius, noise)
    t = np.linspace(0.0, 1.0, n_frames)
    tau = np.clip(t / timing.contact, 0.0, 1.0)
    # Transport: a minimum-jerk approach that ends at contact.
    rotation, wrist = world.transport(
        grasp, obj, subject, final, approach_deg, world.min_jerk(tau), rng
    )

    start = REST + subject.offsets * 0.5 + rng.normal(0.0, 3.0, n_ch)
    open_ = world.PRESHAPE + subject.offsets * 0.5 + rng.normal(0.0, 3.0, n_ch)
    # The grasp-independent reference: the two grasps at mid closure, of a
    # habit that does not tuck (a habit of one grasp does not change the other's).
    neutral = replace(subject, tuck=False)
    generic = 0.5 * sum(world.grasp_posture(g, 0.6, neutral) for g in world.GRASPS)
    early = np.zeros(n_ch, bool)
    early[[CHANNEL_INDEX[c] for c in EARLY_CHANNELS]] = True

    def specific(x):  # the grasp-specific share of every channel at times x
        x = np.atleast_1d(x)[:, None]
        return np.where(
            early,
            share(x, timing.spread_midpoint, timing.spread_scale, anticipation),
            share(x, timing.flexion_midpoint, timing.flexion_scale, anticipation),
        )

    def common(x):  # the grasp-independent path at times x
        return start + world.min_jerk(np.atleast_1d(x))[:, None] * (generic - start)

    # The MGA, in two parts. The object's: the whole hand opens (toward
    # `open_`) by the amount that gives the grasp-independent path the mean
    # of the two grasps' MGAs, at their mean time. The grasp's: the thumb
    # swings out (less abduction toward the palm) to its own MGA at its own
    # time, so that its flexion pattern stays the logistic's. Without
    # anticipation the grasp's part is the mean of the two grasps'.
    width = 2.0 * obj.grip_radius
    targets = {g: np.array(mga_target(g, width, timing)) for g in world.GRASPS}
    mean = np.mean(list(targets.values()), axis=0)
    when_o, size_o = mean
    when, size = mean + min(anticipation, 1.0) * (targets[grasp] - mean)
    widen = open_ - generic
    # The object's opening k: the mean over the two grasps (each at mid
    # closure, as `generic` is made) of the aperture at the object's time.
    sketches = [
        common(when_o)[0] + specific(when_o)[0] * (world.grasp_posture(g, 0.6, neutral) - generic)
        for g in world.GRASPS
    ]
    k = _solve(lambda k: [p + k * widen for p in sketches], size_o, (0.0, 2.0), subject.shape)
    thumb = np.zeros(n_ch)
    thumb[CHANNEL_INDEX["thumb_abduction"]] = -1.0
    at_mga = (
        common(when)[0] + specific(when)[0] * (final - generic) + _bump(when, when_o) * k * widen
    )
    swing = _solve(lambda d: [at_mga + d * thumb], size, (-40.0, 40.0), subject.shape)
    angles = (
        common(tau)
        + specific(tau) * (final - generic)
        + (_bump(tau, when_o) * k)[:, None] * widen
        + (_bump(tau, when) * swing)[:, None] * thumb
    )
    angles = angles + world.tremor(rng, n_frames, 0.8)
    return world.Trajectory(clip_to_range(angles), rotation, wrist)


def _bump(tau, peak):
    """0 at onset and contact, 1 at `peak`, minimum-jerk on either side."""
    tau = np.asarray(tau, float)
    rise = world.min_jerk(tau / peak)
    fall = 1.0 - world.min_jerk((tau - peak) / (1.0 - peak))
    return np.where(tau <= peak, rise, fall)


def _solve(postures, size: float, bounds: tuple, shape) -> float:
    """The amount x within `bounds` at which the mean aperture of the
    postures `postures(x)` is `size` (bisection; the aperture grows with x),
    or the nearer bound. `postures` is given amounts `(N, 1)` and returns a
    list of the postures averaged, each `(N, 23)`: one for each amount."""

    def too_small(xs):  # whether the mean aperture at each amount is below `size`
        each = [clip_to_range(p) for p in postures(xs[:, None])]
        tips = pose_hand(np.concatenate(each), shape).fingertips.reshape(len(each), len(xs), 5, 3)
        opened = np.linalg.norm(tips[..., 0, :] - tips[..., 1, :], axis=-1)  # (postures, N)
        return np.mean(opened, axis=0) < size

    return bisect(too_small, *bounds, steps=10)


def reach_trajectory(
    reach: str,
    grasp: str,
    obj: world.ObjectSpec,
    subject: world.Subject,
    rng: np.random.Generator,
    n_frames: int,
    anticipation: float = 1.0,
    molding: float = 0.0,
    timing: ReachTiming = ReachTiming(),
) -> world.Trajectory:
    """The trajectory of `reach` (one of `REACHES`)."""
    if reach == "human":
        return human_reach(grasp, obj, subject, rng, n_frames, anticipation, timing)
    if reach == "late-closure":
        return world.grasp_trajectory(grasp, obj, subject, rng, n_frames, molding=molding)
    raise ValueError(f"unknown reach {reach!r}; expected one of {', '.join(REACHES)}")
