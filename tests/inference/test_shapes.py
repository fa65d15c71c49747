"""The ladder of padded sizes, and the programs it lets calls of nearby sizes share."""

import numpy as np
import pytest

from mirror_neurons.data.recording import load_recording
from mirror_neurons.inference.fitted import predict_motor
from mirror_neurons.inference.recognize import grasp_log_posterior
from mirror_neurons.inference.sequences import log_evidence, sequence_inputs
from mirror_neurons.inference.shapes import (
    FRAME_BLOCK,
    SEQUENCE_BLOCK,
    SMALLEST,
    bucket,
    pad_rows,
)


def test_bucket_holds_n_within_a_quarter_with_four_sizes_per_octave():
    sizes = [bucket(n) for n in range(1, 5000)]
    n = np.arange(1, 5000)
    assert (np.array(sizes) >= n).all()
    assert bucket(0) == 0
    assert all(s == SMALLEST for s in sizes[:SMALLEST])
    big = n > SMALLEST
    assert (np.array(sizes)[big] <= 1.25 * n[big]).all()
    assert np.all(np.diff(sizes) >= 0)
    for lo in (64, 512, 2048):  # four sizes per doubling
        assert len({bucket(k) for k in range(lo + 1, 2 * lo + 1)}) == 4
    assert [bucket(k) for k in (9, 17, 100, 1025)] == [10, 20, 112, 1280]


def test_pad_rows_appends_fill_and_refuses_too_many_rows():
    x = np.arange(6.0).reshape(3, 2)
    out = pad_rows(x, 5, -1.0)
    assert out.shape == (5, 2) and out.dtype == x.dtype
    np.testing.assert_array_equal(out[:3], x)
    np.testing.assert_array_equal(out[3:], -1.0)
    assert pad_rows(x, 3) is x
    with pytest.raises(ValueError, match="^3 rows do not fit in 2$"):
        pad_rows(x, 2)


def _inputs(fitted, recording, n):
    rec = load_recording(recording)
    seqs = [s for s in rec.sequences if s.role != "self_observation"][:n]
    v, mask, objs = sequence_inputs(fitted, seqs)
    return v, mask, objs


def test_padded_recognition_is_the_unpadded_one_to_the_bit(fitted_motor, tiny_recording):
    fitted = fitted_motor
    v, mask, objs = _inputs(fitted, tiny_recording, 11)
    assert bucket(mask.shape[1]) > mask.shape[1]  # the call pads frames and sequences
    weight = np.full(len(objs), 0.7, np.float32)
    padded = log_evidence(fitted, v, mask, objs, weight)
    direct = grasp_log_posterior(
        fitted.model_config, fitted.device_draws(None), np.asarray(v, np.float32),
        np.asarray(mask), np.asarray(objs), normalise=False, weight=weight,
    )  # fmt: skip
    np.testing.assert_array_equal(padded, np.asarray(direct))
    group = np.array([0, 0, 2, 2, 4, 5, 6, 6, 8, 9, 10])
    together = log_evidence(fitted, v, mask, objs, weight, group=group)
    direct = grasp_log_posterior(
        fitted.model_config, fitted.device_draws(None), np.asarray(v, np.float32),
        np.asarray(mask), np.asarray(objs), normalise=False, weight=weight, group=group,
    )  # fmt: skip
    np.testing.assert_array_equal(together, np.asarray(direct))


