"""Visual features: segmentation against the renderer's own mask, the
projection bounding box, PCA against reference implementations."""

import collections

import cv2
import numpy as np
import pytest
from sklearn.decomposition import PCA as SkPCA

from mirror_neurons.data.features import (
    CCL,
    DESCRIPTORS,
    HU_FLOOR,
    FeaturePipeline,
    Segmentation,
    SegmentationConfig,
    descriptor_scale,
    extract_raw,
    fit_pca,
    fit_pipeline,
    frame_features,
    mask_iou,
    projection_bbox,
    segment_skin,
    shape_descriptors,
)
from mirror_neurons.data.recording import frame_files, load_recording, read_frames


def test_segmentation_iou_against_renderer_mask(tiny_recording):
    rec = load_recording(tiny_recording)
    by_view = collections.defaultdict(list)
    for seq in rec.sequences:
        masks = frame_files(tiny_recording / "truth" / "masks" / seq.sequence)
        for img, mpath in zip(read_frames(seq), masks, strict=True):
            truth = cv2.imread(str(mpath), cv2.IMREAD_GRAYSCALE) > 0
            by_view[seq.viewpoint if seq.role == "demonstration" else "self"].append(
                mask_iou(segment_skin(img, SegmentationConfig()).mask, truth)
            )
    all_iou = [x for v in by_view.values() for x in v]
    assert np.mean(all_iou) >= 0.9
    assert {f"v{i}" for i in range(6)} <= by_view.keys()
    for view, ious in by_view.items():
        assert np.mean(ious) >= 0.85, (view, np.mean(ious))


def test_the_components_are_labelled_as_opencvs_default_labels_them(tiny_recording):
    """The labelling `segment_skin` uses numbers the components as OpenCV's
    default does, with the same statistics: on the tiny recording's skin
    masks (raw and cleaned) and on random masks of every density, some of
    odd sizes and full of equal components (the numbering picks among
    equal largest ones)."""
    cfg = SegmentationConfig()
    lo, hi = (0, cfg.cr_range[0], cfg.cb_range[0]), (255, cfg.cr_range[1], cfg.cb_range[1])
    masks = []
    for seq in load_recording(tiny_recording).sequences[::4]:
        for img in read_frames(seq):
            raw = cv2.inRange(cv2.cvtColor(img, cv2.COLOR_BGR2YCrCb), lo, hi)
            masks += [raw, cv2.morphologyEx(raw, cv2.MORPH_OPEN, np.ones((3, 3), np.uint8))]
    rng = np.random.default_rng(0)
    for p in (0.03, 0.1, 0.3, 0.5, 0.7, 0.9):
        for h, w in ((9, 10), (33, 31), (128, 128)):
            masks += [(rng.random((h, w)) < p).astype(np.uint8) * 255 for _ in range(20)]
    assert len(masks) > 400
    for m in masks:
        n, labels, stats, centroids = cv2.connectedComponentsWithStats(m, connectivity=8)
        n2, labels2, stats2, centroids2 = cv2.connectedComponentsWithStatsWithAlgorithm(
            m, 8, cv2.CV_32S, CCL
        )
        assert n2 == n
        np.testing.assert_array_equal(labels2, labels)
        np.testing.assert_array_equal(stats2, stats)
        np.testing.assert_array_equal(centroids2, centroids)


def test_the_hands_box_is_its_masks_projections_with_one_component_or_several(tiny_recording):
    """The box `segment_skin` reports is `projection_bbox` of its mask: on
    the tiny recording's frames, and on a frame of two skin blobs near each
    other (both kept, the mask their union) and a third far away (left out)."""
    cfg = SegmentationConfig()
    for seq in load_recording(tiny_recording).sequences[::3]:
        for img in read_frames(seq):
            seg = segment_skin(img, cfg)
            assert seg.bbox == projection_bbox(seg.mask)
    skin = cv2.cvtColor(np.uint8([[[150, 150, 100]]]), cv2.COLOR_YCrCb2BGR)[0, 0]
    img = np.zeros((96, 96, 3), np.uint8)
    blobs = {"hand": (slice(30, 60), slice(20, 50)), "finger": (slice(40, 50), slice(56, 62)),
             "far": (slice(85, 92), slice(85, 92))}  # fmt: skip
    for rows, cols in blobs.values():
        img[rows, cols] = skin
    seg = segment_skin(img, cfg)
    near = np.zeros((96, 96), bool)
    for name in ("hand", "finger"):
        near[blobs[name]] = True
    # (the opening's round kernel takes each rectangle's four corner pixels)
    assert not (seg.mask & ~near).any() and seg.mask.sum() == near.sum() - 8
    assert seg.bbox == projection_bbox(seg.mask) == (20, 30, 62, 60)


