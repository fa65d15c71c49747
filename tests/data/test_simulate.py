"""The simulated world: determinism, design, ground truth, kinematics."""

import dataclasses
import filecmp
import json

import numpy as np
import pytest

from mirror_neurons.data import world
from mirror_neurons.data.hand import (
    FLEXION_JOINTS,
    GLOVE_CHANNELS,
    INCLINATION_CHANNELS,
    HandShape,
    inclination,
    pose_hand,
)
from mirror_neurons.data.recording import (
    SELF_OBSERVATION,
    load_recording,
    read_motor,
    read_motor_table,
    summarize,
)
from mirror_neurons.data.simulate import (
    SimulationConfig,
    assemble,
    recording_design,
    simulate,
    simulate_part,
)

SMALL = SimulationConfig(trials=(("box", 2),), n_babble=2, demo_frames=4, babble_frames=4)


def _same_tree(a, b) -> bool:
    cmp = filecmp.dircmp(a, b)
    stack = [cmp]
    while stack:
        c = stack.pop()
        if c.left_only or c.right_only or c.diff_files or c.funny_files:
            return False
        # dircmp compares shallowly (stat); compare contents for real.
        for name in c.common_files:
            if not filecmp.cmp(f"{c.left}/{name}", f"{c.right}/{name}", shallow=False):
                return False
        stack.extend(c.subdirs.values())
    return True


def test_same_seed_gives_byte_identical_recordings_across_worker_counts(tmp_path):
    a = simulate(tmp_path / "a", seed=11, config=SMALL, workers=1, progress=False)
    b = simulate(tmp_path / "b", seed=11, config=SMALL, workers=2, progress=False)
    assert _same_tree(a, b)


@pytest.mark.parametrize("parts", [1, 2, 5])
def test_a_recording_split_into_parts_is_byte_identical(tmp_path, parts):
    whole = simulate(tmp_path / "whole", seed=11, config=SMALL, workers=1, progress=False)
    made = [
        (tmp_path / f"part{k}", simulate_part(tmp_path / f"part{k}", 11, SMALL, k, parts))
        for k in range(parts)
    ]
    # Each part holds every parts-th trial, and no part is empty on this design.
    n = len(recording_design(11, SMALL)[1])
    assert n >= 5 and [sorted(i for i, *_ in rs) for _, rs in made] == [
        list(range(k, n, parts)) for k in range(parts)
    ]
    split = assemble(tmp_path / "split", 11, SMALL, made)
    assert _same_tree(whole, split)
    assert not any((tmp_path / f"part{k}").exists() for k in range(parts))


def test_a_recording_is_not_assembled_from_parts_that_miss_or_repeat_a_trial(tmp_path):
    # SMALL's 14 trials in three parts: 0, 3, ..., 12 and 1, 4, ..., 13; the third is missing.
    made = [(tmp_path / f"p{k}", simulate_part(tmp_path / f"p{k}", 11, SMALL, k, 3))
            for k in (0, 1)]  # fmt: skip
    rec = tmp_path / "rec"
    with pytest.raises(ValueError) as err:
        assemble(rec, 11, SMALL, made)
    assert str(err.value) == (
        f"{rec}: the parts must hold each of the recording's 14 trials once; missing 2, 5, 8, 11"
    )
    with pytest.raises(ValueError) as err:
        assemble(rec, 11, SMALL, made + made[:1])
    assert str(err.value).endswith("once; missing 2, 5, 8, 11; repeated 0, 3, 6, 9, 12")
    assert not rec.exists()
    with pytest.raises(ValueError, match=r"^part must be in \[0, 3\), not 3$"):
        simulate_part(tmp_path / "p3", 11, SMALL, 3, 3)


