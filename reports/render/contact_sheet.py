"""A contact sheet: the final grasp frame of every afforded (object, grasp)
pair from every demonstration viewpoint, plus self-observation frames, so a
reader can see the simulated world."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from mirror_neurons.data import world
from mirror_neurons.data.render import render
from mirror_neurons.data.simulate import scene_background
from mirror_neurons.data.support import atomic


def _label(tile: np.ndarray, text: str) -> np.ndarray:
    tile = tile.copy()
    cv2.putText(tile, text, (3, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.33, (20, 20, 20), 1, cv2.LINE_AA)
    return tile


def contact_sheet(seed: int = 0, rig: world.RigConfig = world.RigConfig()) -> np.ndarray:
    """Renders the sheet, `(rows*S, cols*S, 3)` BGR uint8."""
    rng = np.random.default_rng(seed)
    subject = world.make_subject(rng, "s1")
    rows = []
    pairs = [
        (o, g)
        for o in world.OBJECTS
        for g, p in zip(world.GRASPS, world.AFFORDANCES[o], strict=True)
        if p > 0
    ]
    lighting = world.LightingPool().draw(rng)
    for obj_name, grasp in pairs:
        obj = world.OBJECT_SPECS[obj_name]
        traj = world.grasp_trajectory(grasp, obj, subject, rng)
        tiles = []
        for v, az in enumerate(rig.viewpoints):
            cam = world.rig_cameras(rig, az, rig.elevation, rng)["left"]
            img, _ = render(
                world.hand_scene(traj, len(traj.angles) - 1, subject, obj, 20.0),
                cam,
                scene_background(cam, rng),
                lighting,
            )
            tile = np.clip(img, 0, 255).astype(np.uint8)[..., ::-1]
            tiles.append(_label(tile, f"{grasp}/{obj_name} v{v}"))
        rows.append(np.concatenate(tiles, axis=1))
    learner = world.make_subject(rng, "self")
    tiles = []
    for k in range(len(rig.viewpoints)):
        traj = world.babble_trajectory(learner, rng)
        cam = world.rig_cameras(rig, rng.uniform(0, 360), rng.uniform(12, 65), rng)["left"]
        img, _ = render(world.hand_scene(traj, 10, learner, None), cam, scene_background(cam, rng))
        tiles.append(_label(np.clip(img, 0, 255).astype(np.uint8)[..., ::-1], f"babbling {k}"))
    rows.append(np.concatenate(tiles, axis=1))
    return np.concatenate(rows, axis=0)


def write_contact_sheet(path: str | os.PathLike, seed: int = 0, scale: int = 2) -> Path:
    """Writes the sheet as a PNG (atomically)."""
    path = Path(path)
    sheet = contact_sheet(seed)
    sheet = cv2.resize(sheet, None, fx=scale, fy=scale, interpolation=cv2.INTER_NEAREST)
    ok, png = cv2.imencode(".png", sheet)
    if not ok:
        raise OSError(f"{path}: could not encode PNG")
    return atomic.write_bytes(path, png.tobytes())
