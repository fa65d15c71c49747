"""Visual features learned from self-observation: a small convolutional
network that reads the scale-normalised crop.

The study's features are the crop's first principal components: holistic
appearance, which mixes the hand's posture with the side it is seen from.
The learner, watching its own hand with the glove on, knows what its hand
did on every frame, so it can learn which patterns of the crop carry the
posture: `fit_encoder` trains a network (three 3x3 convolution layers, each
followed by ReLU and 2x2 max pooling, a ReLU layer, then one linear output
per motor channel) to predict the standardised motor state from the crop,
with the crop shifted, its brightness scaled and its pixels jittered, so that
it learns the hand and not the learner's one skin tone or framing. Its
outputs, one per motor channel, are the features the visuo-motor map reads:
the map stays the Bayesian measurement model of the motor state, now of
features that carry it (reports/findings.md, "Features learned from self-observation").

Parameters are plain numpy arrays saved with `np.savez` (no pickle).
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import asdict, dataclass, field

import jax
import jax.numpy as jnp
import jax.scipy.ndimage
import numpy as np
from jaxtyping import Array, Float

from mirror_neurons.data.support.keys import KEYED_WHEN_SET
from mirror_neurons.data.support.validate import at_least

#: Parameter names: convolution kernels `conv{k}` `(3, 3, C_in, C_out)` and
#: biases `bias{k}`, the hidden layer `dense` `(F, H)` / `dense_bias`, the
#: output layer `out` `(H, D)` / `out_bias`.
CONV_LAYERS = 3
PARAMETERS = (
    *(f"{name}{k}" for k in range(CONV_LAYERS) for name in ("conv", "bias")),
    "dense",
    "dense_bias",
    "out",
    "out_bias",
)


@dataclass(frozen=True)
class EncoderConfig:
    """How the encoder is built and trained.

    **Arguments:**

    - `channels`: output channels of the three convolution layers.
    - `hidden`: width of the ReLU layer before the outputs.
    - `epochs`, `batch`, `learning_rate`: Adam over shuffled mini-batches;
      the step size decays exponentially to a tenth by the last epoch.
    - `dropout`: of the hidden layer's units while training.
    - `weight_decay`: L2 penalty on the weights (not the biases).
    - `shift`: each training batch is rolled by up to this many pixels in
      each direction (one shift per batch, wrapping at the edges); `gain`: each crop's brightness
      is scaled by a factor uniform in this range; `pixel_noise`: standard
      deviation of the noise added to the hand's pixels (the crop's unit is
      the hand's mean luminance).
    - `rotation`, `zoom`: each training crop is also turned about its centre
      by an angle uniform in +-`rotation` degrees and scaled by a factor
      uniform in 1 +- `zoom` (bilinear, `warp`): what a camera rolled or set
      nearer or farther than the learner's own would change in the crop,
      for features that carry a grasp to new viewpoints. Off (0)
      by default; the amounts of the `best-augment` lever (15 degrees, 0.1)
      are assumptions, not measurements of any camera (what they do:
      `reports/findings.md`, "Features learned from self-observation").
    """

    channels: tuple[int, int, int] = (32, 64, 128)
    hidden: int = 256
    epochs: int = 10
    batch: int = 128
    learning_rate: float = 1e-3
    dropout: float = 0.3
    weight_decay: float = 1e-4
    shift: int = 2
    gain: tuple[float, float] = (0.8, 1.25)
    pixel_noise: float = 0.05
    rotation: float = field(default=0.0, metadata=KEYED_WHEN_SET)
    zoom: float = field(default=0.0, metadata=KEYED_WHEN_SET)

    def __post_init__(self):
        if len(self.channels) != CONV_LAYERS or min(self.channels) < 1 or self.hidden < 1:
            raise ValueError(
                f"encoder: {CONV_LAYERS} positive channel counts and a positive hidden width "
                f"needed, not channels={self.channels}, hidden={self.hidden}"
            )
        at_least(1, "encoder: ", epochs=self.epochs, batch=self.batch)
        if not 0.0 <= self.dropout < 1.0:
            raise ValueError(f"encoder: dropout must be in [0, 1), not {self.dropout}")
        if not 0.0 <= self.rotation <= 180.0:
            raise ValueError(f"encoder: rotation must be in [0, 180] degrees, not {self.rotation}")
        if not 0.0 <= self.zoom < 1.0:
            raise ValueError(f"encoder: zoom must be in [0, 1), not {self.zoom}")


def warp(
    x: Float[Array, "N S S"], angle: Float[Array, " N"], scale: Float[Array, " N"]
) -> Float[Array, "N S S"]:
    """Each crop turned by `angle` (radians, counter-clockwise as displayed,
    `np.rot90`'s sense) about its centre and magnified by `scale`,
    bilinear, zero outside: output pixel p reads the input at
    c + R(-angle) (p - c) / scale."""
    s = x.shape[-1]
    c = (s - 1) / 2.0
    rows, cols = jnp.meshgrid(jnp.arange(s) - c, jnp.arange(s) - c, indexing="ij")

    def one(img, a, z):
        cos, sin = jnp.cos(a), jnp.sin(a)
        src_r = (cos * rows + sin * cols) / z + c
        src_c = (-sin * rows + cos * cols) / z + c
        return jax.scipy.ndimage.map_coordinates(img, [src_r, src_c], order=1, mode="constant")

    return jax.vmap(one)(x, angle, scale)


def _forward(params: dict, x: Float[Array, "N S S"], key=None, dropout: float = 0.0):
    h = x[..., None]
    for k in range(CONV_LAYERS):
        h = jax.lax.conv_general_dilated(
            h, params[f"conv{k}"], (1, 1), "SAME", dimension_numbers=("NHWC", "HWIO", "NHWC")
        )
        h = jax.nn.relu(h + params[f"bias{k}"])
        h = jax.lax.reduce_window(h, -jnp.inf, jax.lax.max, (1, 2, 2, 1), (1, 2, 2, 1), "VALID")
    h = jax.nn.relu(h.reshape(h.shape[0], -1) @ params["dense"] + params["dense_bias"])
    if key is not None and dropout > 0:
        h = h * jax.random.bernoulli(key, 1.0 - dropout, h.shape) / (1.0 - dropout)
    return h @ params["out"] + params["out_bias"]


_predict = jax.jit(_forward)


def init_params(key: jax.Array, size: int, n_out: int, config: EncoderConfig) -> dict:
    """He-normal weights, zero biases; the output layer starts at half scale."""
    keys = jax.random.split(key, CONV_LAYERS + 2)
    params, c_in = {}, 1
    for k, c_out in enumerate(config.channels):
        fan = 9 * c_in
        params[f"conv{k}"] = jax.random.normal(keys[k], (3, 3, c_in, c_out)) * np.sqrt(2 / fan)
        params[f"bias{k}"] = jnp.zeros(c_out)
        c_in = c_out
    flat = (size // 2**CONV_LAYERS) ** 2 * c_in
    params["dense"] = jax.random.normal(keys[-2], (flat, config.hidden)) * np.sqrt(2 / flat)
    params["dense_bias"] = jnp.zeros(config.hidden)
    params["out"] = jax.random.normal(keys[-1], (config.hidden, n_out)) * np.sqrt(
        0.5 / config.hidden
    )
    params["out_bias"] = jnp.zeros(n_out)
    return params


@dataclass(frozen=True)
class ConvEncoder:
    """A trained encoder: crops `(N, S*S)` in, `(N, D)` features out."""

    config: EncoderConfig
    crop_size: int
    params: dict[str, np.ndarray]

    @property
    def n_outputs(self) -> int:
        return int(self.params["out_bias"].shape[0])

    def __call__(self, crops: Float[np.ndarray, "N P"], chunk: int = 1024) -> np.ndarray:
        """The features of every crop (float64), computed in chunks of `chunk`
        crops. A shorter last chunk is padded to a power of two (at least 16),
        so that a few compiled programs serve every call, and a sequence's 15
        frames cost 16 frames' work, not a whole chunk's (outputs do not
        depend on the padding: tested)."""
        x = np.asarray(crops, np.float32)[:, : self.crop_size**2]
        x = x.reshape(-1, self.crop_size, self.crop_size)
        out = np.zeros((len(x), self.n_outputs))
        params = jax.device_put(self.params)
        for i in range(0, len(x), chunk):
            part = x[i : i + chunk]
            size = min(chunk, max(16, 1 << (len(part) - 1).bit_length()))
            padded = np.zeros((size, *part.shape[1:]), np.float32)
            padded[: len(part)] = part
            out[i : i + len(part)] = np.asarray(_predict(params, padded))[: len(part)]
        return out

    def save(self, path: str | os.PathLike) -> None:
        """Writes the parameters, with the config as JSON text, to one `.npz`."""
        meta = json.dumps({"config": asdict(self.config), "crop_size": self.crop_size})
        np.savez(path, meta=np.array(meta), **self.params)

    @classmethod
    def load(cls, path: str | os.PathLike) -> ConvEncoder:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
            params = {k: z[k] for k in z.files if k != "meta"}
        if set(params) != set(PARAMETERS):
            raise ValueError(f"{path}: parameters {sorted(params)}, expected {sorted(PARAMETERS)}")
        cfg = {k: tuple(v) if isinstance(v, list) else v for k, v in meta["config"].items()}
        return cls(EncoderConfig(**cfg), int(meta["crop_size"]), params)


def fit_encoder(
    crops: Float[np.ndarray, "N P"],
    targets: Float[np.ndarray, "N D"],
    crop_size: int,
    config: EncoderConfig = EncoderConfig(),
    *,
    key: jax.Array,
    progress: bool = False,
) -> ConvEncoder:
    """Trains an encoder to predict `targets` (standardised: zero mean, unit
    spread per column) from `crops` (the crop's `crop_size**2` pixels first;
    further columns are ignored). Every frame must hold a hand.

    Mini-batches are drawn without replacement each epoch (a last partial
    batch is dropped); all randomness comes from `key`."""
    x = np.asarray(crops, np.float32)[:, : crop_size**2].reshape(-1, crop_size, crop_size)
    y = np.asarray(targets, np.float32)
    if not (np.isfinite(x).all() and np.isfinite(y).all()):
        raise ValueError("fit_encoder: crops or targets hold NaN (frames with no hand?)")
    if len(x) != len(y) or len(x) < config.batch:
        raise ValueError(
            f"fit_encoder: {len(x)} crops and {len(y)} targets; at least one batch "
            f"({config.batch}) of each needed"
        )
    if crop_size % 2**CONV_LAYERS:
        raise ValueError(f"fit_encoder: crop size {crop_size} is not a multiple of 8")
    key_init, key_train = jax.random.split(key)
    params = init_params(key_init, crop_size, y.shape[1], config)
    decayed = [k for k in params if "bias" not in k]
    steps_per_epoch = len(x) // config.batch
    total = steps_per_epoch * config.epochs

    def loss(p, xb, yb, k):
        fit = jnp.mean((_forward(p, xb, k, config.dropout) - yb) ** 2)
        return fit + config.weight_decay * sum(jnp.sum(p[n] ** 2) for n in decayed)

    def augment(k, xb):
        k_shift, k_gain, k_noise = jax.random.split(k, 3)
        dy, dx = jax.random.randint(k_shift, (2,), -config.shift, config.shift + 1)
        xb = jnp.roll(xb, (dy, dx), (1, 2))
        gain = jax.random.uniform(
            k_gain, (len(xb), 1, 1), minval=config.gain[0], maxval=config.gain[1]
        )
        noise = config.pixel_noise * jax.random.normal(k_noise, xb.shape)
        if config.rotation or config.zoom:
            # (a key of its own, so that the other draws are those without it)
            k_angle, k_zoom = jax.random.split(jax.random.fold_in(k, 1))
            bound = np.deg2rad(config.rotation)
            angle = jax.random.uniform(k_angle, (len(xb),), minval=-bound, maxval=bound)
            scale = 1.0 + config.zoom * jax.random.uniform(
                k_zoom, (len(xb),), minval=-1.0, maxval=1.0
            )
            xb = warp(xb, angle, scale)
        return xb * gain + noise * (xb > 0)

    @jax.jit
    def step(state, xb, yb, t, k):
        p, m, v = state
        k_aug, k_drop = jax.random.split(k)
        g = jax.grad(loss)(p, augment(k_aug, xb), yb, k_drop)
        lr = config.learning_rate * 0.1 ** (t / total)
        m = jax.tree.map(lambda m, g: 0.9 * m + 0.1 * g, m, g)
        v = jax.tree.map(lambda v, g: 0.999 * v + 0.001 * g * g, v, g)
        t1 = t + 1.0
        p = jax.tree.map(
            lambda p, m, v: p - lr * (m / (1 - 0.9**t1)) / (jnp.sqrt(v / (1 - 0.999**t1)) + 1e-8),
            p,
            m,
            v,
        )
        return p, m, v

    # One compiled step per batch: the same steps inside a scanned loop ran
    # several times slower on the CPU (10 epochs: over 11 minutes against 2).
    zeros = jax.tree.map(jnp.zeros_like, params)
    state = (params, zeros, zeros)
    t = 0
    for e, k_epoch in enumerate(jax.random.split(key_train, config.epochs)):
        k_perm, k_steps = jax.random.split(k_epoch)
        order = np.asarray(jax.random.permutation(k_perm, len(x)))
        for i, k in enumerate(jax.random.split(k_steps, steps_per_epoch)):
            idx = order[i * config.batch : (i + 1) * config.batch]
            state = step(state, x[idx], y[idx], jnp.float32(t), k)
            t += 1
        if progress:
            print(f"encoder: epoch {e + 1}/{config.epochs}", file=sys.stderr, flush=True)
    trained = {k: np.asarray(v) for k, v in state[0].items()}
    return ConvEncoder(config, crop_size, trained)
