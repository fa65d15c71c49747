"""The recording reader accepts what `simulate` writes and refuses every
malformed case of `data/FORMAT.md` with a message naming the file,
the row and the rule."""

import csv
import dataclasses
import shutil

import cv2
import numpy as np
import pytest

from mirror_neurons.data.hand import FLEXION_JOINTS
from mirror_neurons.data.recording import (
    SELF_OBSERVATION,
    RecordingError,
    join_recordings,
    load_recording,
    read_frames,
    read_motor,
    read_motor_table,
    summarize,
)
from mirror_neurons.inference.dataset import select_training, trial_key, trial_of


def test_reads_what_simulate_writes(tiny_recording):
    rec = load_recording(tiny_recording)
    seq = rec.sequences[0]
    frames = read_frames(seq)
    assert frames.shape == (seq.n_frames, 128, 128, 3) and frames.dtype == np.uint8
    assert read_motor(seq).shape == (seq.n_frames, 15)
    assert seq.metadata.keys() == {"azimuth", "elevation"}  # unknown columns kept


@pytest.fixture
def small(tmp_path, tiny_recording):
    """A two-sequence copy of the tiny recording, to break in each test."""
    root = tmp_path / "rec"
    rec = load_recording(tiny_recording)
    seqs = [rec.sequences[0], rec.select(role="self")[0]]
    rows = []
    for s in seqs:
        rel_frames = s.frames.relative_to(tiny_recording)
        rel_motor = s.motor.relative_to(tiny_recording)
        shutil.copytree(s.frames, root / rel_frames)
        (root / rel_motor).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(s.motor, root / rel_motor)
        rows.append(
            {
                "sequence": s.sequence,
                "frames": str(rel_frames),
                "motor": str(rel_motor),
                "grasp": s.grasp or "",
                "object": s.object or "",
                "viewpoint": s.viewpoint,
                "camera": s.camera or "",
                "subject": s.subject or "",
            }
        )
    write_manifest(root, rows)
    load_recording(root)  # the copy itself is valid
    return root, rows