def test_different_seeds_differ(tmp_path):
    a = simulate(tmp_path / "a", seed=1, config=SMALL, workers=1, progress=False)
    b = simulate(tmp_path / "b", seed=2, config=SMALL, workers=1, progress=False)
    assert not _same_tree(a, b)
    fa = (a / "frames" / "demo-box-v0-t00-left.avi").read_bytes()
    fb = (b / "frames" / "demo-box-v0-t00-left.avi").read_bytes()
    assert fa != fb


def test_existing_output_is_refused_and_force_replaces(tmp_path):
    out = simulate(tmp_path / "r", seed=1, config=SMALL, workers=1, progress=False)
    with pytest.raises(FileExistsError, match="already exists"):
        simulate(out, seed=1, config=SMALL, workers=1, progress=False)
    simulate(out, seed=2, config=SMALL, workers=1, progress=False, force=True)
    assert json.loads((out / "truth" / "truth.json").read_text())["seed"] == 2
    assert [p.name for p in tmp_path.iterdir()] == ["r"]  # no temporary left behind


def test_a_learner_with_both_grips_tucks_every_other_sequence_and_nothing_else_changes(tmp_path):
    own = SimulationConfig(trials=(("box", 1),), n_babble=12, babble_with_object=1.0,
                           demo_frames=4, babble_frames=4, write_masks=False)  # fmt: skip
    both = dataclasses.replace(own, self_both_grips=True)
    a = simulate(tmp_path / "own", seed=5, config=own, workers=1, progress=False)
    b = simulate(tmp_path / "both", seed=5, config=both, workers=1, progress=False)
    ta, tb = (json.loads((r / "truth" / "truth.json").read_text()) for r in (a, b))
    habit = ta["subjects"]["self"]["tuck"]
    assert tb["config"]["self_both_grips"] and not ta["config"]["self_both_grips"]
    pairs = list(zip(ta["trials"], tb["trials"], strict=True))
    selves = [(x, y) for x, y in pairs if x["kind"] != "demo"]
    assert [x["tuck"] for x, _ in selves] == [habit] * 12
    tucks = [y["tuck"] for _, y in selves]
    assert sum(tucks) == 6  # alternately:
    assert all(u != v for u, v in zip(tucks[:-1], tucks[1:], strict=True))
    # Only the learner's precision grips of the other habit look different:
    # the people, the learner's own habit and its power grasps are the same bytes.
    for x, y in pairs:
        changed = x["kind"] != "demo" and y["tuck"] != habit and x["grasp"] == "precision"
        for seq in x["sequences"]:
            video = f"frames/{seq}.avi"
            same = (a / video).read_bytes() == (b / video).read_bytes()
            assert same != changed, seq
    # A tucked precision grip folds ring and little fingers far more.
    final = {True: [], False: []}
    for _, y in selves:
        if y["grasp"] == "precision":
            columns, m = read_motor_table(b / "motor" / f"{y['trial']}.csv", "test")
            final[y["tuck"]].append(m[-1, columns.index("ring_pip")])
    assert final[True] and final[False]
    assert min(final[True]) > max(final[False]) + 30.0


def test_default_design_matches_the_study(tiny_recording):
    # The default design: per viewpoint 12 box trials (6 per grasp), 6 per sphere, 2 eyes.
    cfg = SimulationConfig()
    box = dict(cfg.trials)["box"]
    per_view = 2 * sum(n for _, n in cfg.trials)
    assert box * 2 == 24  # Exp I-IV need 24 box sequences per viewpoint
    assert per_view * len(cfg.rig.viewpoints) == 288
    rec = load_recording(tiny_recording)
    s = summarize(rec)
    assert s["by_grasp_object"] == {
        "power/box": 12,
        "power/large_sphere": 12,
        "precision/box": 12,
        "precision/small_sphere": 12,
    }
    assert set(s["by_camera"]) == {"left", "right"}
    # The learner's six sequences: babbling, and handling an object, whose
    # grasp it knows (format 1.1's own grasps, `actor=self`).
    truth = json.loads((tiny_recording / "truth" / "truth.json").read_text())
    kinds = {seq: t for t in truth["trials"] for seq in t["sequences"]}
    learner = rec.select(role=SELF_OBSERVATION)
    assert len(learner) == 6 and s["by_role"].get("self", 0) + s["by_role"]["own"] == 6
    assert sum(s["own_by_grasp_object"].values()) == s["by_role"]["own"]
    for seq in rec.sequences:
        trial = kinds[seq.sequence]
        assert seq.actor == ("other" if trial["kind"] == "demo" else "self")
        assert (
            seq.role == {"demo": "demonstration", "handle": "own", "babble": "self"}[trial["kind"]]
        )
        assert seq.grasp == (None if trial["kind"] == "babble" else trial["grasp"])