def test_no_hand_is_reported_not_zeroed():
    blank = np.full((96, 96, 3), (200, 120, 60), np.uint8)  # blue-ish, no skin
    raw = extract_raw([blank, blank])
    assert not raw.found.any()
    assert np.isnan(raw.values).all()


def test_projection_bbox_is_tight():
    mask = np.zeros((50, 60), bool)
    mask[10:20, 5:9] = True
    mask[30, 40] = True
    assert projection_bbox(mask) == (5, 10, 41, 31)
    assert projection_bbox(np.zeros((4, 4), bool)) is None


def test_crop_is_scale_normalised():
    # The same hand drawn at two sizes gives nearly the same crop.
    def draw(scale):
        img = np.full((128, 128, 3), (200, 120, 60), np.uint8)
        cv2.ellipse(
            img, (64, 64), (int(20 * scale), int(12 * scale)), 0, 0, 360, (140, 170, 225), -1
        )
        return img

    raw = extract_raw([draw(1.0), draw(2.5)])
    assert raw.found.all()
    assert np.abs(raw.values[0] - raw.values[1]).mean() < 0.05


SKIN, BACKGROUND = (140, 170, 225), (200, 120, 60)


def _draw_hand(angle_deg: float, size: int = 160) -> np.ndarray:
    """A hand-like blob: a palm, a long finger and a short thumb, turned by
    `angle_deg` about the image centre (the palm's centre)."""
    img = np.full((size, size, 3), BACKGROUND, np.uint8)
    c = np.array([size / 2, size / 2])
    a = np.deg2rad(angle_deg)
    along, across = np.array([np.cos(a), np.sin(a)]), np.array([-np.sin(a), np.cos(a)])

    def pt(u, v):
        return tuple(int(round(x)) for x in c + u * along + v * across)

    cv2.ellipse(img, pt(0, 0), (20, 14), angle_deg, 0, 360, SKIN, -1)
    cv2.line(img, pt(10, -4), pt(52, -6), SKIN, 7)  # the long finger
    cv2.line(img, pt(-4, 10), pt(6, 30), SKIN, 6)  # the thumb
    return img


def test_upright_crop_removes_the_in_plane_rotation():
    # The same blob at any angle gives nearly the same upright crop; the
    # study's crop changes with the angle.
    cfg = SegmentationConfig(upright=True)
    study = [frame_features(_draw_hand(a), SegmentationConfig())[0] for a in (0, 70, 145, 250)]
    ups = [frame_features(_draw_hand(a), cfg)[0] for a in (0, 70, 145, 250)]
    for a, b in zip(ups[:1] * 3, ups[1:], strict=True):
        assert np.abs(a - b).mean() < 0.06
    assert min(np.abs(study[0] - b).mean() for b in study[1:]) > 0.15
    # Up means up: the finger (the longer tail) points up, so the crop's mass
    # (the palm) sits below its middle.
    crop = ups[0].reshape(32, 32)
    rows = np.arange(32) + 0.5
    assert (crop.sum(1) @ rows) / crop.sum() > 18


def test_shape_descriptors_of_a_disk_and_a_rectangle():
    size = 201
    yy, xx = np.mgrid[:size, :size]
    disk = (xx - 100) ** 2 + (yy - 100) ** 2 <= 80**2
    d = dict(
        zip(DESCRIPTORS, shape_descriptors(Segmentation(disk, projection_bbox(disk))), strict=True)
    )
    assert d["solidity"] == pytest.approx(1.0, abs=0.01)
    assert d["extent"] == pytest.approx(np.pi / 4 * (160 / 161) ** 2, abs=0.005)  # pixel box
    # 4 pi for a true circle; a pixel contour's 8-connected steps run up to 1/8 long.
    assert 4 * np.pi <= d["compactness"] <= 4 * np.pi * 1.13**2
    assert d["thickness"] == pytest.approx(1 / np.sqrt(np.pi), rel=0.02)
    assert d["elongation"] == pytest.approx(1.0, abs=0.01)
    # The first Hu moment of a disk is 1/(2 pi); the second vanishes.
    assert d["hu1"] == pytest.approx(np.log10(1 + 1 / (2 * np.pi) / HU_FLOOR), abs=0.01)
    assert abs(d["hu2"]) < 0.01
    assert d["defect1"] < 0.02
    rect = np.zeros((size, size), bool)
    rect[60:140, 20:180] = True  # 160 x 80
    r = dict(
        zip(DESCRIPTORS, shape_descriptors(Segmentation(rect, projection_bbox(rect))), strict=True)
    )
    assert r["solidity"] == pytest.approx(1.0, abs=0.01)
    assert r["extent"] == pytest.approx(1.0, abs=0.01)
    assert r["compactness"] == pytest.approx(480**2 / 12800, rel=0.02)
    assert r["elongation"] == pytest.approx(0.25, rel=0.02)  # (80 / 160) ** 2


