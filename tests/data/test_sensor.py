"""The camera's sensor (data/sensor.py): its noise is the Gaussian it says,
drawn the same whether frames come one by one or a sequence at once, and
the `normal` sensor writes the recordings of simulator version 6."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from scipy import special, stats

from mirror_neurons.data import sensor as S
from mirror_neurons.data.recording import load_recording, read_frames
from mirror_neurons.data.simulate import SimulationConfig, simulate

#: sha256 of the pixels (sequence by sequence) and motor files of `SimulationConfig.tiny()`'s
#: recording of seed 0 made by simulator version 6 (commit 20781a0, its only sensor).
VERSION_6_TINY_SEED_0 = "73947b108c493eb0594845a7706a30aa7b7c8130b28cf03f5d081ab912058c3f"


def test_the_quantiles_are_the_gaussians_at_the_centres_of_equal_slices():
    q = S._quantiles()
    n = 1 << S.QUANTILE_BITS
    np.testing.assert_allclose(q, special.ndtri((np.arange(n) + 0.5) / n), rtol=1e-13, atol=0)
    np.testing.assert_array_equal(q, -q[::-1])
    assert not q.flags.writeable


@pytest.mark.parametrize("sensor", S.SENSORS)
def test_the_noise_is_gaussian_of_its_sd_rounded_and_clipped(sensor):
    rng = np.random.default_rng(3)
    grey = np.full((40, 64, 64, 3), 100.25)
    grey[..., 0] = 1.0  # red near black: clipped at 0
    grey[..., 2] = 253.5  # blue near white: clipped at 255
    out = S.record(grey, 3.0, rng, sensor)
    assert out.dtype == np.uint8 and out.flags.c_contiguous and out.shape == grey.shape
    # BGR: channel 0 of the output is the blue input, 2 the red.
    green = out[..., 1].ravel().astype(float)
    # The rounded values' distribution against the Gaussian's, binned at the integers.
    levels = np.arange(90, 111)
    expected = stats.norm.cdf(levels + 0.5, 100.25, 3.0) - stats.norm.cdf(levels - 0.5, 100.25, 3.0)
    seen = np.array([(green == k).mean() for k in levels])
    np.testing.assert_allclose(seen, expected, atol=0.004)  # 163,840 values: binomial sd < 0.001
    assert abs(green.mean() - 100.25) < 0.03 and abs(green.std() - np.hypot(3.0, 12**-0.5)) < 0.02
    red, blue = out[..., 2].astype(float), out[..., 0].astype(float)
    assert red.min() == 0 and (red == 0).mean() == pytest.approx(stats.norm.cdf(0.5, 1.0, 3.0),
                                                                 abs=0.01)  # fmt: skip
    assert blue.max() == 255 and (blue == 255).mean() == pytest.approx(
        stats.norm.sf(254.5, 253.5, 3.0), abs=0.01
    )
    if sensor == "quantile":  # the table's reach, +-4.17 SD
        assert np.abs(green - 100.25).max() <= 3.0 * S._quantiles()[-1] + 0.5


@pytest.mark.parametrize("sensor", S.SENSORS)
def test_frames_recorded_one_by_one_are_the_sequence_recorded_at_once(sensor):
    images = np.random.default_rng(0).uniform(-5, 260, (7, 9, 11, 3))
    whole = S.record(images, 2.5, np.random.default_rng(1), sensor)
    rng = np.random.default_rng(1)
    one_by_one = np.stack([S.record(frame, 2.5, rng, sensor) for frame in images])
    np.testing.assert_array_equal(whole, one_by_one)
    # The same rounding, clipping and channel order as the whole-array arithmetic.
    if sensor == "quantile":  # each frame in whole 32-bit words (its 297 values take 149)
        words = np.random.default_rng(1).integers(0, 1 << 32, (7, 149), dtype=np.uint32)
        bits = words.astype("<u4").view("<u2")[:, :297].reshape(images.shape)
        noisy = images + 2.5 * S._quantiles()[bits]
        np.testing.assert_array_equal(whole, np.clip(np.rint(noisy), 0, 255)[..., ::-1])


def test_an_unknown_sensor_is_refused_naming_the_sensors():
    with pytest.raises(ValueError, match=r"^sensor must be one of quantile, normal, not 'ccd'$"):
        S.record(np.zeros((2, 2, 3)), 1.0, np.random.default_rng(0), "ccd")
    with pytest.raises(ValueError, match=r"sensor must be one of quantile, normal, not 'ccd'"):
        SimulationConfig(sensor="ccd")


def _digest(out) -> str:
    rec = load_recording(out)
    h = hashlib.sha256()
    for s in rec.sequences:
        h.update(s.sequence.encode())
        h.update(np.ascontiguousarray(read_frames(s)).tobytes())
    for p in sorted((out / "motor").iterdir()):
        h.update(p.read_bytes())
    return h.hexdigest()


def test_the_normal_sensor_writes_the_recordings_of_version_6(tmp_path):
    old = simulate(tmp_path / "v6", seed=0, config=SimulationConfig.tiny(sensor="normal"),
                   workers=1, progress=False)  # fmt: skip
    assert _digest(old) == VERSION_6_TINY_SEED_0
    new = simulate(tmp_path / "v7", seed=0, config=SimulationConfig.tiny(), workers=1,
                   progress=False)  # fmt: skip
    assert _digest(new) != VERSION_6_TINY_SEED_0
    # Only the draws differ: the motor files are the same, and each trial's
    # first camera's frames differ by two independent draws of the noise
    # (SD 3 sqrt 2 = 4.24, a little less where clipped); its second camera's
    # background colours are drawn after the first's noise, so they differ too.
    first = SimulationConfig.tiny().rig.cameras[0]
    pairs = zip(load_recording(old).sequences, load_recording(new).sequences, strict=True)
    diff = np.concatenate([(read_frames(a).astype(int) - read_frames(b).astype(int)).ravel()
                           for a, b in pairs if a.camera in (first, None)])  # fmt: skip
    assert abs(diff.mean()) < 0.02 and 4.1 < diff.std() < 4.3
    assert [p.read_bytes() for p in sorted((old / "motor").iterdir())] == [
        p.read_bytes() for p in sorted((new / "motor").iterdir())
    ]