def test_truth_holds_affordances_and_glove_angles_within_range(tiny_recording):
    truth = json.loads((tiny_recording / "truth" / "truth.json").read_text())
    assert truth["affordances"] == {k: list(v) for k, v in world.AFFORDANCES.items()}
    rec = load_recording(tiny_recording)
    for seq in rec.sequences:
        full = read_motor(seq, GLOVE_CHANNELS)
        assert full.shape == (seq.n_frames, 23)
        from mirror_neurons.data.hand import RANGE_HIGH, RANGE_LOW

        assert (full >= RANGE_LOW - 1e-3).all() and (full <= RANGE_HIGH + 1e-3).all()
        assert (tiny_recording / "truth" / "masks" / seq.sequence).is_dir()


def test_inclination_is_the_elevation_of_the_hand_axes():
    t = np.deg2rad(30.0)
    # Distal axis pitched 30 degrees up, radial axis horizontal.
    pitched = np.array([[np.cos(t), 0.0, -np.sin(t)], [0.0, 1.0, 0.0], [np.sin(t), 0.0, np.cos(t)]])
    np.testing.assert_allclose(inclination(pitched), [30.0, 0.0, 60.0], atol=1e-12)
    np.testing.assert_allclose(inclination(np.eye(3)), [0.0, 0.0, 90.0], atol=1e-12)
    # A viewer walking around the table does not change it; a roll does.
    rng = np.random.default_rng(0)
    rot = world._axis_angle(rng.normal(0.0, 1.0, (20, 3)))
    np.testing.assert_allclose(inclination(world.rot_z(73.0) @ rot), inclination(rot), atol=1e-9)
    assert np.abs(inclination(world.rot_x(40.0) @ rot) - inclination(rot)).max() > 10.0


def test_the_grasps_hold_the_hand_differently():
    rng = np.random.default_rng(1)

    def held(grasp):
        return inclination(
            np.array([world.grasp_orientation(grasp, a, rng) for a in range(0, 360, 9)])
        )

    power, prec = held("power"), held("precision")
    # Power from the side, thumb up; precision from above, palm down.
    assert power[:, 1].mean() > 60.0 and abs(power[:, 2].mean()) < 10.0
    assert prec[:, 2].mean() < -45.0 and abs(prec[:, 1].mean()) < 10.0