def test_shape_descriptors_ignore_rotation_and_scale():
    cfg = SegmentationConfig(descriptors=True)
    n = 32 * 32
    ref = frame_features(_draw_hand(0), cfg)[0][n:]
    for angle in (35, 120, 200):
        other = frame_features(_draw_hand(angle), cfg)[0][n:]
        np.testing.assert_allclose(other[:5], ref[:5], rtol=0.1)
        np.testing.assert_allclose(other[5:8], ref[5:8], rtol=0.05)  # hu1..hu3
    big = cv2.resize(_draw_hand(0), None, fx=2, fy=2, interpolation=cv2.INTER_NEAREST)
    np.testing.assert_allclose(frame_features(big, cfg)[0][n : n + 8], ref[:8], rtol=0.1)


def test_descriptors_are_scaled_to_unit_spread_before_pca(tiny_recording, tmp_path):
    rec = load_recording(tiny_recording)
    frames = np.concatenate([read_frames(s) for s in rec.sequences[:10]])
    cfg = SegmentationConfig(upright=True, descriptors=True)
    pipe = fit_pipeline(frames, n_components=5, config=cfg)
    raw = extract_raw(frames, cfg)
    x = raw.values[raw.found]
    assert x.shape[1] == cfg.n_raw == 32 * 32 + len(DESCRIPTORS)
    scale = descriptor_scale(x, cfg)
    np.testing.assert_array_equal(scale[: 32 * 32], 1.0)
    np.testing.assert_allclose(scale[32 * 32 :], x[:, 32 * 32 :].std(0), rtol=1e-6)
    # PCA of the scaled inputs is scikit-learn's PCA of x / scale.
    sk = SkPCA(5, svd_solver="full").fit(x / scale)
    np.testing.assert_allclose(pipe.pca.explained_variance, sk.explained_variance_, rtol=1e-6)
    np.testing.assert_allclose(
        np.abs(pipe.pca.transform(x)), np.abs(sk.transform(x / scale)), atol=1e-6
    )
    np.testing.assert_allclose(pipe.pca.inverse_transform(pipe.pca.transform(x[:3]))[:, :4],
                               (sk.inverse_transform(sk.transform(x[:3] / scale)) * scale)[:, :4],
                               atol=1e-6)  # fmt: skip
    # Saved and loaded, the scale and the options come back.
    pipe.save(tmp_path / "f")
    loaded = FeaturePipeline.load(tmp_path / "f")
    assert loaded.segmentation == cfg
    np.testing.assert_array_equal(loaded.pca.scale, pipe.pca.scale)
    np.testing.assert_array_equal(loaded(frames)[0], pipe(frames)[0])  # NaN rows alike
    with pytest.raises(ValueError, match="scale must be 5 positive numbers"):
        fit_pca(x[:, :5], 2, scale=np.array([1.0, 1.0, 0.0, 1.0, 1.0]))


def test_our_features_are_the_same_on_any_number_of_threads(tiny_recording):
    # Results are reproducible from a seed: no feature may depend on how the
    # frames were shared between threads (a precise distance transform did).
    rec = load_recording(tiny_recording)
    frames = np.concatenate([read_frames(s) for s in rec.sequences])
    assert len(frames) >= 64  # enough for the threaded path
    cfg = SegmentationConfig(upright=True, descriptors=True)
    one = extract_raw(frames, cfg, workers=1)
    for _ in range(3):
        many = extract_raw(frames, cfg, workers=2)
        np.testing.assert_array_equal(many.found, one.found)
        np.testing.assert_array_equal(many.values, one.values)


def _pca_data(rng, n=300, d=40):
    latent = rng.normal(size=(n, 6)) * np.array([5, 4, 3, 2, 1, 0.5])
    return latent @ rng.normal(size=(6, d)) + 0.1 * rng.normal(size=(n, d)) + 3.0


