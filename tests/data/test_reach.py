"""The human-calibrated reach against what is measured about people
(data/reach.py cites the sources), on the default design's own truth."""

import numpy as np
import pytest

from mirror_neurons.data import reach, world
from mirror_neurons.data.hand import CHANNEL_INDEX, FLEXION_JOINTS, clip_to_range, pose_hand
from mirror_neurons.data.recording import load_recording, read_motor
from mirror_neurons.data.render import HAND, Scene, look_at, render
from mirror_neurons.data.simulate import SimulationConfig, movements, simulate
from mirror_neurons.reports.cli import main

#: Ansuini et al. 2015: the between-object difference of grip aperture as a
#: fraction of its value at contact, against the fraction of movement time.
ANSUINI = {0.1: 0.02, 0.25: 0.08, 0.4: 0.21, 0.5: 0.38, 0.6: 0.57, 0.7: 0.70, 0.8: 0.83, 0.9: 0.93}
FLEX = [CHANNEL_INDEX[c] for c in FLEXION_JOINTS]


def measured(tau: float) -> float:
    x = sorted(ANSUINI)
    return float(np.interp(tau, x, [ANSUINI[k] for k in x]))


def reach_time(n_frames: int) -> np.ndarray:
    """Each frame's normalised time of the reach (1 at contact and after)."""
    return np.clip(np.linspace(0.0, 1.0, n_frames) / reach.ReachTiming().contact, 0.0, 1.0)


def between_grasps(config: SimulationConfig, seed: int = 0) -> np.ndarray:
    """Per frame: the distance of the two grasps' mean flexion angles over
    the box's demonstrations (one object, only the grasp differs), divided
    by its value at contact."""
    angles = {g: [] for g in world.GRASPS}
    for _, grasp, _, _, traj in movements(seed, config, objects=("box",)):
        angles[grasp].append(traj.angles[:, FLEX])
    mean = {g: np.mean(a, axis=0) for g, a in angles.items()}
    d = np.linalg.norm(mean["power"] - mean["precision"], axis=1)
    tau = reach_time(config.demo_frames)
    return tau, d / np.interp(1.0, tau, d)


@pytest.fixture(scope="module")
def default_design():
    return SimulationConfig()


@pytest.fixture(scope="module")
def mga(default_design):
    return maximum_grip_aperture(default_design)


def test_the_grasps_flexion_diverges_over_the_reach_as_peoples_does(default_design):
    tau, ratio = between_grasps(default_design)
    for when in (0.25, 0.5, 0.75, 0.9):
        got = float(np.interp(when, tau, ratio))
        # Measured (21 December 2026): seed 0 0.0845, 0.367, 0.770, 0.943 against
        # 0.08, 0.38, 0.765, 0.93, at most 0.013 off; seeds 1 and 2 at most 0.019
        # and 0.020 off. The bound, 1.5 times the largest of those, fails a
        # curve moved by a third of its value at a quarter of the reach.
        assert abs(got - measured(when)) <= 0.03, (when, got)
    # and monotonically, as hands mold (Santello & Soechting 1998)
    assert np.all(np.diff(ratio[tau < 1.0]) > -0.03)


def test_anticipation_moves_the_divergence_earlier_or_later(default_design):
    tau, ratio = between_grasps(default_design)
    at_half = {1.0: float(np.interp(0.5, tau, ratio))}
    for a in (0.0, 0.5, 2.0):
        tau, ratio = between_grasps(SimulationConfig(anticipation=a))
        at_half[a] = float(np.interp(0.5, tau, ratio))
        if a == 0.0:  # none before contact: what is left is the trials' noise
            assert np.all(ratio[tau < 1.0] < 0.1)
    # measured (seed 0): 0.04, 0.14, 0.37, 0.60
    assert at_half[0.0] < at_half[0.5] < at_half[1.0] < at_half[2.0]


