# Longer than 400 lines: the study's visual pipeline end to end (segmentation, box, crop,
# descriptors, PCA), each step beside the next.
"""The source study's visual features: skin segmentation in YCrCb, a bounding
box from row and column projections, a scale-normalised crop, and PCA.
(Longer than 400 lines: the pipeline from frame to feature vector, whose
steps share one crop geometry, reads best in one place.)

Two options go beyond the study, both off by default: an *upright* crop,
turned so the hand's long axis points up (removing the in-plane rotation,
which changes with the viewpoint, not with the grasp), and *shape
descriptors* of the skin mask (solidity, extent, compactness, thickness,
elongation, Hu moments, convexity defects), which summarise how closed the
hand is independently of the image plane's rotation. A third goes further:
features *learned* from self-observation by a small convolutional network
(`data.encoder`), in place of the PCA.

A frame in which no hand is found is *reported* (`found=False`) and its
feature row is NaN, so it can never pass silently as a real observation.
"""

from __future__ import annotations

import json
import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np
from jaxtyping import Bool, Float, UInt8

from mirror_neurons.data.encoder import ConvEncoder
from mirror_neurons.data.landmarks import LandmarkConfig, landmark_features
from mirror_neurons.data.support.machine import cores

FORMAT_VERSION = 1


@dataclass(frozen=True)
class SegmentationConfig:
    """Skin segmentation and cropping.

    **Arguments:**

    - `cr_range`, `cb_range`: skin chrominance box in YCrCb (Chai & Ngan 1999).
    - `min_area`: fewest pixels a hand may have; below it the frame has no hand.
    - `keep_ratio`: further components are kept (fingers cut off from the hand
      by the object) if at least this fraction of the largest and near it.
    - `crop_size`: side of the scale-normalised square crop, pixels.
    - `upright`: turn the crop so the mask's major axis points up, the end
      with the longer tail (third moment) at the top.
    - `descriptors`: append the mask's `DESCRIPTORS` to the crop.
    """

    cr_range: tuple[int, int] = (133, 180)
    cb_range: tuple[int, int] = (70, 128)
    min_area: int = 40
    keep_ratio: float = 0.01
    crop_size: int = 32
    upright: bool = False
    descriptors: bool = False

    @property
    def n_raw(self) -> int:
        """Length of a frame's raw (pre-PCA) feature vector."""
        return self.crop_size**2 + (len(DESCRIPTORS) if self.descriptors else 0)


#: Shape descriptors of the skin mask, all invariant to translation, scale and
#: in-plane rotation: area over convex-hull area (of all components), over the
#: area of the box aligned with the major axis, squared perimeter over area, the largest
#: inscribed radius over sqrt(area), minor over major second moment, the seven
#: Hu moments (h -> sign(h) log10(1 + |h| / HU_FLOOR)), and the five deepest
#: convexity defects over sqrt(area) (zero where there are fewer).
HU_FLOOR = 1e-12
DESCRIPTORS = (
    "solidity",
    "extent",
    "compactness",
    "thickness",
    "elongation",
    *(f"hu{k}" for k in range(1, 8)),
    *(f"defect{k}" for k in range(1, 6)),
)


class Segmentation(NamedTuple):
    """Result for one frame: `mask (H, W)` bool, `bbox (x0, y0, x1, y1)` exclusive ends."""

    mask: np.ndarray
    bbox: tuple[int, int, int, int] | None


_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))
#: How the mask's components are labelled: Grana's block-based decision tree
#: (BBDT). It numbers the components as OpenCV's default (Spaghetti) does,
#: in the order its 2 x 2 blocks meet them, with the same statistics, and
#: runs faster here; the numbering decides which of two equal largest
#: components is the hand. tests/data/test_features.py holds it to the default.
CCL = cv2.CCL_GRANA