def test_pca_reconstruction_error_decreases_and_matches_svd():
    x = _pca_data(np.random.default_rng(0))
    full = fit_pca(x, 40)
    xc = x - x.mean(0)
    _, s, vt = np.linalg.svd(xc, full_matrices=False)
    errors = []
    for k in range(1, 16):
        pca = full.truncate(k)
        ref = xc - xc @ vt[:k].T @ vt[:k]
        ref_err = (ref**2).sum(1).mean()
        err = pca.reconstruction_error(x)
        assert err == pytest.approx(ref_err, rel=1e-9)
        # ... which is also the discarded eigenvalues' sum.
        assert err == pytest.approx((s[k:] ** 2).sum() / len(x), rel=1e-9)
        errors.append(err)
    assert all(a > b for a, b in zip(errors, errors[1:], strict=False))


@pytest.mark.parametrize("n", [300, 30])  # many frames (scatter's eigh), few (SVD)
def test_pca_matches_scikit_learn(n):
    x = _pca_data(np.random.default_rng(1), n=n)
    ours = fit_pca(x, 5)
    sk = SkPCA(5, svd_solver="full").fit(x)
    np.testing.assert_allclose(ours.explained_variance, sk.explained_variance_, rtol=1e-8)
    assert ours.total_variance == pytest.approx(x.var(0, ddof=1).sum(), rel=1e-10)
    # Components agree up to sign.
    dots = np.abs(np.sum(ours.components * sk.components_, axis=1))
    np.testing.assert_allclose(dots, 1.0, atol=1e-8)
    np.testing.assert_allclose(np.abs(ours.transform(x)), np.abs(sk.transform(x)), atol=1e-8)


def test_pca_refuses_nan_rows():
    x = _pca_data(np.random.default_rng(2))
    x[3, 2] = np.nan
    with pytest.raises(ValueError, match="NaN or infinite rows"):
        fit_pca(x, 3)


def test_pipeline_round_trips_without_pickle(tiny_recording, tmp_path):
    rec = load_recording(tiny_recording)
    frames = np.concatenate([read_frames(s) for s in rec.sequences[:10]])
    pipe = fit_pipeline(frames, n_components=5)
    pipe.save(tmp_path / "feat")
    with np.load(tmp_path / "feat" / "pca.npz", allow_pickle=False) as z:
        assert z["components"].shape == (5, 32 * 32)
    loaded = FeaturePipeline.load(tmp_path / "feat")
    a, fa = pipe(frames)
    b, fb = loaded(frames)
    np.testing.assert_array_equal(fa, fb)
    np.testing.assert_allclose(a[fa], b[fb])


def test_pipeline_refuses_missing_or_foreign_files(tiny_recording, tmp_path):
    rec = load_recording(tiny_recording)
    pipe = fit_pipeline(read_frames(rec.sequences[0]).repeat(3, axis=0), n_components=3)
    pipe.save(tmp_path / "f")
    (tmp_path / "f" / "pca.npz").unlink()
    with pytest.raises(ValueError, match=r"pca.npz: missing from the feature pipeline"):
        FeaturePipeline.load(tmp_path / "f")
    pipe.save(tmp_path / "g")
    text = (
        (tmp_path / "g" / "features.json")
        .read_text()
        .replace('"format_version": 1', '"format_version": 9')
    )
    (tmp_path / "g" / "features.json").write_text(text)
    with pytest.raises(ValueError, match=r"feature format 9 is not 1"):
        FeaturePipeline.load(tmp_path / "g")
    pipe.save(tmp_path / "h")
    meta = tmp_path / "h" / "features.json"
    meta.write_text(meta.read_text().replace('"descriptors": false', '"descriptors": true'))
    with pytest.raises(ValueError, match=r"PCA of 1024 inputs, segmentation gives 1041"):
        FeaturePipeline.load(tmp_path / "h")