def test_a_molding_preshape_anticipates_the_grasp_and_changes_nothing_else():
    subject = dataclasses.replace(world.make_subject(np.random.default_rng(3), "p"), tuck=False)
    obj = world.OBJECT_SPECS["box"]

    def reach(grasp, molding):  # 21 frames: frame 11 is t = 0.55, the preshape
        rng = np.random.default_rng(8)
        return world.grasp_trajectory(grasp, obj, subject, rng, 21, 270.0, molding)

    flat = {g: reach(g, 0.0) for g in world.GRASPS}
    molded = {g: reach(g, 0.5) for g in world.GRASPS}
    # One preshape for both grasps: the same draws give the same reach until
    # the closing starts (frame 11), whatever the grasp.
    np.testing.assert_array_equal(flat["power"].angles[:12], flat["precision"].angles[:12])
    gap = np.abs(molded["power"].angles[11] - molded["precision"].angles[11])
    assert gap[[GLOVE_CHANNELS.index(f"{f}_pip") for f in ("ring", "little")]].min() > 15.0
    for g in world.GRASPS:
        a, b = flat[g], molded[g]
        np.testing.assert_allclose(a.angles[[0, -2, -1]], b.angles[[0, -2, -1]], atol=1e-9)
        np.testing.assert_array_equal(a.rotation, b.rotation)
        np.testing.assert_array_equal(a.wrist, b.wrist)
        # Halfway to the final posture at the preshape (up to the joints' range).
        np.testing.assert_allclose(
            np.abs(b.angles[11] - b.angles[-1]).sum(),
            0.5 * np.abs(a.angles[11] - a.angles[-1]).sum(),
            rtol=0.1,
        )
    with pytest.raises(ValueError, match=r"^molding must be in \[0, 1\], not 1.5$"):
        reach("power", 1.5)
    with pytest.raises(ValueError, match=r"^preshape_molding must be in \[0, 1\], not -0.1$"):
        SimulationConfig(preshape_molding=-0.1)


def test_motor_files_hold_the_inclination_of_an_orthonormal_hand(tiny_recording):
    for seq in load_recording(tiny_recording).sequences:
        incl = np.deg2rad(read_motor(seq, INCLINATION_CHANNELS))
        # The elevations' sines are the up vector in the hand frame: a unit vector.
        np.testing.assert_allclose((np.sin(incl) ** 2).sum(axis=1), 1.0, atol=1e-4)


def test_power_grasp_flexes_more_on_small_than_large_objects():
    rng = np.random.default_rng(0)
    subject = world.make_subject(rng, "x")
    zero = np.zeros(23)
    flex = [FLEXION_JOINTS.index(j) for j in ("index_pip", "middle_pip", "ring_pip")]
    small = world.fit_closure("power", subject, 0.025, zero)[flex].mean()
    large = world.fit_closure("power", subject, 0.046, zero)[flex].mean()
    assert small > large + 5.0


def test_precision_grip_aperture_matches_the_object():
    rng = np.random.default_rng(1)
    subject = world.make_subject(rng, "x")
    widths = []
    for radius in (0.021, 0.029):
        post = world.fit_closure("precision", subject, radius, np.zeros(23))
        tips = pose_hand(post, subject.shape).fingertips
        widths.append(np.linalg.norm(0.5 * (tips[1] + tips[2]) - tips[0]))
        # The pads rest on the surface: aperture = diameter + about a finger's thickness.
        assert 2 * radius + 0.005 < widths[-1] < 2 * radius + 0.02
    assert widths[1] - widths[0] == pytest.approx(2 * 0.008, abs=1.5e-3)


def test_flexion_moves_fingertips_towards_the_palm_side():
    open_ = pose_hand(np.zeros(23), HandShape())
    bent = np.zeros(23)
    bent[GLOVE_CHANNELS.index("index_mcp")] = 90.0
    closed = pose_hand(bent, HandShape())
    assert closed.fingertips[1, 2] > open_.fingertips[1, 2] + 0.03  # +z is palmar
    np.testing.assert_allclose(closed.fingertips[2], open_.fingertips[2])  # others still


