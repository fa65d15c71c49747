"""A sweep's recording tasks keep the raw features of what its fits will read."""

from dataclasses import replace

import pytest

from mirror_neurons.data.features import SegmentationConfig, extract_raw
from mirror_neurons.data.recording import load_recording, read_frames
from mirror_neurons.data.simulate import SimulationConfig
from mirror_neurons.inference import dataset
from mirror_neurons.reports.studies.experiments import (
    ALL_EXPERIMENTS,
    ALL_OBJECTS,
    FramesRead,
    ReproduceConfig,
    frames_read,
)
from mirror_neurons.reports.sweep.layout import OutLayout
from mirror_neurons.reports.sweep.tasks import assemble_task, simulate_part_task

#: Two objects, so that a fit of one object leaves the other's demonstrations unread.
SMALL = SimulationConfig(
    trials=(("box", 1), ("small_sphere", 1)), n_babble=6, demo_frames=4, babble_frames=4
)
VIEWS = ("v0", "v1", "v2", "v3", "v4")


def test_the_default_reproduce_reads_exp_iv_viewpoints_of_its_object_and_all_objects_once():
    """Every experiment reads `box` from v0-v4 and the learner's own
    sequences; the affordance study adds every object's v0-v4; appearance
    alone reads no own sequence; the estimator's reading is no segmentation."""
    config = ReproduceConfig()
    default = SegmentationConfig()
    assert frames_read(ALL_EXPERIMENTS, config, affordance=True) == FramesRead(
        (default,), frozenset({("box", v) for v in VIEWS} | {(ALL_OBJECTS, v) for v in VIEWS}), True
    )
    first = [e for e in ALL_EXPERIMENTS if e.name == "I"]
    assert frames_read(first, config, affordance=False) == FramesRead(
        (default,), frozenset({("box", "v0")}), False
    )
    landmarks = ReproduceConfig(overrides=(("landmarks", True),))
    assert frames_read(first, landmarks, affordance=False).readers == ()


def test_frames_read_says_which_rows_are_read():
    pairs = frozenset({("box", "v0"), (ALL_OBJECTS, "v1")})
    read = FramesRead((SegmentationConfig(),), pairs, True)
    rows = [
        ({"actor": "other", "object": "box", "viewpoint": "v0"}, True),
        ({"actor": "other", "object": "box", "viewpoint": "v2"}, False),
        ({"actor": "other", "object": "small_sphere", "viewpoint": "v0"}, False),
        ({"actor": "other", "object": "small_sphere", "viewpoint": "v1"}, True),
        ({"actor": "self", "object": "", "viewpoint": "v9"}, True),
    ]
    assert [read.reads(r) for r, _ in rows] == [want for _, want in rows]
    assert not FramesRead((), frozenset(), False).reads(rows[-1][0])


@pytest.mark.parametrize("frame_format", ["video", "png"])
def test_a_recordings_parts_keep_the_features_its_fits_read_and_no_fit_decodes_them(
    tmp_path, read_kept_features, frame_format
):
    """Two parts rendered and assembled as a sweep does: the store holds a
    file for each sequence `frames` names and no other, and a fit reading
    them there gets what it would compute of the decoded frames, decoding
    none."""
    design = replace(SMALL, frame_format=frame_format)
    cfg = SegmentationConfig()
    frames = FramesRead((cfg,), frozenset({("box", v) for v in VIEWS}), own=True)
    out = tmp_path / "out"
    parts = [simulate_part_task(str(out), 11, design, k, 2, frames) for k in range(2)]
    recording = load_recording(assemble_task(str(out), 11, design, *parts), check_frames=False)
    store = OutLayout(out).features
    read = [
        s
        for s in recording.sequences
        if s.actor == "self" or (s.object == "box" and s.viewpoint in VIEWS)
    ]
    assert 0 < len(read) < len(recording.sequences)
    assert {s.role for s in read} == {"demonstration", "self", "own"}
    assert set(store.iterdir()) == {dataset.stored_at(store, s, cfg) for s in read}

    truth = [extract_raw(read_frames(s), cfg, workers=1) for s in read]
    read_kept_features(store, read, cfg, truth, refuse="read_frames")


def test_a_recording_task_told_nothing_keeps_nothing(tmp_path):
    out = tmp_path / "out"
    parts = [simulate_part_task(str(out), 11, SMALL, k, 2) for k in range(2)]
    assemble_task(str(out), 11, SMALL, *parts)
    assert not OutLayout(out).features.exists()