def segment_skin(image: UInt8[np.ndarray, "H W 3"], config: SegmentationConfig) -> Segmentation:
    """Skin mask of a BGR frame, cleaned and reduced to the hand's components."""
    ycrcb = cv2.cvtColor(image, cv2.COLOR_BGR2YCrCb)
    lo = (0, config.cr_range[0], config.cb_range[0])
    hi = (255, config.cr_range[1], config.cb_range[1])
    raw = cv2.inRange(ycrcb, lo, hi)
    # Opening removes isolated noise pixels; closing heals pin-holes.
    clean = cv2.morphologyEx(raw, cv2.MORPH_OPEN, _KERNEL)
    clean = cv2.morphologyEx(clean, cv2.MORPH_CLOSE, _KERNEL)
    n, labels, stats, _ = cv2.connectedComponentsWithStatsWithAlgorithm(clean, 8, cv2.CV_32S, CCL)
    if n <= 1:
        return Segmentation(np.zeros(image.shape[:2], bool), None)
    areas = stats[1:, cv2.CC_STAT_AREA]
    big = int(np.argmax(areas))
    if areas[big] < config.min_area:
        return Segmentation(np.zeros(image.shape[:2], bool), None)
    x, y, w, h = stats[1 + big, :4]
    pad_x, pad_y = w // 2 + 4, h // 2 + 4
    keep = np.zeros(n, bool)
    keep[1 + big] = True
    for k in range(n - 1):
        kx, ky, kw, kh, area = stats[1 + k]
        near = (
            (kx < x + w + pad_x)
            and (kx + kw > x - pad_x)
            and (ky < y + h + pad_y)
            and (ky + kh > y - pad_y)
        )
        if near and area >= config.keep_ratio * areas[big] and area >= 4:
            keep[1 + k] = True
    kept = np.flatnonzero(keep)
    # Mostly the hand alone: one comparison costs less than indexing by the labels.
    mask = labels == kept[0] if len(kept) == 1 else keep[labels]
    # The box of the mask's projections (`projection_bbox`), read off its
    # components' boxes: the same numbers, without scanning the mask again.
    left, top = stats[kept, cv2.CC_STAT_LEFT], stats[kept, cv2.CC_STAT_TOP]
    right = left + stats[kept, cv2.CC_STAT_WIDTH]
    bottom = top + stats[kept, cv2.CC_STAT_HEIGHT]
    box = (int(left.min()), int(top.min()), int(right.max()), int(bottom.max()))
    return Segmentation(mask, box)


def projection_bbox(mask: Bool[np.ndarray, "H W"]) -> tuple[int, int, int, int] | None:
    """Bounding box from the mask's vertical and horizontal projections."""
    cols = np.flatnonzero(mask.any(axis=0))
    rows = np.flatnonzero(mask.any(axis=1))
    if cols.size == 0:
        return None
    return int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1


def normalised_crop(
    image: UInt8[np.ndarray, "H W 3"], seg: Segmentation, size: int
) -> Float[np.ndarray, "size size"]:
    """The hand's luminance inside its mask, centred in a square around the
    bounding box and resized to `size` x `size`; the hand's mean is 1."""
    x0, y0, x1, y1 = seg.bbox
    side = max(x1 - x0, y1 - y0)
    luma = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY)
    mask8 = seg.mask.view(np.uint8)
    mean = cv2.mean(luma, mask8)[0]
    hand = cv2.multiply(luma, mask8, dtype=cv2.CV_32F) / np.float32(max(mean, 1.0))
    # Centre the box in a zero square of side `side`, then area-resample.
    canvas = np.zeros((side, side), np.float32)
    ox, oy = (side - (x1 - x0)) // 2, (side - (y1 - y0)) // 2
    canvas[oy : oy + y1 - y0, ox : ox + x1 - x0] = hand[y0:y1, x0:x1]
    crop = cv2.resize(canvas, (size, size), interpolation=cv2.INTER_AREA)
    return crop


def _moments(mask: Bool[np.ndarray, "H W"]) -> tuple[dict, int, int]:
    """cv2 moments of the mask's bounding-box region, and that region's corner."""
    m8 = mask.view(np.uint8)
    x, y, w, h = cv2.boundingRect(m8)
    return cv2.moments(m8[y : y + h, x : x + w], binaryImage=True), x, y


