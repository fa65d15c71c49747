"""The pretrained hand-pose estimator's reading (`data.landmarks`): the
angles it gives on planted geometry, missing frames, the estimator itself on
a tiny recording (needs the `peers` extra: `make peers`, which CI runs), the
OpenCV it leaves in place, and the refusal without it."""

import importlib.metadata
import importlib.util

import numpy as np
import pytest

from mirror_neurons.data.hand import CHANNEL_INDEX, FLEXION_JOINTS, GLOVE_CHANNELS, pose_hand
from mirror_neurons.data.landmarks import (
    MISSING,
    EstimatorMissing,
    LandmarkConfig,
    estimator_installed,
    flexion_angles,
    landmark_features,
    read_landmarks,
    require_estimator,
)
from mirror_neurons.data.recording import load_recording, read_frames
from mirror_neurons.reports.cli import main

HAVE_ESTIMATOR = estimator_installed()
needs_estimator = pytest.mark.skipif(
    not HAVE_ESTIMATOR, reason="the hand-pose estimator is not installed (make peers installs it)"
)
FLEX = [CHANNEL_INDEX[j] for j in FLEXION_JOINTS]
#: The joints whose two bones turn in one plane about one axis in the
#: simulator's hand: there the angle between the bones is the flexion.
IN_PLANE = [j for j in FLEXION_JOINTS if not j.endswith("_mcp") or j == "thumb_mcp"]
IN_PLANE.remove("thumb_cmc")


def planted(angles: np.ndarray) -> np.ndarray:
    """The 21 landmarks of the simulator's hand in a pose (`data.hand.pose_hand`):
    the wrist at the hand frame's origin, each finger's joints and tip."""
    g = pose_hand(angles)
    a, b = g.capsule_a, g.capsule_b
    points = [np.zeros(3), a[0], a[1], a[2], b[2]]
    for finger in range(4):
        s = 3 + 3 * finger
        points += [a[s], a[s + 1], a[s + 2], b[s + 2]]
    return np.stack(points)


def test_planted_flexion_gives_the_known_angles():
    """Flexion alone (every other channel at rest), 0 to 80 degrees at
    random: the angle between consecutive bones is the glove's flexion to
    1e-5 degrees where the two bones turn in one plane (PIP, DIP, the
    thumb's MCP and IP); at the fingers' MCP and the thumb's CMC the
    metacarpal is not in line with its finger at rest, and the angles are
    off by at most that rest angle (measured: at most 18.7 degrees, the
    thumb's CMC), which is what a user of the estimator reads."""
    rng = np.random.default_rng(0)
    rest = flexion_angles(planted(np.zeros(len(GLOVE_CHANNELS))))
    for _ in range(100):
        pose = np.zeros(len(GLOVE_CHANNELS))
        pose[FLEX] = rng.uniform(0.0, 80.0, len(FLEX))
        error = flexion_angles(planted(pose)) - pose[FLEX]
        for k, joint in enumerate(FLEXION_JOINTS):
            if joint in IN_PLANE:
                assert abs(error[k]) < 1e-5, joint
            else:
                assert abs(error[k]) <= rest[k] + 1e-6, joint
    assert max(rest) < 19.0 and all(rest[FLEXION_JOINTS.index(j)] < 1e-5 for j in IN_PLANE)


def test_a_frame_without_a_hand_is_missing_not_zero():
    lm = np.stack([planted(np.zeros(len(GLOVE_CHANNELS))), np.full((21, 3), np.nan)])
    angles = flexion_angles(lm)
    assert np.isfinite(angles[0]).all() and np.isnan(angles[1]).all()


def test_without_the_estimator_a_route_that_needs_it_is_refused_in_one_line(
    tiny_recording, tmp_path, capsys, monkeypatch
):
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None)
    with pytest.raises(EstimatorMissing, match="make peers"):
        require_estimator()
    out = tmp_path / "m"
    argv = ["fit", str(tiny_recording), "--out", str(out), "--preset", "peer-landmarks"]
    assert main(argv) == 2
    assert capsys.readouterr().err == f"mirror fit: {MISSING}\n"
    assert not out.exists()


@needs_estimator
def test_the_estimator_reads_a_tiny_recording_and_keeps_its_reading(
    tiny_recording, tmp_path, monkeypatch
):
    """On the last frames of a few demonstrations: hands are found in some
    frames, their angles are finite and within [0, 180]; a blank frame is
    missing; a second reading comes from the cache on disk, the same."""
    monkeypatch.setenv("MIRROR_LANDMARK_CACHE", str(tmp_path / "cache"))
    seqs = load_recording(tiny_recording).select(role="demonstration")[:4]
    frames = np.concatenate([read_frames(s)[-3:] for s in seqs])
    frames = np.concatenate([frames, np.zeros_like(frames[:1])])
    values, found = landmark_features(frames, LandmarkConfig(), source=tmp_path, stamp=(1,))
    assert values.shape == (len(frames), 15) and found.shape == (len(frames),)
    assert found.any() and not found[-1]
    assert np.isnan(values[~found]).all()
    assert np.isfinite(values[found]).all() and (values[found] >= 0).all()
    assert (values[found] <= 180).all()
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 1
    again, scores = read_landmarks(frames, LandmarkConfig(), source=tmp_path, stamp=(1,))
    np.testing.assert_array_equal(flexion_angles(again).astype(np.float32), values)
    assert (scores[found] > 0).all() and (scores[~found] == 0).all()


@needs_estimator
def test_the_estimator_leaves_opencv_headless_as_cv2():
    """`make peers` installs MediaPipe without its opencv-contrib-python:
    `cv2` is opencv-python-headless's, and contrib is not installed."""
    import cv2

    owners = importlib.metadata.packages_distributions()["cv2"]
    assert owners == ["opencv-python-headless"], owners
    assert cv2.__version__ == importlib.metadata.version("opencv-python-headless").rsplit(".", 1)[0]
    with pytest.raises(importlib.metadata.PackageNotFoundError):
        importlib.metadata.version("opencv-contrib-python")