def test_raw_features_are_cached_until_a_frame_changes(tiny_recording, tmp_path):
    import os
    import shutil

    from mirror_neurons.inference.dataset import raw_features

    copy = tmp_path / "rec"
    shutil.copytree(tiny_recording, copy)
    seq = load_recording(copy).select(role="demonstration")[0]
    cfg = SegmentationConfig()
    ((first, found),) = raw_features([seq], cfg, progress=False)
    ((again, _),) = raw_features([seq], cfg, progress=False)
    assert again is first and not first.flags.writeable  # served from memory, read-only
    frame = sorted(seq.frames.iterdir())[-1]
    cv2.imwrite(str(frame), np.zeros((seq.size[0], seq.size[1], 3), np.uint8))
    st = frame.stat()
    os.utime(frame, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    ((changed, found_now),) = raw_features([seq], cfg, progress=False)
    assert found[-1] and not found_now[-1]  # the black frame has no hand: recomputed
    np.testing.assert_array_equal(changed[:-1], first[:-1])


def test_the_raw_feature_cache_drops_the_least_recently_used_beyond_its_bound(
    tiny_recording, monkeypatch
):
    from mirror_neurons.inference import dataset

    seqs = load_recording(tiny_recording).select(role="demonstration")[:3]
    n = [s.n_frames for s in seqs]
    cfg = SegmentationConfig()
    dataset.forget_raw_features()
    # room for the last two sequences: the first is dropped when the third comes
    monkeypatch.setattr(dataset, "CACHE_FRAMES", n[1] + n[2])
    assert n[0] + n[1] <= n[1] + n[2] < sum(n)  # (the fixture's sequences allow it)
    a, b, _ = dataset.raw_features(seqs, cfg, progress=False, workers=1)
    assert [key[0] for key in dataset._cache] == [str(seqs[1].frames), str(seqs[2].frames)]
    assert dataset._cached["frames"] == n[1] + n[2]
    ((b_again, _),) = dataset.raw_features([seqs[1]], cfg, progress=False)
    assert b_again is b[0]  # still held: served from memory
    ((a_again, _),) = dataset.raw_features([seqs[0]], cfg, progress=False)
    assert a_again is not a[0]  # dropped first, decoded again
    np.testing.assert_array_equal(a_again, a[0])
    dataset.forget_raw_features()
    assert not dataset._cache and dataset._cached["frames"] == 0


def test_raw_features_kept_on_disk_are_read_back_by_a_process_that_has_none_in_memory(
    tiny_recording, tmp_path, monkeypatch, read_kept_features
):
    import shutil
    from dataclasses import replace

    from mirror_neurons.inference import dataset

    copy = tmp_path / "rec"
    shutil.copytree(tiny_recording, copy)
    seqs = load_recording(copy, check_frames=False).select(role="demonstration")[:2]
    cfg = SegmentationConfig()
    store = tmp_path / "features"
    dataset.forget_raw_features()
    with dataset.keeping_raw_features(store):
        made = dataset.raw_features(seqs, cfg, progress=False, workers=1)
    assert len(list(store.glob("*.npz"))) == 2
    read_kept_features(store, seqs, cfg, made, refuse="extract_raw")

    def refused(*args, **kwargs):
        raise AssertionError("decoded again")

    monkeypatch.setattr(dataset, "extract_raw", refused)
    with pytest.raises(AssertionError, match="decoded again"):  # outside the block: memory only
        dataset.raw_features(seqs[:1], cfg, progress=False, workers=1)
    # other segmentation settings are another key: computed, not read
    with dataset.keeping_raw_features(store), pytest.raises(AssertionError, match="decoded again"):
        dataset.raw_features(seqs[:1], replace(cfg, crop_size=cfg.crop_size * 2), progress=False)
    dataset.forget_raw_features()


@pytest.mark.parametrize("finished", [True, False])
def test_a_sequence_another_process_is_computing_is_read_once_it_is_done_or_computed_last(
    tiny_recording, tmp_path, monkeypatch, finished
):
    """The other process's claim on the first sequence is honoured: the rest
    come first, then the first is read from the store where the other
    process kept it meanwhile (`finished`), or computed here."""
    from mirror_neurons.data.support.kept import keep
    from mirror_neurons.inference import dataset

    seqs = load_recording(tiny_recording, check_frames=False).select(role="demonstration")[:3]
    cfg = SegmentationConfig()
    dataset.forget_raw_features()
    truth = dataset.raw_features(seqs, cfg, progress=False, workers=1)
    dataset.forget_raw_features()
    store = tmp_path / "features"
    first = dataset.stored_at(store, seqs[0], cfg)
    store.mkdir()
    first.with_suffix(".claim").touch()  # the other process's claim
    decoded = []
    read = dataset.read_frames

    def reading(seq):
        decoded.append(seq.sequence)
        if finished and len(decoded) == 1:  # meanwhile the other process keeps its sequence
            keep(first, values=truth[0][0], found=truth[0][1])
        return read(seq)

    monkeypatch.setattr(dataset, "read_frames", reading)
    with dataset.keeping_raw_features(store):
        got = dataset.raw_features(seqs, cfg, progress=False, workers=1)
    order = [s.sequence for s in (seqs[1:] if finished else [*seqs[1:], seqs[0]])]
    assert decoded == order
    for (v, f), (v2, f2) in zip(truth, got, strict=True):
        np.testing.assert_array_equal(v2, v)
        np.testing.assert_array_equal(f2, f)
    assert first.with_suffix(".claim").exists()  # the other process's, left to it
    assert sorted(p.suffix for p in store.iterdir()) == [".claim", ".npz", ".npz", ".npz"]
    dataset.forget_raw_features()