def test_any_number_of_rows_shares_one_compiled_program(fitted_motor, tiny_recording):
    """Recognition in blocks of `SEQUENCE_BLOCK` sequences, the map's readings
    in blocks of `FRAME_BLOCK` frames: one program each for every count."""
    from mirror_neurons.inference.fitted import _motor_estimates

    fitted = fitted_motor
    v, mask, objs = _inputs(fitted, tiny_recording, 40)
    reps = -(-(SEQUENCE_BLOCK + 6) // len(objs))  # more sequences than a block
    v, mask, objs = (np.concatenate([x] * reps) for x in (v, mask, objs))
    whole = log_evidence(fitted, v, mask, objs, np.ones(len(objs), np.float32))
    before = grasp_log_posterior._cache_size()
    for n in (17, 19, SEQUENCE_BLOCK + 6):
        part = log_evidence(fitted, v[:n], mask[:n], objs[:n], np.ones(n, np.float32))
        np.testing.assert_array_equal(part, whole[:, :n])
    assert grasp_log_posterior._cache_size() == before
    frames = np.concatenate([v[mask]] * (-(-(FRAME_BLOCK + 50) // int(mask.sum()))))
    predict_motor(fitted, frames[:33])
    before = _motor_estimates._cache_size()
    for n in (35, FRAME_BLOCK + 50):
        assert predict_motor(fitted, frames[:n]).shape[1] == n
    assert _motor_estimates._cache_size() == before


def test_sequence_blocks_keep_each_group_in_one_block():
    from mirror_neurons.inference.sequences import sequence_blocks

    plain = sequence_blocks(SEQUENCE_BLOCK * 2 + 3)
    assert [len(b) for b in plain] == [SEQUENCE_BLOCK, SEQUENCE_BLOCK, 3]
    np.testing.assert_array_equal(np.concatenate(plain), np.arange(SEQUENCE_BLOCK * 2 + 3))
    # Pairs (the eyes of a trial), not adjacent: trial i's eyes are i and i + n/2.
    n = SEQUENCE_BLOCK + 10
    group = np.concatenate([np.arange(n // 2), np.arange(n // 2)])
    blocks = sequence_blocks(n, group)
    assert sorted(np.concatenate(blocks).tolist()) == list(range(n))
    assert all(len(b) <= SEQUENCE_BLOCK for b in blocks)
    for g in range(n // 2):
        assert sum(((group[b] == g).any()) for b in blocks) == 1
    with pytest.raises(ValueError, match=f"^{SEQUENCE_BLOCK + 1} sequences decided together "
                                         f"exceed a block of {SEQUENCE_BLOCK}$"):  # fmt: skip
        sequence_blocks(SEQUENCE_BLOCK + 1, np.zeros(SEQUENCE_BLOCK + 1, int))


def _traces_during(fn):
    """How many programs JAX traced (a compiled program it did not hold in
    memory) while `fn()` ran, and its result."""
    import jax

    count = []

    def on(event, duration, **_):
        if event == "/jax/core/compile/jaxpr_trace_duration":
            count.append(event)

    jax.monitoring.register_event_duration_secs_listener(on)
    try:
        out = fn()
    finally:
        jax.monitoring.unregister_event_duration_listener(on)
    return len(count), out


@pytest.fixture(scope="module")
def second_recording(tmp_path_factory):
    """A recording of the tiny recording's design from another seed."""
    from conftest import TINY

    from mirror_neurons.data.simulate import simulate

    out = tmp_path_factory.mktemp("rec") / "other"
    simulate(out, seed=4, config=TINY, workers=1, progress=False)
    return out


def test_one_design_on_two_recordings_compiles_once(fitted_motor, tiny_recording, second_recording):
    """The second recording's fit and recognition reuse every program the
    first one's compiled (the fixture `fitted_motor`, the same settings)."""
    import jax
    from fits import QUICK

    from mirror_neurons.inference.fit import fit
    from mirror_neurons.inference.sequences import recognize_sequences
    from mirror_neurons.inference.settings import FitConfig

    config = FitConfig().replace(**QUICK, viewpoints=("v0", "v1"))
    first = load_recording(tiny_recording)
    recognize_sequences(fitted_motor, [s for s in first.sequences if s.viewpoint == "v2"])
    other = load_recording(second_recording)

    def second():
        fitted = fit(other, config, key=jax.random.PRNGKey(0), progress=False)
        return recognize_sequences(fitted, [s for s in other.sequences if s.viewpoint == "v2"])

    traced, rec = _traces_during(second)
    assert len(rec.decision) > 0
    assert traced == 0


@pytest.mark.parametrize("features", ["motor", "visual"])
def test_a_padded_fit_is_the_unpadded_one(features, monkeypatch):
    """SVI on rows padded to the ladder (the default) and on the rows as they
    are: the same draws but for float32 rounding, every padded row counting
    zero. The design pads: 13 sequences of 3 frames (39 -> 40 frames, 13 ->
    14 sequences) and 9 self-observation frames (-> 10), half of them gloved."""
    import jax
    from synthetic import tiny_config, tiny_data

    from mirror_neurons.inference import svi
    from mirror_neurons.inference.init import pad_to_ladder
    from mirror_neurons.inference.settings import InferenceSettings

    config = tiny_config(features)
    data = tiny_data(np.random.default_rng(5), config, nb=9, s=13, t=3)
    data = data._replace(demo_glove=np.arange(39) % 2 == 0, demo_seq=np.repeat(np.arange(13), 3))
    padded = pad_to_ladder(config, data)
    assert len(padded.demo_cell) == 40 and len(padded.seq_object) == 14
    assert len(padded.self_v) == (10 if features == "motor" else 9)
    run = InferenceSettings(svi_steps=300, n_draws=8, learning_rate=0.01)
    key = jax.random.PRNGKey(1)
    draws, _ = svi.fit_svi(key, config, data, run, progress=False)
    monkeypatch.setattr(svi, "pad_to_ladder", lambda config, data: data)
    plain, _ = svi.fit_svi(key, config, data, run, progress=False)
    assert draws.keys() == plain.keys()
    for site in draws:
        # Measured (2 cores of an AMD EPYC): at most 3.6e-7 apart (motor), 1.2e-7 (visual).
        np.testing.assert_allclose(draws[site], plain[site], rtol=0, atol=2e-6, err_msg=site)


def test_time_steps_round_up_to_the_time_block():
    from mirror_neurons.inference.shapes import TIME_BLOCK, time_steps

    assert [time_steps(t) for t in (0, 1, TIME_BLOCK, TIME_BLOCK + 1)] == [
        0, TIME_BLOCK, TIME_BLOCK, 2 * TIME_BLOCK,
    ]  # fmt: skip


def test_sequences_of_any_length_up_to_a_time_block_share_one_program(fitted_motor, tiny_recording):
    """Recognition of sequences of 1 to `TIME_BLOCK` frames: one program, and
    each the unpadded computation to the bit."""
    from mirror_neurons.inference.shapes import TIME_BLOCK

    fitted = fitted_motor
    v, mask, objs = _inputs(fitted, tiny_recording, 20)
    reps = -(-TIME_BLOCK // mask.shape[1])
    v, mask = np.concatenate([v] * reps, axis=1), np.concatenate([mask] * reps, axis=1)
    weight = np.ones(len(objs), np.float32)
    log_evidence(fitted, v[:, :1], mask[:, :1], objs, weight)
    before = grasp_log_posterior._cache_size()
    lengths = (3, 9, TIME_BLOCK)
    padded = {t: log_evidence(fitted, v[:, :t], mask[:, :t], objs, weight) for t in lengths}
    assert grasp_log_posterior._cache_size() == before
    for t in padded:
        direct = grasp_log_posterior(
            fitted.model_config, fitted.device_draws(None), np.asarray(v[:, :t], np.float32),
            np.asarray(mask[:, :t]), np.asarray(objs), normalise=False, weight=weight,
        )  # fmt: skip
        np.testing.assert_array_equal(padded[t], np.asarray(direct))


def test_the_maps_readings_in_blocks_of_draws_are_the_readings_of_all_draws(
    fitted_motor, tiny_recording, monkeypatch
):
    """Blocks of 8 draws (the last padded) give each draw's readings to the
    bit, and any number of draws shares the blocks' one program."""
    from mirror_neurons.inference import fitted as fitted_module
    from mirror_neurons.inference.fitted import _motor_estimates

    fitted = fitted_motor
    v, mask, _ = _inputs(fitted, tiny_recording, 20)
    frames = np.asarray(v[mask], np.float32)
    draws = fitted.flat_draws()
    assert len(draws["pi"]) == 20  # blocks of 8, 8 and 4 (padded)
    whole = np.asarray(fitted.motor.invert(np.asarray(_motor_estimates(draws, frames))))
    monkeypatch.setattr(fitted_module, "DRAW_BLOCK", 8)
    np.testing.assert_array_equal(predict_motor(fitted, frames), whole)
    before = _motor_estimates._cache_size()
    for n in (3, 11):
        np.testing.assert_array_equal(predict_motor(fitted, frames, max_draws=n), whole[:n])
    assert _motor_estimates._cache_size() == before


def test_mixtures_padded_with_empty_components_are_the_same_mixtures(fitted_motor, tiny_recording):
    """Recognition and the frames' residuals of a fit's mixtures padded with
    components of zero weight (`padded_mixtures`, one program for every K)
    are those of the mixtures but for float32 rounding, and decide alike."""
    from mirror_neurons.inference.dependence import cell_residuals
    from mirror_neurons.inference.fitted import padded_mixtures
    from mirror_neurons.model.mixture import pad_components

    fitted = fitted_motor
    k = fitted.model_config.n_components
    v, mask, objs = _inputs(fitted, tiny_recording, 40)
    v, mask, objs = np.asarray(v, np.float32), np.asarray(mask), np.asarray(objs)
    weight = np.full(len(objs), 0.7, np.float32)
    frames = v[mask]
    cells = (np.arange(len(frames)) % fitted.model_config.n_cells).astype(np.int32)
    draws = fitted.flat_draws()

    def read(config, d):
        logp = grasp_log_posterior(config, d, v, mask, objs, normalise=False, weight=weight)
        res = cell_residuals(config, {s: x[0] for s, x in d.items()}, frames, cells)
        return np.asarray(logp), np.asarray(res)

    logp, res = read(fitted.model_config, draws)
    for more in (1, 3, 6):
        config, padded = padded_mixtures(fitted.model_config, draws, k + more)
        assert config.n_components == k + more and padded["loc"].shape[-2] == k + more
        np.testing.assert_array_equal(padded["weights"][..., k:], 0.0)
        np.testing.assert_array_equal(padded["loc"][..., :k, :], draws["loc"])
        p_logp, p_res = read(config, padded)
        # Measured (2 cores of an AMD EPYC): at most 7.7e-6 apart on log densities near -30.
        np.testing.assert_allclose(p_logp, logp, rtol=1e-6, atol=0)
        np.testing.assert_allclose(p_res, res, rtol=1e-6, atol=1e-6)
        np.testing.assert_array_equal(p_logp.mean(0).argmax(-1), logp.mean(0).argmax(-1))
    with pytest.raises(ValueError, match=f"^{k} components do not fit in {k - 1}$"):
        pad_components(draws["weights"], draws["loc"], draws["scale"], k - 1)