def _painter(scene, camera, background, lighting):
    """The renderer's reference: every primitive intersected on the rays of
    its whole projected bounding square, painted in order with a strict
    depth test (what `render` computes, without its batching and culling)."""
    from mirror_neurons.data import render as R

    depth = np.full((camera.height, camera.width), np.inf)
    image, labels = background.copy(), np.zeros(depth.shape, np.uint8)
    light = lighting.direction / np.linalg.norm(lighting.direction)
    rays = camera.rays()

    def capsule(rd, a, b, r):
        ba, oa, baba, baoa, qc, end_a, end_b = R._capsule_terms(a, b, r)
        flat = rd.reshape(-1, 3)
        n = len(flat)
        t = R._hit_capsules(
            R._dots(flat, ba),
            R._dots(flat, oa),
            *(np.full(n, x) for x in (baba, baoa, qc, end_a, end_b)),
        ).reshape(rd.shape[:-1])

        def normal(sel):
            k = int(sel.sum())
            return R._capsule_normals(
                rd[sel], t[sel], np.tile(a, (k, 1)), np.tile(ba, (k, 1)), np.full(k, baba)
            )

        return t, normal

    prims = [
        (
            0.5 * (camera.to_camera(a) + camera.to_camera(b)),
            0.5 * np.linalg.norm(camera.to_camera(b) - camera.to_camera(a)) + r,
            rgb,
            lab,
            capsule,
            (camera.to_camera(a), camera.to_camera(b), r),
        )
        for a, b, r, rgb, lab in scene.capsules
    ]
    prims += [
        (
            camera.to_camera(c),
            rad.max(),
            rgb,
            lab,
            R._hit_ellipsoid,
            (camera.to_camera(c), camera.rotation @ ax, rad),
        )
        for c, ax, rad, rgb, lab in scene.ellipsoids
    ]
    prims += [
        (
            camera.to_camera(c),
            r,
            rgb,
            lab,
            R._hit_ellipsoid,
            (camera.to_camera(c), np.eye(3), np.full(3, r)),
        )
        for c, r, rgb, lab in scene.spheres
    ]
    prims += [
        (
            camera.to_camera(c),
            np.linalg.norm(half),
            rgb,
            lab,
            R._hit_box,
            (camera.to_camera(c), camera.rotation @ ax, half),
        )
        for c, ax, half, rgb, lab in scene.boxes
    ]
    for center, radius, rgb, lab, hit, args in prims:
        square = R._square(camera, center, radius)
        if square is None:
            continue
        v0, v1, u0, u1 = square
        t, normal = hit(rays[v0:v1, u0:u1], *args)
        win = t < depth[v0:v1, u0:u1]
        if win.any():
            shade = lighting.ambient + lighting.diffuse * np.clip(normal(win) @ light, 0, 1)
            depth[v0:v1, u0:u1][win] = t[win]
            image[v0:v1, u0:u1][win] = shade[:, None] * np.asarray(rgb)
            labels[v0:v1, u0:u1][win] = lab
    return image, labels


def test_renderer_matches_a_painter_of_whole_bounding_squares():
    # Hands of the world from random viewpoints, and long capsules anywhere
    # in view (off the optical axis, across the image, near the eye), where
    # the renderer's tighter search region would be first to miss a pixel.
    from mirror_neurons.data.render import Lighting, Scene, look_at, render

    rng = np.random.default_rng(5)
    subject = world.make_subject(rng, "s1")
    checked = 0
    for trial in range(12):
        grasp = world.GRASPS[trial % 2]
        obj = world.OBJECT_SPECS[world.OBJECTS[trial % 3]]
        traj = world.grasp_trajectory(grasp, obj, subject, rng, 5)
        camera = look_at(
            np.array([0, 0, 0.06]),
            rng.uniform(0, 360),
            rng.uniform(10, 70),
            rng.uniform(0.3, 0.6),
            175.0,
            96,
        )
        scene = world.hand_scene(traj, int(rng.integers(5)), subject, obj, rng.uniform(0, 90))
        for _ in range(20):
            a = rng.uniform(-0.25, 0.25, 3) + [0, 0, 0.06]
            scene.capsules.append(
                (
                    a,
                    a + rng.normal(0, 0.15, 3),
                    rng.uniform(0.003, 0.08),
                    tuple(rng.uniform(0, 255, 3)),
                    2,
                )
            )
        background = rng.uniform(0, 255, (96, 96, 3))
        lighting = Lighting(np.array([-0.3, -0.6, -0.75]), 0.45, 0.55)
        image, labels = render(scene, camera, background, lighting)
        ref_image, ref_labels = _painter(scene, camera, background, lighting)
        np.testing.assert_array_equal(labels, ref_labels)
        np.testing.assert_allclose(image, ref_image, rtol=0, atol=1e-9)
        checked += int((labels > 0).sum())
    assert checked > 12 * 500  # the scenes were in view
    empty = render(Scene(), camera, background, lighting)
    np.testing.assert_array_equal(empty[0], background)


