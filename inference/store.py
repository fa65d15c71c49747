"""Saving and loading fitted models: a folder, no pickle.

    MODEL/
      model.json       settings (and the preset and overrides they came from),
                       labels, standardisers, diagnostics, package and format
                       versions, the SHA-256 of every other file, and a
                       digest of its own content
      posterior.nc     the posterior draws as an arviz/xarray DataTree (netCDF)
      features/        the visual feature pipeline (features.json, and pca.npz
                       or, for features learned from self-observation,
                       encoder.npz)

Loading checks that every file is there and unchanged (`model.json`
included) and that the model was written by a compatible version, and refuses it otherwise with a
message naming the file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import typing
from importlib import metadata
from pathlib import Path

import numpy as np

from mirror_neurons.data.features import FeaturePipeline
from mirror_neurons.data.support import atomic
from mirror_neurons.data.support.validate import folder_with
from mirror_neurons.inference.dataset import Labels, Standardiser
from mirror_neurons.inference.fitted import FittedModel
from mirror_neurons.inference.settings import FitConfig
from mirror_neurons.model.config import ModelConfig

#: 2: settings by concern, the preset and overrides, and a digest of model.json.
FORMAT_VERSION = 2
FILES = ("posterior.nc", "features/features.json")


def _files(vision) -> tuple[str, ...]:
    """Every file of a model folder of `vision`'s features but `model.json`."""
    if vision.landmarks:
        return FILES  # the estimator's angles: no parameters of ours
    return (*FILES, "features/encoder.npz" if vision.learned_features else "features/pca.npz")


class ModelFileError(ValueError):
    """A model folder is missing, tampered with or incompatible."""


def package_version() -> str:
    try:
        return metadata.version("mirror-neurons")
    except metadata.PackageNotFoundError:  # running from a source tree
        return "0+unknown"


def _major(version: str) -> str:
    return version.split(".")[0]


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _jsonable(obj):
    if dataclasses.is_dataclass(obj):
        return {k: _jsonable(v) for k, v in dataclasses.asdict(obj).items()}
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating, np.integer)):
        return obj.item()
    return obj


def _tuples(x):
    return tuple(_tuples(v) for v in x) if isinstance(x, list) else x


def _canonical(meta: dict) -> bytes:
    """`model.json`'s content without its own digest, in one byte form."""
    body = {k: v for k, v in meta.items() if k != "digest"}
    return json.dumps(body, sort_keys=True, separators=(",", ":")).encode()


def _from_dict(cls, values: dict):
    """A (frozen) dataclass from its `_jsonable` form: nested dataclasses
    rebuilt, lists made tuples; an unknown or missing field is a TypeError."""
    hints = typing.get_type_hints(cls)
    out = {}
    for name, value in values.items():
        tp = hints.get(name)
        if dataclasses.is_dataclass(tp) and isinstance(value, dict):
            out[name] = _from_dict(tp, value)
        else:
            out[name] = _tuples(value)
    return cls(**out)


def save_model(fitted: FittedModel, folder: str | os.PathLike, force: bool = False) -> Path:
    """Writes `fitted` into `folder` atomically (a temporary folder, then rename).

    `model.json` records every file's SHA-256 and, in `digest`, the SHA-256
    of its own content (canonical JSON without the digest), so that a change
    to any byte that affects a decision is refused on loading."""
    with atomic.directory(folder, force=force) as tmp:
        import arviz as az  # here, not at import: a sweep's fits save no model

        tree = az.from_dict({"posterior": fitted.draws})
        tree.to_netcdf(tmp / "posterior.nc")
        fitted.pipeline.save(tmp / "features")
        meta = {
            "format_version": FORMAT_VERSION,
            "package_version": package_version(),
            "preset": fitted.origin.get("preset"),
            "overrides": _jsonable(fitted.origin.get("overrides", {})),
            "fit": _jsonable(fitted.config),
            "model": _jsonable(fitted.model_config),
            "labels": _jsonable(fitted.labels),
            "whiten": _jsonable(fitted.whiten),
            "motor": _jsonable(fitted.motor),
            "diagnostics": _jsonable(fitted.diagnostics),
            "sha256": {name: _sha256(tmp / name) for name in _files(fitted.config.vision)},
        }
        meta["digest"] = hashlib.sha256(_canonical(meta)).hexdigest()
        atomic.write_text(tmp / "model.json", json.dumps(meta, indent=1, sort_keys=True) + "\n")
    return Path(folder)


def load_model(folder: str | os.PathLike) -> FittedModel:
    """Loads a model folder written by `save_model`, after checking it: every
    file there, `model.json` and every file it lists unchanged (SHA-256), and
    written by a compatible version. Refuses otherwise, naming the file."""
    folder = Path(folder)
    meta_path = folder_with(
        folder,
        "model.json",
        ModelFileError,
        "not a model folder",
        "missing (not a model folder written by mirror fit)",
    )
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ModelFileError(f"{meta_path}: not valid JSON ({err})") from None
    if not isinstance(meta, dict):
        raise ModelFileError(f"{meta_path}: not a model description (a JSON object)")
    if meta.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{meta_path}: model format {meta.get('format_version')} cannot be read by this "
            f"version (format {FORMAT_VERSION}); refit the model"
        )
    if meta.get("digest") != hashlib.sha256(_canonical(meta)).hexdigest():
        raise ModelFileError(f"{meta_path}: changed since the model was written (digest differs)")
    written = str(meta.get("package_version", "?"))
    if _major(written) != _major(package_version()):
        raise ModelFileError(
            f"{meta_path}: written by mirror-neurons {written}, incompatible with "
            f"{package_version()}; refit the model"
        )
    try:
        fit_cfg = _from_dict(FitConfig, meta["fit"])
    except (KeyError, TypeError, ValueError) as err:
        raise ModelFileError(f"{meta_path}: corrupt fit settings ({err})") from None
    for name in _files(fit_cfg.vision):
        path = folder / name
        if not path.is_file():
            raise ModelFileError(f"{path}: missing from the model folder")
        if _sha256(path) != meta.get("sha256", {}).get(name):
            raise ModelFileError(
                f"{path}: changed since the model was written "
                f"(its SHA-256 is not the one {meta_path} records)"
            )
    try:
        import xarray as xr

        tree = xr.open_datatree(folder / "posterior.nc")
        draws = {k: np.asarray(v.values) for k, v in tree["posterior"].data_vars.items()}
        tree.close()
        pipeline = FeaturePipeline.load(folder / "features")
        model_cfg = _from_dict(ModelConfig, meta["model"])
        labels = Labels(**{k: _tuples(v) for k, v in meta["labels"].items()})
        whiten = Standardiser(np.array(meta["whiten"]["mean"]), np.array(meta["whiten"]["sd"]))
        motor = None
        if meta["motor"] is not None:
            motor = Standardiser(np.array(meta["motor"]["mean"]), np.array(meta["motor"]["sd"]))
            if len(motor.mean) != model_cfg.n_dims:
                raise ValueError(
                    f"{len(motor.mean)} motor channels standardised, {model_cfg.n_dims} modelled"
                )
        origin = {"preset": meta.get("preset"), "overrides": meta.get("overrides") or {}}
        return FittedModel(
            config=fit_cfg,
            model_config=model_cfg,
            labels=labels,
            pipeline=pipeline,
            whiten=whiten,
            motor=motor,
            draws=draws,
            diagnostics=meta["diagnostics"],
            origin=origin,
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ModelFileError(f"{folder}: corrupt model ({type(err).__name__}: {err})") from None