def maximum_grip_aperture(config: SimulationConfig):
    """(object, grasp) -> mean (time of the MGA in the reach, MGA, aperture at contact), metres."""
    out = {}
    tau = reach_time(config.demo_frames)
    for _, grasp, obj, subject, traj in movements(0, config):
        ap = np.array([reach.aperture(a, subject.shape) for a in traj.angles])
        k = int(np.argmax(ap))
        out.setdefault((obj, grasp), []).append((tau[k], ap[k], ap[-1]))
    return {key: np.mean(v, axis=0) for key, v in out.items()}


def test_the_hand_opens_past_the_object_and_more_for_larger_ones(mga):
    for (obj, grasp), (when, size, contact) in mga.items():
        # measured (seed 0): 0.54-0.71 of the reach; 1.7-10 cm past contact
        assert 0.5 <= when <= 0.8, (obj, grasp, when)
        assert size > contact + 0.01, (obj, grasp, size, contact)
    # Within a grasp, the larger object gets the larger MGA.
    assert mga[("box", "precision")][1] > mga[("small_sphere", "precision")][1]
    assert mga[("large_sphere", "power")][1] > mga[("box", "power")][1]


@pytest.mark.xfail(strict=True, raises=AssertionError,
                   reason="this hand's thumb cannot make the grasps' MGAs differ as people's do "
                   "without bending the flexion curve (data/reach.py)")  # fmt: skip
def test_palm_opposition_opens_wider_and_later_than_pad_opposition(mga):
    power, precision = mga[("box", "power")], mga[("box", "precision")]
    assert power[1] > precision[1] and power[0] > precision[0]


def test_the_movements_are_the_recordings_own(tmp_path):
    config = SimulationConfig.tiny(write_masks=False)
    rec = load_recording(
        simulate(tmp_path / "rec", seed=3, config=config, workers=1, progress=False)
    )
    expected = [traj for _, _, _, _, traj in movements(3, config, kinds=("demo", "handle"))]
    motor = [
        read_motor(s) for s in rec.sequences if s.grasp and s.camera == "left"
    ]  # demonstrations' left eye, the learner's grasps
    assert len(motor) == len(expected)
    for got, traj in zip(motor, expected, strict=True):
        np.testing.assert_allclose(got, traj.angles[:, FLEX], atol=5e-4)


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        (dict(reach="early"), "reach must be one of human, late-closure, not 'early'"),
        (dict(anticipation=3.5), "anticipation must be in [0, 3], not 3.5"),
        (dict(anticipation=-0.1), "anticipation must be in [0, 3], not -0.1"),
        (dict(preshape_molding=0.5), "preshape_molding applies to reach late-closure only"),
        (
            dict(reach="late-closure", anticipation=0.5),
            "anticipation applies to reach human only",
        ),
    ],
)
def test_a_design_outside_the_reaches_is_refused(changes, message):
    with pytest.raises(ValueError) as err:
        SimulationConfig(**changes)
    assert str(err.value) == message


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--anticipation", "4"], "--anticipation must be in [0, 3], not 4"),
        (["--preshape-molding", "0.5"], "--preshape-molding applies to --reach late-closure only"),
        (["--reach", "late-closure", "--anticipation", "0.5"],
         "--anticipation applies to --reach human only"),
    ],
)  # fmt: skip
def test_simulate_refuses_a_reach_outside_its_range_and_writes_nothing(
    tmp_path, capsys, flags, message
):
    out = tmp_path / "rec"
    assert main(["simulate", str(out), *flags]) == 2
    assert capsys.readouterr().err.strip() == f"mirror simulate: {message}"
    assert not out.exists()


def test_simulate_names_the_reaches_it_knows(tmp_path, capsys):
    out = tmp_path / "rec"
    with pytest.raises(SystemExit) as code:
        main(["simulate", str(out), "--reach", "early"])
    assert code.value.code == 2
    assert "argument --reach: invalid choice: 'early' (choose from 'human', 'late-closure')" in (
        capsys.readouterr().err
    )
    assert not out.exists()