def test_the_shifted_world_is_another_labs_and_the_default_is_unchanged(tmp_path):
    # The default world is the design's defaults; `shifted` (data/world.py,
    # WORLDS) changes cameras, people and light as declared, and only those.
    assert SimulationConfig.world("default") == SimulationConfig()
    config = SimulationConfig.tiny(**world.WORLDS["shifted"])
    changed = {f.name for f in dataclasses.fields(SimulationConfig)
               if getattr(config, f.name) != getattr(SimulationConfig.tiny(), f.name)}  # fmt: skip
    assert changed == {"rig", "people", "lighting"}
    rec_path = simulate(tmp_path / "rec", seed=2, config=config, workers=1, progress=False)
    rec = load_recording(rec_path)
    truth = json.loads((rec_path / "truth" / "truth.json").read_text())
    rig, people = config.rig, config.people
    assert {s.size for s in rec.sequences} == {(rig.size, rig.size)} == {(160, 160)}
    demos = rec.select(role="demonstration")
    for v, (azimuth, elevation) in enumerate(zip(rig.viewpoints, rig.elevations, strict=True)):
        seqs = [s for s in demos if s.viewpoint == f"v{v}"]
        assert seqs and {float(s.metadata["azimuth"]) for s in seqs} == {azimuth}
        assert {float(s.metadata["elevation"]) for s in seqs} == {elevation}
    learner = rec.select(role=SELF_OBSERVATION)
    lo, hi = rig.babble_elevation
    assert all(lo <= float(s.metadata["elevation"]) <= hi for s in learner)
    for s in truth["subjects"].values():
        assert people.scale[0] <= s["scale"] <= people.scale[1]
        assert people.finger_scale[0] <= s["finger_scale"] <= people.finger_scale[1]
        assert people.side_deg[0] <= s["side_deg"] <= people.side_deg[1]
    assert {s["finger_scale"] for s in truth["subjects"].values()} != {1.0}
    assert truth["config"]["rig"]["elevations"] == list(rig.elevations)


def test_an_unknown_world_is_refused_naming_the_worlds():
    with pytest.raises(ValueError, match=r"^world must be one of default, shifted, not 'moon'$"):
        SimulationConfig.world("moon")
    with pytest.raises(ValueError, match=r"^elevations must give one elevation per viewpoint "
                                         r"\(6\), not 2$"):  # fmt: skip
        world.RigConfig(elevations=(10.0, 20.0))


@pytest.mark.parametrize("command", ["simulate", "reproduce"])
def test_the_commands_name_the_worlds_they_know(tmp_path, capsys, command):
    from mirror_neurons.reports.cli import main

    out = tmp_path / "out"
    with pytest.raises(SystemExit) as code:
        where = [str(out)] if command == "simulate" else ["--out", str(out)]
        main([command, *where, "--world", "moon"])
    assert code.value.code == 2
    assert "argument --world: invalid choice: 'moon' (choose from 'default', 'shifted')" in (
        capsys.readouterr().err
    )
    assert not out.exists()


