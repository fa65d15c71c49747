"""A fitted model (`FittedModel`) and what it says beyond recognition: the
map's readings and error, its noise, the mixtures' modes, the evidence's
dependence.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import jax
import numpy as np

from mirror_neurons.data.features import FeaturePipeline
from mirror_neurons.data.hand import FLEXION_JOINTS
from mirror_neurons.inference import dataset as ds
from mirror_neurons.inference.dependence import estimate_dependence
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.inference.shapes import DRAW_BLOCK, FRAME_BLOCK, in_blocks
from mirror_neurons.model.config import ModelConfig
from mirror_neurons.model.joint import ModelData, motor_estimates
from mirror_neurons.model.likelihood import reading_noise
from mirror_neurons.model.mixture import count_modes, pad_components
from mirror_neurons.model.vmm import frame_noise


@dataclass
class FittedModel:
    """A fitted model: everything recognition needs, and what the fit saw.

    - `config`: the fit's configuration (`FitConfig`, resolved against the
      recording); `model_config`: the joint model's, sized by the recording.
    - `labels`, `pipeline`, `whiten`, `motor`: what reads new frames the way
      the fit read its own (`motor` None on the visual route).
    - `draws`: posterior draws by site, leading axes `(chain, draw)`.
    - `diagnostics`: convergence and fit summaries (JSON-able).
    - `origin`: the preset the configuration came from (None: a
      configuration given directly) and the overrides applied to it.
    """

    config: FitConfig
    model_config: ModelConfig
    labels: ds.Labels
    pipeline: FeaturePipeline
    whiten: ds.Standardiser
    motor: ds.Standardiser | None
    draws: dict[str, np.ndarray]
    diagnostics: dict
    origin: dict = field(default_factory=lambda: {"preset": None, "overrides": {}})
    _on_device: dict = field(default_factory=dict, init=False, repr=False, compare=False)
    _on_device_of: tuple = field(default=(), init=False, repr=False, compare=False)

    def device_draws(self, max_draws: int | None = None) -> dict[str, jax.Array]:
        """The first `max_draws` of `flat_draws` (None: all), as device
        arrays, kept for the next call: recognising a few hundred sequences
        then transfers no draws (one draw, 288 sequences: 0.26 of 0.9 ms).
        The copies are made again when an array of `draws` is replaced."""
        return self._kept("as fitted", max_draws, lambda draws: draws)

    def fixed_components(self, max_draws: int | None = None) -> tuple[ModelConfig, dict]:
        """`model_config` and `device_draws(max_draws)` with every cell's
        mixture padded to the most components the fit could have chosen
        (`config.model.n_components`) by components of zero weight: the same
        mixtures in one shape, so that one compiled program reads the fits
        of every choice of K (`padded_mixtures`)."""
        k = self.config.model.n_components
        config, _ = padded_mixtures(self.model_config, {}, k)
        return config, self._kept("padded", max_draws, lambda d: padded_mixtures(config, d, k)[1])

    def _kept(self, form: str, max_draws: int | None, make) -> dict[str, jax.Array]:
        """`make(the first max_draws of flat_draws)` on the device, kept
        under (`form`, `max_draws`) until an array of `draws` is replaced."""
        source = tuple(self.draws.items())  # held, so that identity means sameness
        same = len(source) == len(self._on_device_of) and all(
            k == k0 and v is v0 for (k, v), (k0, v0) in zip(source, self._on_device_of, strict=True)
        )
        if not same:
            self._on_device, self._on_device_of = {}, source
        key = (form, max_draws)
        if key not in self._on_device:
            flat = self.flat_draws()
            if max_draws is not None:
                flat = {k: x[:max_draws] for k, x in flat.items()}
            self._on_device[key] = jax.device_put(make(flat))
        return self._on_device[key]

    def flat_draws(self) -> dict[str, np.ndarray]:
        """Draws with chains merged, interleaved (draw 0 of every chain,
        then draw 1, ...), so that the first few draws sample every chain:
        each site `(S, ...)` (numpy arrays, so that taking the first few
        draws costs no device dispatch)."""
        return {
            k: np.swapaxes(np.asarray(v), 0, 1).reshape((-1,) + v.shape[2:])
            for k, v in self.draws.items()
        }


def map_error(fitted: FittedModel, v: np.ndarray, m_deg: np.ndarray, max_draws: int = 50) -> dict:
    """The map's error in degrees on frames with known angles `m_deg (N, J)`
    (the model's motor channels): RMSE of the posterior-mean prediction (over
    at most `max_draws` draws) per channel, and over the 15 flexion joints
    (`rmse_deg`, the study's quantity) and the inclination, if modelled."""
    pred = predict_motor(fitted, v, max_draws)  # (S, N, J) degrees
    sq = (pred.mean(axis=0) - m_deg) ** 2
    flex = len(FLEXION_JOINTS)
    out = {
        "rmse_deg": float(np.sqrt(sq[:, :flex].mean())),
        "per_joint_rmse_deg": np.sqrt(sq.mean(axis=0)).tolist(),
        "angle_sd_deg": float(m_deg[:, :flex].std(axis=0).mean()),
    }
    if sq.shape[1] > flex:
        out["inclination_rmse_deg"] = float(np.sqrt(sq[:, flex:].mean()))
        out["inclination_sd_deg"] = float(m_deg[:, flex:].std(axis=0).mean())
    return out


# One compiled program per shape of the draws and frames, not one per operation.
_motor_estimates = jax.jit(motor_estimates)
_frame_noise_per_draw = jax.jit(jax.vmap(frame_noise, in_axes=(0, 0, None)))


def predict_motor(fitted: FittedModel, v: np.ndarray, max_draws: int | None = None) -> np.ndarray:
    """The map's output `(S, N, J)` in degrees for each draw (the first
    `max_draws` of them if given)."""
    draws = fitted.flat_draws()
    if max_draws is not None:
        draws = {k: d[:max_draws] for k, d in draws.items()}
    y = per_draw_block(lambda d, x: _motor_estimates(d, x), draws, v)
    return np.asarray(fitted.motor.invert(y))


def per_draw_block(fn, draws: dict, v: np.ndarray) -> np.ndarray:
    """`fn(draws, frames) -> (S, N, ...)` computed in blocks of exactly
    `DRAW_BLOCK` draws and `FRAME_BLOCK` frames, the last of each padded
    (`inference.shapes`): one program for any number of either; each draw's
    values do not depend on the draws beside it."""
    v, names = np.asarray(v, np.float32), list(draws)

    def block(*sites):
        some = dict(zip(names, sites, strict=True))
        return in_blocks(lambda x: fn(some, x), (v,), FRAME_BLOCK, axis=1)

    return in_blocks(block, tuple(draws.values()), DRAW_BLOCK)


def noise_draws(
    draws: dict, v: np.ndarray, max_draws: int | None = None, *, demos: bool = False
) -> np.ndarray:
    """Each of the first `max_draws` draws' map noise sd on each frame of
    `v`, standardised: `(S, N, J)`, or `(S, 1, J)` (one per joint for all
    frames) unless the model is `heteroscedastic`. `demos`: the noise of its
    readings of others' demonstrations (`model.likelihood.reading_noise`)
    rather than of self-observation."""
    noise = np.asarray((reading_noise(draws) if demos else draws["noise"])[:max_draws])
    if "noise_w" not in draws:
        return noise[:, None, :]
    some = {"noise": noise, "noise_w": np.asarray(draws["noise_w"][:max_draws])}
    return per_draw_block(lambda d, x: _frame_noise_per_draw(d["noise"], d["noise_w"], x), some, v)


def map_noise(fitted: FittedModel, v: np.ndarray, max_draws: int = 50) -> np.ndarray:
    """The map's noise sd on each frame, in degrees, `(N, J)`: root mean
    square over at most `max_draws` draws (one value per joint for all
    frames unless the model is `heteroscedastic`)."""
    sd = noise_draws(fitted.flat_draws(), v, max_draws)
    rms = np.sqrt((sd**2).mean(axis=0))
    return np.broadcast_to(rms, (len(v), rms.shape[-1])) * fitted.motor.sd


def evidence_dependence(fitted: FittedModel, data: ModelData, trial=None) -> dict:
    """The training demonstrations' frame dependence (JSON-able), which
    recognition weighs evidence by when `recognition.evidence == "dependent"`;
    `trial`, each demonstration sequence's trial, adds the eyes' together."""
    config, draws = padded_mixtures(
        fitted.model_config, fitted.flat_draws(), fitted.config.model.n_components
    )
    return estimate_dependence(config, draws, data, trial=trial)._asdict()


def padded_mixtures(config: ModelConfig, draws: dict, k: int) -> tuple[ModelConfig, dict]:
    """`config` and numpy `draws` with each cell's mixture padded to `k`
    components at least by components of zero weight
    (`model.mixture.pad_components`; `draws` may hold no mixture). Densities
    are the same but for float32 rounding: XLA sums over more components in
    another order."""
    k = max(k, config.n_components)
    draws = dict(draws)
    if "weights" in draws:
        draws["weights"], draws["loc"], draws["scale"] = pad_components(
            draws["weights"], draws["loc"], draws["scale"], k
        )
    return dataclasses.replace(config, n_components=k), draws


def modes(fitted: FittedModel, threshold: float = 0.05) -> dict[str, float]:
    """Median over draws of the number of modes of each cell's mixture
    (`model.mixture.count_modes`: components with >= `threshold` weight,
    overlapping ones merged)."""
    d = fitted.flat_draws()
    n = count_modes(d["weights"], d["loc"], d["scale"], threshold)  # (S, C)
    out = {}
    for c, (g, o) in enumerate(fitted.labels.cells):
        out[f"{fitted.labels.grasps[g]}/{fitted.labels.objects[o]}"] = float(np.median(n[:, c]))
    return out