def test_an_object_drawn_behind_never_hides_the_hand():
    cam = look_at(np.array([0.0, 0.0, 0.05]), 0.0, 20.0, 0.5, 175.0, 96)
    hand = Scene()
    hand.capsules.append((np.array([0.0, -0.05, 0.05]), np.array([0.0, 0.05, 0.05]), 0.012,
                          (200.0, 150.0, 120.0), HAND))  # fmt: skip
    both = Scene(capsules=list(hand.capsules))
    # a box between the camera (at azimuth 0, on +x) and the finger
    both.boxes.append((np.array([0.1, 0.0, 0.05]), np.eye(3), np.array([0.02, 0.02, 0.03]),
                       (70.0, 120.0, 165.0), 3))  # fmt: skip
    bg = np.zeros((96, 96, 3))
    alone = (render(hand, cam, bg)[1] == HAND).sum()
    hidden = (render(both, cam, bg)[1] == HAND).sum()
    behind = (render(both, cam, bg, object_occludes=False)[1] == HAND).sum()
    assert hidden < alone - 20 and behind == alone


def _closure_one_at_a_time(grasp, subject, radius, noise):
    """`world.fit_closure` as halvings asked one posture at a time."""
    lo, hi = 0.0, 1.3
    for _ in range(18):
        mid = 0.5 * (lo + hi)
        post = clip_to_range(world.grasp_posture(grasp, mid, subject) + noise)
        geo = pose_hand(post, subject.shape)
        tips = geo.fingertips
        if grasp == "precision":
            width = np.linalg.norm(0.5 * (tips[1] + tips[2]) - tips[0])
            err = width - 2.0 * (radius + 0.8 * geo.capsule_r[-1])
        else:
            center = np.array([0.062 * subject.shape.scale, 0.0, geo.palm_radii[2] + radius])
            err = np.linalg.norm(tips[1:] - center, axis=-1).mean() - (radius + geo.capsule_r[4])
        lo, hi = (mid, hi) if err > 0 else (lo, mid)
    return clip_to_range(world.grasp_posture(grasp, 0.5 * (lo + hi), subject) + noise)


def test_closing_on_an_object_asks_every_closure_at_once_and_lands_where_one_at_a_time_does():
    """fit_closure poses the closures of five halvings in one call of the
    kinematics: the same posture, to the bit, as posing one at a time."""
    rng = np.random.default_rng(3)
    for i in range(12):
        subject = world.make_subject(rng, f"s{i}")
        noise = rng.normal(0.0, subject.noise_deg, len(world.GLOVE_CHANNELS))
        for grasp in world.GRASPS:
            radius = float(rng.uniform(0.015, 0.05))
            got = world.fit_closure(grasp, subject, radius, noise)
            assert np.array_equal(got, _closure_one_at_a_time(grasp, subject, radius, noise))


def test_the_apertures_amounts_are_solved_as_one_at_a_time():
    """reach._solve, on candidates at once, against its halvings one at a
    time, each posture posed alone and the apertures averaged as a list."""
    rng = np.random.default_rng(4)
    shape = world.make_subject(rng, "s").shape
    for _ in range(10):
        base = [clip_to_range(rng.uniform(0.0, 60.0, len(world.GLOVE_CHANNELS)))
                for _ in range(int(rng.integers(1, 3)))]  # fmt: skip
        widen = rng.uniform(-10.0, 30.0, len(world.GLOVE_CHANNELS))
        size = float(rng.uniform(0.03, 0.12))
        lo, hi = 0.0, 2.0
        for _ in range(10):
            x = 0.5 * (lo + hi)
            opened = np.mean([reach.aperture(clip_to_range(p + x * widen), shape) for p in base])
            lo, hi = (x, hi) if opened < size else (lo, x)
        got = reach._solve(
            lambda k, b=base, w=widen: [p + k * w for p in b], size, (0.0, 2.0), shape
        )
        assert got == 0.5 * (lo + hi)