def test_frames_rendered_together_are_each_frame_rendered_alone():
    # render_frames lays a sequence's frames end to end; every pixel must be
    # what render gives the frame alone (labels and colours to the bit), the
    # object hidden behind the hand or not, on both worlds' cameras.
    from mirror_neurons.data.render import Lighting, render, render_frames

    rng = np.random.default_rng(11)
    checked = 0
    for name in ("default", "shifted"):
        config = SimulationConfig.world(name)
        subjects, jobs, seeds = recording_design(4, config)
        for i in np.linspace(0, len(jobs) - 1, 6).round().astype(int):
            job = jobs[i]
            subject = subjects[job.subject]
            obj = world.OBJECT_SPECS[job.object] if job.object else None
            traj = world.grasp_trajectory(job.grasp or "power", obj or world.OBJECT_SPECS["box"],
                                          subject, rng, 5)  # fmt: skip
            scenes = world.hand_scenes(traj, subject, obj, rng.uniform(0, 90))
            cams = world.rig_cameras(config.rig, job.azimuth, job.elevation, rng)
            lighting = Lighting(np.array([-0.3, -0.6, -0.75]), 0.45, 0.55)
            for occludes in (True, False):
                for cam in cams.values():
                    bg = rng.uniform(0, 255, (cam.height, cam.width, 3))
                    images, labels = render_frames(scenes, cam, bg, lighting, occludes)
                    for k, scene in enumerate(scenes):
                        image, label = render(scene, cam, bg, lighting, occludes)
                        np.testing.assert_array_equal(labels[k], label)
                        np.testing.assert_array_equal(images[k], image)
                        checked += int((label == 3).sum() > 0)
    assert checked > 50  # the objects were in view


def test_a_video_recording_holds_the_pixels_of_a_png_one(tmp_path):
    # The default writes a sequence as one lossless video; a PNG recording of
    # the same seed reads back the same pixels, frame by frame.
    from mirror_neurons.data.recording import read_frames

    video = simulate(tmp_path / "v", seed=3, config=SMALL, workers=1, progress=False)
    png = simulate(tmp_path / "p", seed=3, config=dataclasses.replace(SMALL, frame_format="png"),
                   workers=1, progress=False)  # fmt: skip
    a, b = load_recording(video), load_recording(png)
    assert [s.frames.suffix for s in a.sequences] == [".avi"] * len(a.sequences)
    assert all(s.frames.is_dir() for s in b.sequences)
    for sa, sb in zip(a.sequences, b.sequences, strict=True):
        assert sa.sequence == sb.sequence
        np.testing.assert_array_equal(read_frames(sa), read_frames(sb))
    with pytest.raises(ValueError, match=r"frame_format must be one of video, png, not 'gif'"):
        SimulationConfig(frame_format="gif")


def test_the_hand_posed_at_once_is_the_hand_posed_joint_by_joint():
    # pose_hand poses the five digits together; a joint-by-joint chain of
    # rotations (the kinematics as written per finger) gives the same ends.
    from mirror_neurons.data.hand import (
        CHANNEL_INDEX,
        FINGERS,
        RANGE_HIGH,
        RANGE_LOW,
        rot_x,
        rot_y,
        rot_z,
    )

    rng = np.random.default_rng(2)
    shape = HandShape(1.08, 0.009, 0.95)
    for angles in rng.uniform(RANGE_LOW, RANGE_HIGH, (25, 23)):
        ch = {c: angles[i] for c, i in CHANNEL_INDEX.items()}
        s, ends = shape.scale, []
        for f in FINGERS:
            if f == "thumb":
                p = np.array(shape.thumb_cmc) * s
                frame = (rot_z(30 + 0.6 * ch["thumb_abduction"])
                         @ rot_y(-(10 + 0.45 * ch["thumb_rotation"]))
                         @ rot_x(20 + 0.8 * ch["thumb_rotation"]))  # fmt: skip
            else:
                gain = {"index": 0.0, "middle": 0.0, "ring": 0.4, "little": 1.0}[f]
                arch = ch["palm_arch"] * gain
                abd = {"index": ch["index_abduction"], "middle": 0.0, "ring": -ch["ring_abduction"],
                       "little": -ch["little_abduction"]}[f]  # fmt: skip
                p = np.array(shape.knuckles[f]) * s + [0, 0, s * 0.012 * np.sin(np.deg2rad(arch))]
                frame = rot_z(shape.rest_splay_deg[f] + abd) @ rot_x(-arch)
            for seg, joint in enumerate(
                ("cmc", "mcp", "ip") if f == "thumb" else ("mcp", "pip", "dip")
            ):
                frame = frame @ rot_y(-ch[f"{f}_{joint}"])
                q = p + s * shape.lengths[f][seg] * shape.finger_scale * frame[:, 0]
                ends.append((p, q))
                p = q
        geo = pose_hand(angles, shape)
        np.testing.assert_allclose(geo.capsule_a, [a for a, _ in ends], rtol=0, atol=1e-15)
        np.testing.assert_allclose(geo.capsule_b, [b for _, b in ends], rtol=0, atol=1e-15)
    both = pose_hand(rng.uniform(RANGE_LOW, RANGE_HIGH, (3, 4, 23)), shape)
    assert both.capsule_a.shape == (3, 4, 15, 3) and both.fingertips.shape == (3, 4, 5, 3)