def write_manifest(root, rows, header=None):
    header = header or list(rows[0].keys())
    with open(root / "manifest.csv", "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=header, extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)


def refused(root, pattern):
    with pytest.raises(RecordingError, match=pattern):
        load_recording(root)


def test_missing_manifest(tmp_path):
    (tmp_path / "r").mkdir()
    refused(tmp_path / "r", r"r/manifest.csv: missing \(a recording needs a manifest.csv\)")


def test_missing_required_column(small):
    root, rows = small
    write_manifest(root, rows, header=["sequence", "frames", "motor"])
    refused(root, r"manifest.csv: header lacks required column 'viewpoint'")


def test_missing_sequence(small):
    root, rows = small
    rows[1]["sequence"] = ""
    write_manifest(root, rows)
    refused(root, r"manifest.csv: row 2: 'sequence' is empty")


def test_duplicated_sequence(small):
    root, rows = small
    rows[1]["sequence"] = rows[0]["sequence"]
    write_manifest(root, rows)
    refused(root, rf"manifest.csv: row 2: sequence '{rows[0]['sequence']}' duplicates row 1")


def test_sequence_with_slash(small):
    root, rows = small
    rows[0]["sequence"] = "a/b"
    write_manifest(root, rows)
    refused(root, r"manifest.csv: row 1: sequence 'a/b' contains '/'")


def test_path_that_does_not_exist(small):
    root, rows = small
    rows[1]["frames"] = "frames/nowhere"
    write_manifest(root, rows)
    refused(root, r"manifest.csv: row 2: frames path 'frames/nowhere' does not exist")


def test_absolute_path(small, tmp_path):
    root, rows = small
    rows[0]["frames"] = str(root / rows[0]["frames"])
    write_manifest(root, rows)
    refused(root, r"row 1: frames path '.*' leaves the recording \(absolute path\)")


def test_path_through_dotdot(small):
    root, rows = small
    rows[0]["motor"] = "../rec/" + rows[0]["motor"]
    write_manifest(root, rows)
    refused(root, r"row 1: motor path '\.\./rec/.*' leaves the recording \(through '\.\.'\)")


def test_link_leaving_the_recording(small, tmp_path):
    root, rows = small
    outside = tmp_path / "outside"
    shutil.copytree(root / rows[0]["frames"], outside)
    (root / "frames" / "link").symlink_to(outside)
    rows[0]["frames"] = "frames/link"
    write_manifest(root, rows)
    refused(root, r"row 1: frames path 'frames/link' leaves the recording \(link outside\)")


def test_a_folder_link_leaving_the_recording(small, tmp_path):
    # The file is no link, but the folder it is in leads outside.
    root, rows = small
    motor = root / rows[0]["motor"]
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    shutil.copy(motor, outside / motor.name)
    (root / "away").symlink_to(outside)
    rows[0]["motor"] = f"away/{motor.name}"
    write_manifest(root, rows)
    refused(root, rf"row 1: motor path 'away/{motor.name}' leaves the recording \(link outside\)")


def test_links_that_stay_inside_the_recording_are_read(small):
    root, rows = small
    motor = root / rows[0]["motor"]
    (root / "also").symlink_to(root / "motor")  # a folder link
    (root / "motor" / "same.csv").symlink_to(motor)  # a file link
    rows[0]["motor"] = f"also/{motor.name}"
    rows[1]["motor"] = "motor/same.csv"
    write_manifest(root, rows)
    rec = load_recording(root)
    np.testing.assert_array_equal(read_motor(rec.sequences[0]), read_motor(rec.sequences[1]))


def test_a_motor_file_written_again_is_read_again(small):
    # Motor tables are kept once parsed; a file written since is parsed anew.
    root, rows = small
    seq = load_recording(root).sequences[0]
    first = read_motor(seq)
    header, table = read_motor_table(seq.motor, "test")
    with pytest.raises(ValueError, match="read-only"):
        table[0, 0] = 1.0
    lines = seq.motor.read_text().splitlines()
    cells = lines[1].split(",")
    cells[header.index(FLEXION_JOINTS[0])] = "12.5"
    seq.motor.write_text("\n".join([lines[0], ",".join(cells), *lines[2:]]) + "\n")
    again = read_motor(load_recording(root).sequences[0])
    assert again[0, 0] == 12.5 and first[0, 0] != 12.5
    np.testing.assert_array_equal(again[1:], first[1:])


def test_unreadable_image(small):
    root, rows = small
    (root / rows[1]["frames"] / "002.png").write_bytes(b"not a png at all")
    write_manifest(root, rows)
    refused(root, r"002.png: .*row 2: unreadable image")


def test_non_colour_image(small):
    root, rows = small
    path = root / rows[0]["frames"] / "001.png"
    cv2.imwrite(str(path), cv2.imread(str(path), cv2.IMREAD_GRAYSCALE))
    refused(root, r"001.png: .*row 1: image is not 3-channel colour \(1 channel\(s\)\)")


def test_frames_of_mixed_size(small):
    root, rows = small
    path = root / rows[0]["frames"] / "003.png"
    cv2.imwrite(str(path), np.zeros((96, 128, 3), np.uint8))
    refused(
        root,
        r"003.png: .*row 1: frame size 128x96 differs from the sequence's first frame "
        r"128x128 \(frames of mixed size\)",
    )


def test_frames_below_minimum_size(small):
    root, rows = small
    folder = root / rows[0]["frames"]
    for f in folder.iterdir():
        cv2.imwrite(str(f), np.zeros((32, 48, 3), np.uint8))
    refused(root, r"row 1: frame size 48x32 is below the minimum 64x64")


def test_not_images_nor_video(small):
    root, rows = small
    rows[0]["frames"] = rows[0]["motor"]
    write_manifest(root, rows)
    refused(root, r"row 1: frames '.*\.csv' is neither a folder of images nor a \.mp4/\.avi video")


def _edit_motor(root, rel, edit):
    path = root / rel
    lines = path.read_text().splitlines()
    path.write_text("\n".join(edit(lines)) + "\n")
    return path


def test_motor_row_count_differs_from_frames(small):
    root, rows = small
    _edit_motor(root, rows[0]["motor"], lambda l: l[:-1])
    n = len(list((root / rows[0]["frames"]).iterdir()))
    refused(
        root,
        rf"\.csv: row 1: motor file has {n - 1} rows of angles but the sequence has {n} "
        r"frames",
    )


def test_motor_lacks_a_joint(small):
    root, rows = small

    def drop(lines):
        cells = [line.split(",") for line in lines]
        k = cells[0].index("ring_pip")
        return [",".join(c[:k] + c[k + 1 :]) for c in cells]

    _edit_motor(root, rows[1]["motor"], drop)
    refused(root, r"\.csv: row 2: motor file lacks joint column\(s\) ring_pip")


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("abc", "'abc' is not a number"),
        ("nan", "value is NaN"),
        ("inf", "value is infinite"),
        ("-Infinity", "value is infinite"),
    ],
)
def test_motor_bad_value(small, value, message):
    root, rows = small

    def poison(lines):
        cells = [line.split(",") for line in lines]
        k = cells[0].index("index_mcp")
        cells[3][k] = value
        return [",".join(c) for c in cells]

    _edit_motor(root, rows[0]["motor"], poison)
    refused(root, rf"\.csv: row 1: line 4, column index_mcp: {message}")


