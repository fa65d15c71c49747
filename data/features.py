"""The source study's visual features: skin segmentation in YCrCb, a bounding
box from row and column projections, a scale-normalised crop, and PCA.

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
    """

    cr_range: tuple[int, int] = (133, 180)
    cb_range: tuple[int, int] = (70, 128)
    min_area: int = 40
    keep_ratio: float = 0.01
    crop_size: int = 32


class Segmentation(NamedTuple):
    """Result for one frame: `mask (H, W)` bool, `bbox (x0, y0, x1, y1)` exclusive ends."""

    mask: np.ndarray
    bbox: tuple[int, int, int, int] | None


_KERNEL = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (3, 3))


def segment_skin(image: UInt8[np.ndarray, "H W 3"], config: SegmentationConfig) -> Segmentation:
    """Skin mask of a BGR frame, cleaned and reduced to the hand's components."""
    ycrcb = cv2.cvtColor(image, cv2.COLOR_BGR2YCrCb)
    lo = (0, config.cr_range[0], config.cb_range[0])
    hi = (255, config.cr_range[1], config.cb_range[1])
    raw = cv2.inRange(ycrcb, lo, hi)
    # Opening removes isolated noise pixels; closing heals pin-holes.
    clean = cv2.morphologyEx(raw, cv2.MORPH_OPEN, _KERNEL)
    clean = cv2.morphologyEx(clean, cv2.MORPH_CLOSE, _KERNEL)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(clean, connectivity=8)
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
    mask = keep[labels]
    return Segmentation(mask, projection_bbox(mask))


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


def frame_features(image: np.ndarray, config: SegmentationConfig) -> tuple[np.ndarray, bool]:
    """Raw (pre-PCA) feature vector of one frame, `(crop_size**2,)`, and whether
    a hand was found (NaN row if not)."""
    seg = segment_skin(image, config)
    if seg.bbox is None:
        return np.full(config.crop_size**2, np.nan, np.float32), False
    return normalised_crop(image, seg, config.crop_size).ravel(), True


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
    workers = workers or os.cpu_count() or 1
    if workers == 1 or len(frames) < 64:
        results = [frame_features(f, config) for f in frames]
    else:
        with ThreadPoolExecutor(workers) as pool:
            results = list(pool.map(lambda f: frame_features(f, config), frames, chunksize=32))
    if not results:
        return RawFeatures(np.zeros((0, config.crop_size**2), np.float32), np.zeros(0, bool))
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
    """

    mean: np.ndarray
    components: np.ndarray
    explained_variance: np.ndarray
    total_variance: float
    n_samples: int

    @property
    def n_components(self) -> int:
        return self.components.shape[0]

    def transform(self, x: Float[np.ndarray, "N D"]) -> Float[np.ndarray, "N K"]:
        return (np.asarray(x, np.float64) - self.mean) @ self.components.T

    def inverse_transform(self, z: Float[np.ndarray, "N K"]) -> Float[np.ndarray, "N D"]:
        return np.asarray(z) @ self.components + self.mean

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
        )


def fit_pca(x: Float[np.ndarray, "N D"], n_components: int = 15) -> PCA:
    """PCA by SVD of the centred data. Rows with NaN (no hand) are refused."""
    x = np.asarray(x, np.float64)
    if not np.isfinite(x).all():
        raise ValueError("fit_pca: data hold NaN or infinite rows (frames with no hand found?)")
    n, d = x.shape
    if not 1 <= n_components <= min(n, d):
        raise ValueError(f"fit_pca: n_components={n_components} must be in 1..{min(n, d)}")
    mean = x.mean(axis=0)
    _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
    comps = vt[:n_components]
    signs = np.sign(comps[np.arange(n_components), np.abs(comps).argmax(axis=1)])
    var = s**2 / max(n - 1, 1)
    return PCA(mean, comps * signs[:, None], var[:n_components], float(var.sum()), n)


@dataclass(frozen=True)
class FeaturePipeline:
    """Segmentation settings plus the fitted PCA: frames in, `(N, K)` features out."""

    segmentation: SegmentationConfig
    pca: PCA

    def __call__(self, frames, workers: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """-> `(features (N, K), found (N,))`; rows without a hand are NaN."""
        raw = extract_raw(frames, self.segmentation, workers)
        z = np.full((len(raw.values), self.pca.n_components), np.nan)
        z[raw.found] = self.pca.transform(raw.values[raw.found])
        return z, raw.found

    def save(self, folder: str | os.PathLike) -> None:
        """Writes `features.json` and `pca.npz` (no pickle) into `folder`."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        meta = {
            "format_version": FORMAT_VERSION,
            "segmentation": asdict(self.segmentation),
            "total_variance": self.pca.total_variance,
            "n_samples": self.pca.n_samples,
        }
        np.savez(
            folder / "pca.npz",
            mean=self.pca.mean,
            components=self.pca.components,
            explained_variance=self.pca.explained_variance,
        )
        (folder / "features.json").write_text(json.dumps(meta, indent=1, sort_keys=True) + "\n")

    @classmethod
    def load(cls, folder: str | os.PathLike) -> FeaturePipeline:
        folder = Path(folder)
        meta_path = folder / "features.json"
        try:
            meta = json.loads(meta_path.read_text())
            with np.load(folder / "pca.npz", allow_pickle=False) as z:
                arrays = {k: z[k] for k in ("mean", "components", "explained_variance")}
        except FileNotFoundError as err:
            raise ValueError(f"{err.filename}: missing from the feature pipeline") from None
        except (json.JSONDecodeError, KeyError, ValueError) as err:
            raise ValueError(f"{meta_path.parent}: corrupt feature pipeline ({err})") from None
        if meta.get("format_version") != FORMAT_VERSION:
            raise ValueError(
                f"{meta_path}: feature format {meta.get('format_version')} is not {FORMAT_VERSION}"
            )
        seg = meta["segmentation"]
        seg = SegmentationConfig(
            **{k: tuple(v) if isinstance(v, list) else v for k, v in seg.items()}
        )
        pca = PCA(
            arrays["mean"],
            arrays["components"],
            arrays["explained_variance"],
            float(meta["total_variance"]),
            int(meta["n_samples"]),
        )
        return cls(seg, pca)


def fit_pipeline(
    frames, n_components: int = 15, config: SegmentationConfig = SegmentationConfig()
) -> FeaturePipeline:
    """Fits PCA on the frames in which a hand is found."""
    raw = extract_raw(frames, config)
    if raw.found.sum() < n_components:
        raise ValueError(f"fit_pipeline: a hand was found in only {raw.found.sum()} frames")
    return FeaturePipeline(config, fit_pca(raw.values[raw.found], n_components))


def mask_iou(pred: np.ndarray, truth: np.ndarray) -> float:
    """Intersection over union of two boolean masks (1.0 when both are empty)."""
    union = np.logical_or(pred, truth).sum()
    return 1.0 if union == 0 else float(np.logical_and(pred, truth).sum() / union)
