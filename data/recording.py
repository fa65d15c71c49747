# Longer than 400 lines: the recording format's every rule, each refused with the file and the rule.
"""Reads and validates recordings in the format of `data/FORMAT.md`.

`load_recording` checks the whole recording up front and raises
`RecordingError` on the first violation, naming the file, the manifest row
(1-based, the header not counted) and the rule broken. Nothing is silently
dropped: a recording either loads whole or not at all.
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field, replace
from pathlib import Path, PurePosixPath

import cv2
import numpy as np

from mirror_neurons.data.hand import FLEXION_JOINTS
from mirror_neurons.data.support.validate import folder_with

REQUIRED_COLUMNS = ("sequence", "frames", "viewpoint")
KNOWN_COLUMNS = REQUIRED_COLUMNS + ("motor", "grasp", "object", "camera", "subject", "actor")
#: Values of the `actor` column (format 1.1); empty means "other".
ACTORS = ("self", "other")
#: The roles whose rows teach the visuo-motor map, from every viewpoint: the
#: learner's self-observation and its own labelled grasps.
SELF_OBSERVATION = ("self", "own")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
VIDEO_SUFFIXES = (".mp4", ".avi")
MIN_SIZE = 64


class RecordingError(ValueError):
    """A recording breaks the format; the message names file, row and rule."""


@dataclass(frozen=True)
class SequenceInfo:
    """One manifest row.

    - `frames`: absolute path of the image folder or video.
    - `motor`: absolute path of the joint-angle CSV, or `None` (no glove).
    - `grasp`, `object`: labels, or `None` where empty (`object` "none" is `None`).
    - `n_frames`, `size`: frame count and `(height, width)`, from validation.
    - `metadata`: the unknown columns, kept verbatim.
    - `actor`: `"self"` (the learner's own movement) or `"other"` (someone
      it watches; also an empty or missing `actor` column).
    """

    sequence: str
    row: int
    frames: Path
    motor: Path | None
    grasp: str | None
    object: str | None
    viewpoint: str
    camera: str | None
    subject: str | None
    n_frames: int
    size: tuple[int, int]
    metadata: dict = field(default_factory=dict)
    actor: str = "other"

    @property
    def role(self) -> str:
        """`"demonstration"` (someone else's grasp, its type known), `"own"`
        (the learner's own grasp: `actor=self`, a glove and a grasp),
        `"self"` (a glove, no grasp: babbling or handling) or `"observation"`."""
        if self.grasp is not None:
            return "own" if self.actor == "self" else "demonstration"
        return "self" if self.motor is not None else "observation"


@dataclass(frozen=True)
class Recording:
    """A validated recording: its folder and its sequences in manifest order."""

    root: Path
    sequences: tuple[SequenceInfo, ...]

    def __len__(self) -> int:
        return len(self.sequences)

    def __getitem__(self, name: str) -> SequenceInfo:
        for s in self.sequences:
            if s.sequence == name:
                return s
        raise KeyError(name)

    def select(
        self, role: str | tuple[str, ...] | None = None, viewpoints=None, **labels
    ) -> list[SequenceInfo]:
        """Sequences with the given role (or any of a tuple of roles, such as
        `SELF_OBSERVATION`), viewpoint set and label values, in manifest order."""
        roles = (role,) if isinstance(role, str) else role
        out = []
        for s in self.sequences:
            if roles is not None and s.role not in roles:
                continue
            if viewpoints is not None and s.viewpoint not in viewpoints:
                continue
            if all(getattr(s, k) == v for k, v in labels.items()):
                out.append(s)
        return out


class _Resolver:
    """Resolves a manifest's relative paths inside `root`, refusing any that
    leaves it: each folder's real path is found once, and a file's is its
    folder's unless the file itself is a link."""

    def __init__(self, root: Path):
        self.root = root
        self._inside = os.path.join(os.path.realpath(root), "")
        self._folders: dict[str, str] = {}

    def _within(self, path: Path) -> bool:
        text = os.fspath(path)
        if os.path.islink(text):
            real = os.path.realpath(text)
        else:
            folder, name = os.path.split(text)
            known = self._folders.get(folder)
            if known is None:
                known = self._folders[folder] = os.path.realpath(folder)
            real = os.path.join(known, name)
        return os.path.join(real, "").startswith(self._inside)

    def __call__(self, rel: str, column: str, where: str) -> Path:
        if rel.strip() == "":
            raise RecordingError(f"{where}: '{column}' is empty")
        pure = PurePosixPath(rel.replace("\\", "/"))
        if pure.is_absolute() or Path(rel).is_absolute():
            raise RecordingError(
                f"{where}: {column} path '{rel}' leaves the recording (absolute path)"
            )
        if ".." in pure.parts:
            raise RecordingError(
                f"{where}: {column} path '{rel}' leaves the recording (through '..')"
            )
        path = self.root / pure
        if not path.exists():
            raise RecordingError(f"{where}: {column} path '{rel}' does not exist")
        if not self._within(path):
            raise RecordingError(
                f"{where}: {column} path '{rel}' leaves the recording (link outside)"
            )
        return path


def frame_files(folder: Path) -> list[Path]:
    """Image files of a frame folder, in lexicographic file-name order."""
    return sorted(
        (p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES and p.is_file()),
        key=lambda p: p.name,
    )


def _check_image(img: np.ndarray | None, path: Path, where: str) -> tuple[int, int]:
    if img is None:
        raise RecordingError(f"{path}: {where}: unreadable image")
    if img.dtype != np.uint8:
        raise RecordingError(f"{path}: {where}: image is not 8-bit (dtype {img.dtype})")
    channels = 1 if img.ndim == 2 else img.shape[2]
    if channels != 3:
        raise RecordingError(
            f"{path}: {where}: image is not 3-channel colour ({channels} channel(s))"
        )
    h, w = img.shape[:2]
    if h < MIN_SIZE or w < MIN_SIZE:
        raise RecordingError(f"{path}: {where}: frame size {w}x{h} is below the minimum 64x64")
    return h, w


def _read_video(path: Path, where: str) -> list[np.ndarray]:
    cap = cv2.VideoCapture(str(path))
    frames = []
    try:
        if not cap.isOpened():
            raise RecordingError(f"{path}: {where}: unreadable video")
        while True:
            ok, img = cap.read()
            if not ok:
                break
            frames.append(img)
    finally:
        cap.release()
    if not frames:
        raise RecordingError(f"{path}: {where}: video holds no readable frames")
    return frames


def _check_frames_kind(path: Path, rel: str, where: str) -> None:
    if not (path.is_dir() or path.suffix.lower() in VIDEO_SUFFIXES):
        raise RecordingError(
            f"{where}: frames '{rel}' is neither a folder of images nor a .mp4/.avi video"
        )


def _scan_frames(path: Path, rel: str, where: str) -> tuple[int, tuple[int, int]]:
    """Validates every frame of a sequence -> (count, (height, width))."""
    if path.is_dir():
        files = frame_files(path)
        if not files:
            raise RecordingError(f"{where}: frames folder '{rel}' holds no .png/.jpg/.jpeg images")
        images = ((f, cv2.imread(str(f), cv2.IMREAD_UNCHANGED)) for f in files)
    else:
        images = ((path, img) for img in _read_video(path, where))
    size, n = None, 0
    for f, img in images:
        hw = _check_image(img, f, where)
        if size is None:
            size = hw
        elif hw != size:
            raise RecordingError(
                f"{f}: {where}: frame size {hw[1]}x{hw[0]} differs from the sequence's "
                f"first frame {size[1]}x{size[0]} (frames of mixed size)"
            )
        n += 1
    return n, size


def read_frames(seq: SequenceInfo) -> np.ndarray:
    """All frames of a sequence, `(T, H, W, 3)` uint8, BGR (OpenCV order)."""
    return frames_at(seq.frames, f"sequence '{seq.sequence}'")


def frames_at(path: Path, where: str = "frames") -> np.ndarray:
    """All frames of a folder of images or of a video, as `read_frames`."""
    if path.is_dir():
        return np.stack([cv2.imread(str(f), cv2.IMREAD_COLOR) for f in frame_files(path)])
    return np.stack(_read_video(path, where))


def _read_csv(path: Path, what: str) -> list[list[str]]:
    """All rows of a UTF-8 CSV (a byte-order mark is allowed); refuses an empty one."""
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except UnicodeDecodeError as err:
        raise RecordingError(f"{what} is not UTF-8 ({err.reason})") from None
    if not rows:
        raise RecordingError(f"{what} is empty (needs a header row)")
    return rows


#: Motor tables read in this process, by path and the file's size and times
#: (a file written again is read again); their arrays are read-only.
_MOTOR_TABLES: dict[tuple, tuple[list[str], np.ndarray]] = {}
_MOTOR_TABLES_KEPT = 50_000


def read_motor_table(path: Path, where: str) -> tuple[list[str], np.ndarray]:
    """A motor CSV -> (column names, `(rows, columns)` float array, read-only),
    validated; a file read before in this process, unchanged, is not parsed
    again."""
    st = os.stat(path)
    key = (os.fspath(path), st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
    kept = _MOTOR_TABLES.get(key)
    if kept is None:
        header, values = _parse_motor_table(path, where)
        values.flags.writeable = False
        if len(_MOTOR_TABLES) >= _MOTOR_TABLES_KEPT:
            _MOTOR_TABLES.clear()
        kept = _MOTOR_TABLES[key] = (header, values)
    return list(kept[0]), kept[1]


def _parse_motor_table(path: Path, where: str) -> tuple[list[str], np.ndarray]:
    rows = _read_csv(path, f"{path}: {where}: motor file")
    header = [h.strip() for h in rows[0]]
    missing = [j for j in FLEXION_JOINTS if j not in header]
    if missing:
        raise RecordingError(
            f"{path}: {where}: motor file lacks joint column(s) {', '.join(missing)}"
        )
    body = rows[1:]
    if all(len(row) == len(header) for row in body):
        try:  # every cell at once (numpy parses a cell as `float` does)
            values = np.array(body, dtype=float).reshape(len(body), len(header))
        except ValueError:
            values = None
        if values is not None and np.isfinite(values).all():
            return header, values
    # a cell refused: cell by cell, to name the first
    values = np.empty((len(body), len(header)))
    for i, row in enumerate(body, start=2):
        if len(row) != len(header):
            raise RecordingError(
                f"{path}: {where}: line {i} has {len(row)} fields, the header has {len(header)}"
            )
        for j, (name, cell) in enumerate(zip(header, row, strict=True)):
            try:
                x = float(cell)
            except ValueError:
                raise RecordingError(
                    f"{path}: {where}: line {i}, column {name}: '{cell}' is not a number"
                ) from None
            if math.isnan(x) or math.isinf(x):
                kind = "NaN" if math.isnan(x) else "infinite"
                raise RecordingError(f"{path}: {where}: line {i}, column {name}: value is {kind}")
            values[i - 2, j] = x
    return header, values


def read_motor(seq: SequenceInfo, joints=FLEXION_JOINTS) -> np.ndarray:
    """Joint angles of a sequence, `(T, len(joints))` degrees; `joints` selects columns."""
    if seq.motor is None:
        raise ValueError(f"sequence '{seq.sequence}' has no motor file")
    header, values = read_motor_table(seq.motor, f"sequence '{seq.sequence}'")
    missing = [j for j in joints if j not in header]
    if missing:
        raise RecordingError(f"{seq.motor}: motor file lacks column(s) {', '.join(missing)}")
    return values[:, [header.index(j) for j in joints]]


def _label(value: str | None, none_word: bool = False) -> str | None:
    v = (value or "").strip()
    if v == "" or (none_word and v.lower() == "none"):
        return None
    return v


def load_recording(root: str | Path, check_frames: bool = True) -> Recording:
    """Loads and validates a recording.

    **Arguments:**

    - `root`: the recording folder (holding `manifest.csv`).
    - `check_frames`: decode every frame to check it (the spec's full check);
      `False` checks the manifest and motor files only and leaves frame
      counts and sizes unknown (`-1`).

    **Raises:** `RecordingError` on the first violation.
    """
    root = Path(root)
    manifest = folder_with(
        root,
        "manifest.csv",
        RecordingError,
        "not a folder (a recording is a folder with a manifest.csv)",
        "missing (a recording needs a manifest.csv)",
    )
    rows = _read_csv(manifest, str(manifest))
    header = [h.strip() for h in rows[0]]
    for col in REQUIRED_COLUMNS:
        if col not in header:
            raise RecordingError(f"{manifest}: header lacks required column '{col}'")
    dup = {c for c in header if header.count(c) > 1}
    if dup:
        raise RecordingError(f"{manifest}: header repeats column(s) {', '.join(sorted(dup))}")
    if len(rows) == 1:
        raise RecordingError(f"{manifest}: holds no sequences (only a header)")

    seen: dict[str, int] = {}
    sequences = []
    resolve = _Resolver(root)
    for n, raw in enumerate(rows[1:], start=1):
        where = f"{manifest}: row {n}"
        if len(raw) != len(header):
            raise RecordingError(f"{where}: has {len(raw)} fields, the header has {len(header)}")
        rec = dict(zip(header, (c.strip() for c in raw), strict=True))
        name = rec["sequence"]
        if name == "":
            raise RecordingError(f"{where}: 'sequence' is empty")
        if "/" in name:
            raise RecordingError(f"{where}: sequence '{name}' contains '/'")
        if name in seen:
            raise RecordingError(f"{where}: sequence '{name}' duplicates row {seen[name]}")
        seen[name] = n
        if rec["viewpoint"] == "":
            raise RecordingError(f"{where}: 'viewpoint' is empty")
        frames = resolve(rec["frames"], "frames", where)
        _check_frames_kind(frames, rec["frames"], where)
        n_frames, size = (-1, (-1, -1))
        if check_frames:
            n_frames, size = _scan_frames(frames, rec["frames"], where)
        actor = rec.get("actor", "") or "other"
        if actor not in ACTORS:
            raise RecordingError(
                f"{where}: 'actor' is '{actor}'; it must be 'self', 'other' or empty"
            )
        if actor == "self" and not rec.get("motor", ""):
            raise RecordingError(
                f"{where}: actor=self without a motor file (the learner always feels its own hand)"
            )
        motor = None
        if rec.get("motor", ""):
            motor = resolve(rec["motor"], "motor", where)
            _, values = read_motor_table(motor, f"row {n}")
            if check_frames and len(values) != n_frames:
                raise RecordingError(
                    f"{motor}: row {n}: motor file has {len(values)} rows of angles but the "
                    f"sequence has {n_frames} frames"
                )
        sequences.append(
            SequenceInfo(
                sequence=name,
                row=n,
                frames=frames,
                motor=motor,
                grasp=_label(rec.get("grasp")),
                object=_label(rec.get("object"), none_word=True),
                viewpoint=rec["viewpoint"],
                camera=_label(rec.get("camera")),
                subject=_label(rec.get("subject")),
                n_frames=n_frames,
                size=size,
                metadata={k: v for k, v in rec.items() if k not in KNOWN_COLUMNS},
                actor=actor,
            )
        )
    return Recording(root, tuple(sequences))


def join_recordings(recordings: list[Recording]) -> Recording:
    """Recordings read as one: the sequences of each in turn, under the
    first one's folder (a learner's recording and a test recording of the
    same people, say, each kept where it is). A `trial` column names trials
    within its own recording, so each is qualified by its recording's
    folder (`FOLDER:TRIAL`); one recording is returned as it is.

    **Raises:** `RecordingError` naming both folders when a sequence name is
    in two of them."""
    if not recordings:
        raise ValueError("join_recordings needs at least one recording")
    if len(recordings) == 1:
        return recordings[0]
    owner: dict[str, Path] = {}
    sequences = []
    for rec in recordings:
        for s in rec.sequences:
            if s.sequence in owner:
                raise RecordingError(
                    f"{rec.root}: sequence {s.sequence} is also in {owner[s.sequence]}; "
                    "recordings read together must not share sequence names"
                )
            owner[s.sequence] = rec.root
            if trial := s.metadata.get("trial"):
                s = replace(s, metadata=s.metadata | {"trial": f"{rec.root}:{trial}"})
            sequences.append(s)
    return Recording(recordings[0].root, tuple(sequences))


def summarize(recording: Recording) -> dict:
    """What a recording holds: counts by role, grasp, object, viewpoint,
    camera; `by_grasp_object` counts the demonstrations of others,
    `own_by_grasp_object` the learner's own grasps."""

    def count(key):
        out: dict[str, int] = {}
        for s in recording.sequences:
            k = key(s)
            if k is not None:
                out[k] = out.get(k, 0) + 1
        return dict(sorted(out.items()))

    return {
        "root": str(recording.root),
        "n_sequences": len(recording),
        "n_frames": int(sum(max(s.n_frames, 0) for s in recording.sequences)),
        "by_role": count(lambda s: s.role),
        "by_grasp": count(lambda s: s.grasp or ""),
        "by_object": count(lambda s: s.object or ""),
        "by_viewpoint": count(lambda s: s.viewpoint),
        "by_camera": count(lambda s: s.camera or ""),
        "by_grasp_object": count(
            lambda s: f"{s.grasp}/{s.object}" if s.role == "demonstration" else None
        ),
        "own_by_grasp_object": count(
            lambda s: f"{s.grasp}/{s.object}" if s.role == "own" else None
        ),
        "with_motor": sum(s.motor is not None for s in recording.sequences),
        "without_motor": sum(s.motor is None for s in recording.sequences),
    }