def test_empty_viewpoint(small):
    root, rows = small
    rows[0]["viewpoint"] = ""
    write_manifest(root, rows)
    refused(root, r"manifest.csv: row 1: 'viewpoint' is empty")


def test_row_with_wrong_field_count(small):
    root, rows = small
    with open(root / "manifest.csv", "a") as fh:
        fh.write("extra,frames/x\n")
    refused(root, r"manifest.csv: row 3: has 2 fields, the header has 8")


def test_video_frames_are_read(small):
    root, rows = small
    frames = read_frames(load_recording(root).sequences[0])
    path = root / "video.avi"
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 15, (128, 128))
    if not writer.isOpened():
        pytest.skip("this OpenCV build cannot write MJPG .avi")
    for f in frames:
        writer.write(f)
    writer.release()
    rows[0]["frames"] = "video.avi"
    write_manifest(root, rows)
    seq = load_recording(root).sequences[0]
    video = read_frames(seq)
    assert video.shape == frames.shape
    assert np.abs(video.astype(int) - frames).mean() < 8.0  # lossy, but the same frames


def test_object_none_is_empty_and_columns_are_free_order(small):
    root, rows = small
    rows[0]["object"] = "none"
    header = list(reversed(list(rows[0].keys()))) + ["lab_note"]
    for r in rows:
        r["lab_note"] = "kept"
    write_manifest(root, rows, header=header)
    rec = load_recording(root)
    assert rec.sequences[0].object is None
    assert rec.sequences[0].metadata == {"lab_note": "kept"}
    assert FLEXION_JOINTS[0] == "thumb_cmc"


def test_the_actor_column_marks_the_learners_own_grasps(small):
    # Format 1.1: actor=self with a glove and a grasp is the learner's own
    # grasp; it teaches the map from every viewpoint, as self-observation
    # does, and is no demonstration of others (which --viewpoints selects).
    root, rows = small
    demo = dict(rows[0], sequence="own-0", actor="self")
    rows = [dict(r, actor="") for r in rows] + [demo]
    rows[1]["actor"] = "self"  # the babbling row, declared as the learner's
    write_manifest(root, rows)
    rec = load_recording(root)
    assert [s.actor for s in rec.sequences] == ["other", "self", "self"]
    assert [s.role for s in rec.sequences] == ["demonstration", "self", "own"]
    assert [s.sequence for s in rec.select(role=SELF_OBSERVATION)] == [rows[1]["sequence"], "own-0"]
    selfs, demos = select_training(rec, viewpoints=(rows[0]["viewpoint"],))
    assert [s.sequence for s in demos] == [rows[0]["sequence"]]
    assert [s.sequence for s in selfs] == [rows[1]["sequence"], "own-0"]
    assert "actor" not in rec.sequences[0].metadata
    assert summarize(rec)["by_role"] == {"demonstration": 1, "own": 1, "self": 1}


def test_a_version_1_recording_reads_as_before(small):
    # No actor column: everyone is "other", and the roles are version 1's.
    root, rows = small
    assert "actor" not in rows[0]
    rec = load_recording(root, check_frames=False)
    assert {s.actor for s in rec.sequences} == {"other"}
    assert {s.role for s in rec.sequences} == {"demonstration", "self"}