def _axis_angle(m: dict) -> float:
    """Angle (radians, image coordinates) of the major axis of cv2 moments `m`,
    modulo pi."""
    return 0.5 * np.arctan2(2.0 * m["mu11"], m["mu20"] - m["mu02"])


def major_axis(mask: Bool[np.ndarray, "H W"]) -> tuple[float, float, float]:
    """Centroid `(cx, cy)` and direction (radians, image coordinates) of the
    mask's major axis, pointing to the end with the longer tail (positive
    third moment along it)."""
    m, x0, y0 = _moments(mask)
    cx, cy = m["m10"] / m["m00"], m["m01"] / m["m00"]
    theta = _axis_angle(m)
    c, s = np.cos(theta), np.sin(theta)
    skew = c**3 * m["mu30"] + 3 * c**2 * s * m["mu21"] + 3 * c * s**2 * m["mu12"] + s**3 * m["mu03"]
    if skew < 0:
        theta += np.pi
    return cx + x0, cy + y0, float(theta)


def upright(
    image: UInt8[np.ndarray, "H W 3"], seg: Segmentation
) -> tuple[UInt8[np.ndarray, "S S 3"], Segmentation]:
    """The patch around the hand, turned about its centroid so that the
    major axis (`major_axis`) points up, and its segmentation."""
    cx, cy, theta = major_axis(seg.mask)
    x0, y0, x1, y1 = seg.bbox
    side = int(np.ceil(np.hypot(x1 - x0, y1 - y0))) + 4  # holds the hand at any angle
    # Rotate by theta + 90 degrees (image y points down, so "up" is -90).
    rot = cv2.getRotationMatrix2D((cx, cy), float(np.degrees(theta)) + 90.0, 1.0)
    rot[:, 2] += side / 2 - np.array([cx, cy])
    patch = cv2.warpAffine(image, rot, (side, side), flags=cv2.INTER_LINEAR)
    mask = cv2.warpAffine(seg.mask.view(np.uint8), rot, (side, side), flags=cv2.INTER_NEAREST)
    mask = mask.astype(bool)
    return patch, Segmentation(mask, projection_bbox(mask) or (0, 0, side, side))


