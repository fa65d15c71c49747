"""Saving and loading fitted models: a folder, no pickle.

    MODEL/
      model.json       configs, labels, standardisers, diagnostics, package
                       and format versions, and the SHA-256 of every file
      posterior.nc     the posterior draws as an arviz/xarray DataTree (netCDF)
      features/        the visual feature pipeline (features.json, and pca.npz
                       or, for features learned from self-observation,
                       encoder.npz)

Loading checks that every file is there and unchanged and that the model
was written by a compatible version, and refuses it otherwise with a
message naming the file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
from importlib import metadata
from pathlib import Path

import numpy as np

from mirror_neurons.data import atomic
from mirror_neurons.data.encoder import EncoderConfig
from mirror_neurons.data.features import FeaturePipeline, SegmentationConfig
from mirror_neurons.inference.dataset import Labels, Standardiser
from mirror_neurons.inference.fit import FitConfig, FittedModel
from mirror_neurons.model.joint import ModelConfig

FORMAT_VERSION = 1
FILES = ("posterior.nc", "features/features.json")


def _files(learned_features: bool) -> tuple[str, ...]:
    """Every file of a model folder but `model.json`."""
    return (*FILES, "features/encoder.npz" if learned_features else "features/pca.npz")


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


def save_model(fitted: FittedModel, folder: str | os.PathLike, force: bool = False) -> Path:
    """Writes `fitted` into `folder` atomically (a temporary folder, then rename)."""
    import arviz as az

    with atomic.directory(folder, force=force) as tmp:
        tree = az.from_dict({"posterior": fitted.draws})
        tree.to_netcdf(tmp / "posterior.nc")
        fitted.pipeline.save(tmp / "features")
        meta = {
            "format_version": FORMAT_VERSION,
            "package_version": package_version(),
            "fit": _jsonable(fitted.fit),
            "model": _jsonable(fitted.model),
            "labels": _jsonable(fitted.labels),
            "whiten": _jsonable(fitted.whiten),
            "motor": _jsonable(fitted.motor),
            "diagnostics": _jsonable(fitted.diagnostics),
            "sha256": {name: _sha256(tmp / name) for name in _files(fitted.fit.learned_features)},
        }
        atomic.write_text(tmp / "model.json", json.dumps(meta, indent=1, sort_keys=True) + "\n")
    return Path(folder)


def load_model(folder: str | os.PathLike) -> FittedModel:
    """Loads a model folder written by `save_model`, after checking it."""
    import xarray as xr

    folder = Path(folder)
    meta_path = folder / "model.json"
    if not folder.is_dir():
        raise ModelFileError(f"{folder}: not a model folder")
    if not meta_path.is_file():
        raise ModelFileError(f"{meta_path}: missing (not a model folder written by mirror fit)")
    try:
        meta = json.loads(meta_path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise ModelFileError(f"{meta_path}: not valid JSON ({err})") from None
    if meta.get("format_version") != FORMAT_VERSION:
        raise ModelFileError(
            f"{meta_path}: model format {meta.get('format_version')} cannot be read by this "
            f"version (format {FORMAT_VERSION}); refit the model"
        )
    written = str(meta.get("package_version", "?"))
    if _major(written) != _major(package_version()):
        raise ModelFileError(
            f"{meta_path}: written by mirror-neurons {written}, incompatible with "
            f"{package_version()}; refit the model"
        )
    fit_meta = meta.get("fit")
    learned = isinstance(fit_meta, dict) and bool(fit_meta.get("learned_features", False))
    for name in _files(learned):
        path = folder / name
        if not path.is_file():
            raise ModelFileError(f"{path}: missing from the model folder")
        if _sha256(path) != meta.get("sha256", {}).get(name):
            raise ModelFileError(f"{path}: changed since the model was written (checksum differs)")
    try:
        tree = xr.open_datatree(folder / "posterior.nc")
        draws = {k: np.asarray(v.values) for k, v in tree["posterior"].data_vars.items()}
        tree.close()
        pipeline = FeaturePipeline.load(folder / "features")
        fit_cfg = meta["fit"]
        fit_cfg["segmentation"] = SegmentationConfig(
            **{k: _tuples(v) for k, v in fit_cfg["segmentation"].items()}
        )
        if "encoder" in fit_cfg:
            fit_cfg["encoder"] = EncoderConfig(
                **{k: _tuples(v) for k, v in fit_cfg["encoder"].items()}
            )
        fit_cfg["viewpoints"] = _tuples(fit_cfg["viewpoints"])
        fit_cfg["map_layers"] = _tuples(fit_cfg.get("map_layers", []))
        model_cfg = {k: _tuples(v) for k, v in meta["model"].items()}
        labels = Labels(**{k: _tuples(v) for k, v in meta["labels"].items()})
        whiten = Standardiser(np.array(meta["whiten"]["mean"]), np.array(meta["whiten"]["sd"]))
        motor = None
        if meta["motor"] is not None:
            motor = Standardiser(np.array(meta["motor"]["mean"]), np.array(meta["motor"]["sd"]))
            if len(motor.mean) != model_cfg["n_dims"]:
                raise ValueError(
                    f"{len(motor.mean)} motor channels standardised, {model_cfg['n_dims']} modelled"
                )
        return FittedModel(
            FitConfig(**fit_cfg),
            ModelConfig(**model_cfg),
            labels,
            pipeline,
            whiten,
            motor,
            draws,
            meta["diagnostics"],
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ModelFileError(f"{folder}: corrupt model ({type(err).__name__}: {err})") from None