@pytest.mark.parametrize(
    "actor, motor, message",
    [
        ("me", True, r"row 1: 'actor' is 'me'; it must be 'self', 'other' or empty"),
        ("self", False, r"row 1: actor=self without a motor file \(the learner always feels "
                        r"its own hand\)"),
    ],
)  # fmt: skip
def test_an_actor_column_that_contradicts_itself_is_refused(small, actor, motor, message):
    root, rows = small
    rows[0]["actor"], rows[1]["actor"] = actor, ""
    if not motor:
        rows[0]["motor"] = ""
    write_manifest(root, rows)
    refused(root, rf"manifest.csv: {message}")


def test_a_fit_reads_a_recording_with_and_without_its_actor_column_alike(tiny_recording, tmp_path):
    # Simulator 5 marks the learner's rows actor=self and names the grasp of
    # its handling; erased back to version 1 (no column, no grasp on the
    # learner's rows), the fit's model data are the same arrays.
    import jax
    from fits import QUICK

    from mirror_neurons.inference.prepare import prepare
    from mirror_neurons.inference.settings import FitConfig

    bare = shutil.copytree(tiny_recording, tmp_path / "v1")
    with open(tiny_recording / "manifest.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert {r["actor"] for r in rows} == {"self", "other"}
    assert any(r["actor"] == "self" and r["grasp"] for r in rows)
    header = [c for c in rows[0] if c != "actor"]
    write_manifest(bare, [dict(r, grasp="" if r["actor"] == "self" else r["grasp"]) for r in rows],
                   header=header)  # fmt: skip
    config = FitConfig().replace(**QUICK | {"n_components": 1}, viewpoints=("v0",))
    key = jax.random.PRNGKey(0)
    new = prepare(load_recording(tiny_recording), config, key=key, progress=False).data
    old = prepare(load_recording(bare), config, key=key, progress=False).data
    for name, a in new._asdict().items():
        b = getattr(old, name)
        assert (a is None) == (b is None), name
        if a is not None:
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=name)


def test_recordings_read_as_one_keep_each_ones_sequences_and_refuse_shared_names(small, tmp_path):
    root, rows = small
    other = tmp_path / "other"
    shutil.copytree(root, other)
    renamed = [dict(r, sequence=f"test-{r['sequence']}") for r in rows]
    write_manifest(other, renamed)
    a, b = load_recording(root), load_recording(other)
    assert join_recordings([a]) is a
    joined = join_recordings([a, b])
    assert joined.root == a.root
    assert [s.sequence for s in joined.sequences] == [r["sequence"] for r in rows + renamed]
    assert joined.sequences[2].frames == b.sequences[0].frames  # read where it is
    with pytest.raises(RecordingError) as err:
        join_recordings([a, load_recording(root)])
    assert str(err.value) == (
        f"{root}: sequence {rows[0]['sequence']} is also in {root}; recordings read together "
        "must not share sequence names"
    )
    # A trial column names trials within its recording: the same name in two
    # recordings is two trials.
    write_manifest(root, [dict(r, trial="t1") for r in rows], header=[*rows[0], "trial"])
    write_manifest(other, [dict(r, trial="t1") for r in renamed], header=[*rows[0], "trial"])
    joined = join_recordings([load_recording(root), load_recording(other)])
    keys = [trial_key(s) for s in joined.sequences]
    assert keys == [f"trial {root}:t1"] * 2 + [f"trial {other}:t1"] * 2


def test_a_trial_column_names_the_trial_and_camera_suffixes_are_read_either_way(small):
    root, rows = small
    seq = load_recording(root).sequences[0]
    assert seq.camera == "left" and seq.sequence.endswith("-left")
    assert trial_of(seq) == seq.sequence[: -len("-left")]
    underscored = dataclasses.replace(seq, sequence=seq.sequence[: -len("-left")] + "_left")
    assert trial_of(underscored) == trial_of(seq)
    assert trial_of(dataclasses.replace(seq, camera=None)) == seq.sequence
    # Each eye its own glove file, one trial column: the column decides.
    write_manifest(root, [dict(r, trial="t7") for r in rows], header=[*rows[0], "trial"])
    both = load_recording(root).sequences
    assert [trial_of(s) for s in both] == ["t7", "t7"]
    assert [trial_key(s) for s in both] == ["trial t7", "trial t7"]
    assert both[0].motor != both[1].motor