def shape_descriptors(seg: Segmentation) -> Float[np.ndarray, " descriptors"]:
    """The mask's `DESCRIPTORS` (see there), `(17,)`."""
    x, y, w, h = cv2.boundingRect(seg.mask.view(np.uint8))
    # The box's region with a one-pixel margin: distances to the background hold.
    m8 = np.zeros((h + 2, w + 2), np.uint8)
    m8[1:-1, 1:-1] = seg.mask[y : y + h, x : x + w]
    area = float(m8.sum())
    # Every component counts (fingers cut off by the object are kept apart);
    # areas are the contours' polygons, so a convex mask has solidity 1.
    contours, _ = cv2.findContours(m8, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    contour = max(contours, key=cv2.contourArea)
    points = np.concatenate(contours)[:, 0, :]
    hull_area = max(cv2.contourArea(cv2.convexHull(points)), 1.0)
    polygon_area = sum(cv2.contourArea(c) for c in contours)
    perimeter = sum(cv2.arcLength(c, True) for c in contours)
    mom = cv2.moments(m8, binaryImage=True)
    hu = cv2.HuMoments(mom).ravel()
    # Hu moments span many decades and some change sign (hu7 under mirroring):
    # a signed log, continuous through zero.
    hu = np.sign(hu) * np.log10(1.0 + np.abs(hu) / HU_FLOOR)
    inscribed = float(cv2.distanceTransform(m8, cv2.DIST_L2, 5).max())
    cov = np.array([[mom["mu20"], mom["mu11"]], [mom["mu11"], mom["mu02"]]])
    lo, hi = np.linalg.eigvalsh(cov)
    # Extent in the mask's own frame: its area over that of the box aligned
    # with its major axis (so the in-plane rotation does not enter); the
    # boundary's pixels hold the extremes.
    theta = _axis_angle(mom)
    u = points @ np.array([np.cos(theta), np.sin(theta)])
    v = points @ np.array([-np.sin(theta), np.cos(theta)])
    extent = area / max((np.ptp(u) + 1.0) * (np.ptp(v) + 1.0), 1.0)
    depths = np.zeros(5)
    if len(contour) > 3:
        defects = cv2.convexityDefects(contour, cv2.convexHull(contour, returnPoints=False))
        if defects is not None:
            d = np.sort(np.asarray(defects).reshape(-1, 4)[:, 3] / 256.0)[::-1][:5]
            depths[: len(d)] = d
    root = np.sqrt(area)
    return np.concatenate(
        [
            [
                polygon_area / hull_area,
                extent,
                perimeter**2 / area,
                inscribed / root,
                lo / max(hi, 1e-12),
            ],
            hu,
            depths / root,
        ]
    ).astype(np.float32)


def frame_features(image: np.ndarray, config: SegmentationConfig) -> tuple[np.ndarray, bool]:
    """Raw (pre-PCA) feature vector of one frame, `(config.n_raw,)`: the crop's
    pixels, then the descriptors if asked for; and whether a hand was found
    (NaN row if not)."""
    seg = segment_skin(image, config)
    if seg.bbox is None:
        return np.full(config.n_raw, np.nan, np.float32), False
    hand, hand_seg = upright(image, seg) if config.upright else (image, seg)
    crop = normalised_crop(hand, hand_seg, config.crop_size).ravel()
    if not config.descriptors:
        return crop, True
    return np.concatenate([crop, shape_descriptors(seg)]), True


class RawFeatures(NamedTuple):
    """Pre-PCA features of many frames: `values (N, D)` (NaN rows where
    `found` is False)."""

    values: np.ndarray
    found: np.ndarray


def extract_raw(
    frames: UInt8[np.ndarray, "N H W 3"] | list,
    config: SegmentationConfig = SegmentationConfig(),
    workers: int | None = None,
) -> RawFeatures:
    """Raw features for a batch of frames; OpenCV releases the GIL, so threads
    share the work across cores."""
    workers = workers or cores()
    if workers == 1 or len(frames) < 64:
        results = [frame_features(f, config) for f in frames]
    else:
        with ThreadPoolExecutor(workers) as pool:
            results = list(pool.map(lambda f: frame_features(f, config), frames, chunksize=32))
    if not results:
        return RawFeatures(np.zeros((0, config.n_raw), np.float32), np.zeros(0, bool))
    values = np.stack([r[0] for r in results])
    found = np.array([r[1] for r in results])
    return RawFeatures(values, found)


@dataclass(frozen=True)
class PCA:
    """Principal components of raw features.

    - `mean`: `(D,)`; `components`: `(K, D)` orthonormal rows, sign fixed so
      each row's largest-magnitude entry is positive.
    - `explained_variance`: `(K,)` per-component variance (ddof=1).
    - `total_variance`: sum of all variances of the training data.
    - `scale`: `(D,)` divisor of each input after centring (None: 1), so
      inputs of different units (pixels, shape descriptors) weigh alike.
    """

    mean: np.ndarray
    components: np.ndarray
    explained_variance: np.ndarray
    total_variance: float
    n_samples: int
    scale: np.ndarray | None = None

    @property
    def n_components(self) -> int:
        return self.components.shape[0]

    def transform(self, x: Float[np.ndarray, "N D"]) -> Float[np.ndarray, "N K"]:
        centred = np.asarray(x, np.float64) - self.mean
        if self.scale is not None:
            centred = centred / self.scale
        return centred @ self.components.T

    def inverse_transform(self, z: Float[np.ndarray, "N K"]) -> Float[np.ndarray, "N D"]:
        centred = np.asarray(z) @ self.components
        return (centred if self.scale is None else centred * self.scale) + self.mean

    def reconstruction_error(self, x: Float[np.ndarray, "N D"]) -> float:
        """Mean over samples of the squared reconstruction error."""
        x = np.asarray(x, np.float64)
        r = x - self.inverse_transform(self.transform(x))
        return float((r**2).sum(axis=1).mean())

    def truncate(self, k: int) -> PCA:
        return PCA(
            self.mean,
            self.components[:k],
            self.explained_variance[:k],
            self.total_variance,
            self.n_samples,
            self.scale,
        )


def fit_pca(
    x: Float[np.ndarray, "N D"], n_components: int = 15, scale: np.ndarray | None = None
) -> PCA:
    """PCA of the centred data, each column divided by `scale` (`(D,)`,
    positive) if given: by SVD, or by the eigenvectors of the scatter when
    rows far outnumber columns. Rows with NaN (no hand) are refused."""
    x = np.asarray(x, np.float64)
    if not np.isfinite(x).all():
        raise ValueError("fit_pca: data hold NaN or infinite rows (frames with no hand found?)")
    n, d = x.shape
    if not 1 <= n_components <= min(n, d):
        raise ValueError(f"fit_pca: n_components={n_components} must be in 1..{min(n, d)}")
    if scale is not None:
        scale = np.asarray(scale, np.float64)
        if scale.shape != (d,) or not (scale > 0).all():
            raise ValueError(f"fit_pca: scale must be {d} positive numbers")
    mean = x.mean(axis=0)
    centred = x - mean if scale is None else (x - mean) / scale
    if n > 2 * d:
        # Many more frames than inputs: the (D, D) scatter's eigenvectors are
        # the right singular vectors, several times faster than an SVD of X.
        sq, v = np.linalg.eigh(centred.T @ centred)
        sq, vt = np.maximum(sq[::-1], 0.0), v[:, ::-1].T
    else:
        _, s, vt = np.linalg.svd(centred, full_matrices=False)
        sq = s**2
    comps = vt[:n_components]
    signs = np.sign(comps[np.arange(n_components), np.abs(comps).argmax(axis=1)])
    var = sq / max(n - 1, 1)
    return PCA(mean, comps * signs[:, None], var[:n_components], float(var.sum()), n, scale)


def descriptor_scale(x: Float[np.ndarray, "N D"], config: SegmentationConfig) -> np.ndarray | None:
    """PCA's `scale` for raw features: 1 for the crop's pixels and each shape
    descriptor's standard deviation, so each descriptor weighs as much as a
    unit-variance direction (None without descriptors)."""
    if not config.descriptors:
        return None
    scale = np.ones(x.shape[1])
    scale[config.crop_size**2 :] = np.maximum(np.std(x[:, config.crop_size**2 :], axis=0), 1e-6)
    return scale


@dataclass(frozen=True)
class FeaturePipeline:
    """How a frame's raw features are read (`segmentation`: skin segmentation
    and crop, or a `data.landmarks.LandmarkConfig`: the pretrained
    estimator's flexion angles) plus what turns them into its `(K,)`
    features: the fitted PCA (the study's) or an encoder learned from
    self-observation (`data.encoder`), exactly one of them, for a crop; the
    angles as they are for the estimator."""

    segmentation: SegmentationConfig | LandmarkConfig
    pca: PCA | None = None
    encoder: ConvEncoder | None = None

    def __post_init__(self):
        if self.landmarks:
            if self.pca is not None or self.encoder is not None:
                raise ValueError("FeaturePipeline: the estimator's angles take no PCA or encoder")
        elif (self.pca is None) == (self.encoder is None):
            raise ValueError("FeaturePipeline: give a PCA or an encoder, exactly one")

    @property
    def landmarks(self) -> bool:
        """Whether the features are the pretrained estimator's angles."""
        return isinstance(self.segmentation, LandmarkConfig)

    @property
    def n_features(self) -> int:
        if self.landmarks:
            return self.segmentation.n_raw
        return self.pca.n_components if self.encoder is None else self.encoder.n_outputs

    def transform(self, raw: Float[np.ndarray, "N D"]) -> Float[np.ndarray, "N K"]:
        """Features of frames with a hand, from their raw features."""
        if self.landmarks:
            return np.asarray(raw, float)
        return self.pca.transform(raw) if self.encoder is None else self.encoder(raw)

    def __call__(self, frames, workers: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """-> `(features (N, K), found (N,))`; rows without a hand are NaN."""
        if self.landmarks:
            return landmark_features(np.asarray(frames), self.segmentation)
        raw = extract_raw(frames, self.segmentation, workers)
        z = np.full((len(raw.values), self.n_features), np.nan)
        if raw.found.any():
            z[raw.found] = self.transform(raw.values[raw.found])
        return z, raw.found

    def save(self, folder: str | os.PathLike) -> None:
        """Writes `features.json` and `pca.npz` or `encoder.npz` (no pickle) into `folder`."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        meta = {"format_version": FORMAT_VERSION, "segmentation": asdict(self.segmentation)}
        if self.landmarks:
            meta["kind"] = "landmarks"
        elif self.encoder is not None:
            meta["kind"] = "encoder"
            self.encoder.save(folder / "encoder.npz")
        else:
            meta |= {"total_variance": self.pca.total_variance, "n_samples": self.pca.n_samples}
            scale = {} if self.pca.scale is None else {"scale": self.pca.scale}
            np.savez(
                folder / "pca.npz",
                mean=self.pca.mean,
                components=self.pca.components,
                explained_variance=self.pca.explained_variance,
                **scale,
            )
        (folder / "features.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")

    @classmethod
    def load(cls, folder: str | os.PathLike) -> FeaturePipeline:
        folder = Path(folder)
        meta_path = folder / "features.json"
        try:
            meta = json.loads(meta_path.read_text())
            if meta.get("kind") == "landmarks":
                return cls(LandmarkConfig(**meta["segmentation"]))
            if meta.get("kind", "pca") == "encoder":
                encoder, pca = ConvEncoder.load(folder / "encoder.npz"), None
            else:
                encoder = None
                with np.load(folder / "pca.npz", allow_pickle=False) as z:
                    arrays = {k: z[k] for k in ("mean", "components", "explained_variance")}
                    scale = z["scale"] if "scale" in z.files else None
        except FileNotFoundError as err:
            raise ValueError(f"{err.filename}: missing from the feature pipeline") from None
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
            raise ValueError(f"{meta_path.parent}: corrupt feature pipeline ({err})") from None
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(
                f"{meta_path}: feature format {meta.get('format_version')} is not {FORMAT_VERSION}"
            )
        seg = meta["segmentation"]
        seg = SegmentationConfig(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in seg.items()}
        )
        if encoder is not None:
            if encoder.crop_size != seg.crop_size:
                raise ValueError(
                    f"{meta_path.parent}: corrupt feature pipeline (an encoder of "
                    f"{encoder.crop_size}-pixel crops, segmentation gives {seg.crop_size})"
                )
            return cls(seg, encoder=encoder)
        pca = PCA(
            arrays["mean"],
            arrays["components"],
            arrays["explained_variance"],
            float(meta["total_variance"]),
            int(meta["n_samples"]),
            scale,
        )
        if pca.mean.shape != (seg.n_raw,) or pca.components.shape[1] != seg.n_raw:
            raise ValueError(
                f"{meta_path.parent}: corrupt feature pipeline (PCA of {pca.mean.shape[0]} "
                f"inputs, segmentation gives {seg.n_raw})"
            )
        return cls(seg, pca)


def fit_pipeline(
    frames, n_components: int = 15, config: SegmentationConfig = SegmentationConfig()
) -> FeaturePipeline:
    """Fits PCA on the frames in which a hand is found."""
    raw = extract_raw(frames, config)
    if raw.found.sum() < n_components:
        raise ValueError(f"fit_pipeline: a hand was found in only {raw.found.sum()} frames")
    x = raw.values[raw.found]
    return FeaturePipeline(config, fit_pca(x, n_components, descriptor_scale(x, config)))


def mask_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    union = np.logical_or(pred, truth).sum()
    return 1.0 if union == 0 else float(np.logical_and(pred, truth).sum() / union)