def test_the_compiled_renderer_is_the_reference_painter_on_random_scenes():
    # render_frames' compiled loops against render on what a hand seldom
    # gives: long capsules anywhere in view (near the eye, across the image,
    # flat in the image's rows), spheres, ellipsoids and boxes of any
    # orientation, and a box square to the camera (an odd image's middle
    # column of rays runs exactly parallel to two of its slabs), colours and
    # labels to the bit.
    from mirror_neurons.data.render import Lighting, Scene, look_at, render, render_frames

    rng = np.random.default_rng(17)
    lighting = Lighting(np.array([-0.3, -0.6, -0.75]), 0.45, 0.55)
    camera = look_at(np.array([0, 0, 0.06]), 0.0, 0.0, 0.4, 175.0, 63)
    assert (camera.rays()[:, 31, 0] == 0).all() and set(camera.rotation.ravel()) == {-1, 0, 1}
    scenes = []
    for _ in range(8):
        scene = Scene()
        for _ in range(12):
            a = rng.uniform(-0.2, 0.2, 3) + [0, 0, 0.06]
            b = a + rng.normal(0, 0.15, 3)
            if rng.uniform() < 0.25:
                b[2] = a[2]  # level with the optical centre's row: flat in the image
            scene.capsules.append((a, b, rng.uniform(0.003, 0.06), tuple(rng.uniform(0, 255, 3)),
                                   int(rng.integers(1, 3))))  # fmt: skip
        for _ in range(2):
            axes = np.linalg.qr(rng.normal(size=(3, 3)))[0]
            center = rng.uniform(-0.1, 0.1, 3) + [0, 0, 0.06]
            scene.ellipsoids.append((center, axes, rng.uniform(0.01, 0.05, 3),
                                     tuple(rng.uniform(0, 255, 3)), 1))  # fmt: skip
            scene.spheres.append((center[::-1].copy(), rng.uniform(0.01, 0.05),
                                  tuple(rng.uniform(0, 255, 3)), 3))  # fmt: skip
        square = np.eye(3) if len(scenes) % 2 else np.linalg.qr(rng.normal(size=(3, 3)))[0]
        center = rng.uniform(-0.05, 0.05, 3) + [0, 0, 0.06]
        scene.boxes.append((center, square, rng.uniform(0.01, 0.06, 3),
                            tuple(rng.uniform(0, 255, 3)), 3))  # fmt: skip
        scenes.append(scene)
    background = rng.uniform(0, 255, (63, 63, 3))
    for occludes in (True, False):
        images, labels = render_frames(scenes, camera, background, lighting, occludes)
        for k, scene in enumerate(scenes):
            image, label = render(scene, camera, background, lighting, occludes)
            np.testing.assert_array_equal(labels[k], label)
            np.testing.assert_array_equal(images[k], image)
        assert {1, 2, 3} <= set(np.unique(labels))
