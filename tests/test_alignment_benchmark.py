"""benchmarks/alignment.py and drake_twin.twin.bop: BOP metrics with symmetries, the
BOP-like frame adapter (on a frame this test renders), and (slow) one quick run."""

from __future__ import annotations

import importlib.util
import json
import pathlib

import numpy as np
import pytest
import trimesh

from drake_twin.episode import CameraInfo, CameraView
from drake_twin.geometry import (CameraIntrinsics, invert, look_at, make_transform, rotation_from_axis_angle,
                                 rotation_from_quaternion)
from drake_twin.twin.bop import (BopError, load_bop_frame, model_points, pose_errors, symmetry_transforms,
                                 write_bop_frame)

_PATH = pathlib.Path(__file__).resolve().parents[1] / "benchmarks" / "alignment.py"
_spec = importlib.util.spec_from_file_location("alignment_benchmark", _PATH)
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def _pose(rng):
    return make_transform(rotation_from_quaternion(rng.normal(size=4)), rng.uniform(-0.5, 0.5, 3))


def test_symmetric_copies_have_zero_mssd_and_rotation_error():
    rng = np.random.default_rng(0)
    X = _pose(rng)
    box = trimesh.creation.box((0.2, 0.1, 0.05))
    points = model_points(box)
    for axis in np.eye(3):  # a half turn of a box is a symmetry: float error only (1e-9 m, 1e-6 rad)
        e = pose_errors(X @ make_transform(rotation_from_axis_angle(axis, np.pi)), X, points,
                        symmetry_transforms("box"))
        assert e.mssd < 1e-9 and e.rotation < 1e-6 and e.translation < 1e-12
    can = trimesh.creation.cylinder(0.03, 0.1)
    spin = X @ make_transform(rotation_from_axis_angle([0, 0, 1], 1.0))
    e = pose_errors(spin, X, model_points(can), symmetry_transforms("axial"))
    # 1-degree discretisation: a rim point 36 mm from the axis moves <= 0.3 mm; rotation <= 0.5 deg
    assert e.mssd < 3e-4 and e.rotation < np.radians(0.5)
    e = pose_errors(spin, X, model_points(can), symmetry_transforms("none"))
    assert e.rotation == pytest.approx(1.0, abs=1e-9)  # an asymmetric object counts the spin in full
    assert e.mssd == pytest.approx(2 * np.sin(0.5) * np.hypot(0.03, 0.0), rel=0.02)  # the rim's chord, 2 % sampling
    assert len(symmetry_transforms("cube")) == 24 and np.allclose(symmetry_transforms("cube")[0], np.eye(4))


def test_adds_passes_a_box_turned_90_degrees_and_mssd_does_not():
    """The issue's point: ADD-S cannot see a box turned a quarter about its long axis."""
    box = trimesh.creation.box((0.2, 0.1, 0.08))
    X = np.eye(4)
    e = pose_errors(make_transform(rotation_from_axis_angle([1, 0, 0], np.pi / 2)), X, model_points(box),
                    symmetry_transforms("box"))
    # surfaces 1 cm apart at most: ADD-S a few mm (< 10 % of the 0.24 m diameter) ...
    assert e.adds < 0.1 * e.diameter
    # ... while the corners move ~7 cm (MSSD = |(0, .05, .04) - (0, -.04, .05)| = 0.0906 m, 1 % sampling)
    assert e.mssd == pytest.approx(np.hypot(0.09, 0.01), rel=0.01) and not e.mssd_ok()
    assert e.rotation == pytest.approx(np.pi / 2, abs=1e-9)


def test_scale_counts_in_the_surface_distances():
    box = trimesh.creation.box((0.2, 0.1, 0.05))
    A = np.diag([1.1, 1.1, 1.1, 1.0])  # 10 % too large about the centre
    e = pose_errors(A, np.eye(4), model_points(box), symmetry_transforms("none"))
    # the farthest point (a corner, 0.1146 m from the centre) moves 10 % of that; rotation is untouched
    assert e.mssd == pytest.approx(0.1 * np.linalg.norm([0.1, 0.05, 0.025]), rel=1e-6) and e.rotation < 1e-9


def test_bad_metric_inputs_raise_clear_errors():
    with pytest.raises(BopError, match="unknown symmetry 'spherical'.*axial"):
        symmetry_transforms("spherical")
    with pytest.raises(BopError, match=r"\(4, 4\)"):
        pose_errors(np.eye(3), np.eye(4), np.zeros((10, 3)), symmetry_transforms("none"))
    with pytest.raises(BopError, match="not finite"):
        pose_errors(np.full((4, 4), np.nan), np.eye(4), np.ones((10, 3)), symmetry_transforms("none"))


def test_estimate_of_generated_mesh_maps_back_to_the_true_pose():
    rng = np.random.default_rng(3)
    X_WO, c_O, extent = _pose(rng), np.array([0.01, -0.02, 0.05]), 0.18
    A = bench.similarity_of_true_model(X_WO @ make_transform(None, c_O), extent, c_O, extent)
    np.testing.assert_allclose(A, X_WO, atol=1e-12)  # exact algebra: float error only


def test_generated_mesh_is_unit_scale_and_recentred():
    mesh = trimesh.creation.box((0.2, 0.1, 0.05))
    mesh.apply_translation((0.3, 0.0, 0.025))
    gen, c_O, extent = bench.generated_mesh(mesh.subdivide().subdivide(), np.random.default_rng(1))
    np.testing.assert_allclose(c_O, [0.3, 0.0, 0.025], atol=1e-12)
    assert extent == pytest.approx(0.2)
    # unit largest extent within the +-3 % anisotropic scale and 0.5 % vertex noise
    assert abs(np.max(gen.extents) - 1.0) < 0.05 and np.abs(gen.bounds.mean(axis=0)).max() < 0.03


def test_generated_mesh_of_a_seam_split_box_has_no_cracks():
    # a textured OBJ loads split along its UV seams: here every triangle of a box loose
    box = trimesh.creation.box((0.2, 0.15, 0.1))
    loose = trimesh.Trimesh(box.vertices[box.faces.ravel()], np.arange(36).reshape(-1, 3), process=False)
    assert len(loose.split(only_watertight=False)) == 12
    gen, _, _ = bench.generated_mesh(loose, np.random.default_rng(0))
    # welded before it is remeshed and smoothed: one closed surface, as a generator outputs
    # (unwelded, the smoothing pulled the pieces apart: 12 of them and a view into the box)
    assert len(gen.split(only_watertight=False)) == 1 and gen.is_watertight
    # the volume of the unit-scale box (1 x 0.75 x 0.5 = 0.375) less the smoothing's rounding
    # of the edges and corners, +-3 % anisotropic scale: within 20 % (measured 0.320; unwelded
    # the pieces enclosed 0.171)
    assert gen.volume == pytest.approx(0.375, rel=0.2)


@pytest.fixture
def bop_folder(tmp_path):
    """A rendered BOP-like frame of a 12 x 8 x 5 cm box 0.6 m from the camera."""
    from drake_twin.twin.render import MeshRenderer

    mesh = trimesh.creation.box((0.12, 0.08, 0.05)).subdivide().subdivide()
    mesh_path = tmp_path / "box.obj"
    mesh_path.write_text(trimesh.exchange.obj.export_obj(mesh, include_normals=True))
    K = CameraIntrinsics(320, 240, 300.0, 300.0, 160.0, 120.0)
    X_WO = make_transform(rotation_from_axis_angle([0.3, 0.2, 1.0], 0.7), [0.4, 0.05, 0.1])
    X_WC = look_at([0.9, 0.3, 0.45], [0.4, 0.05, 0.1])
    depth = MeshRenderer(mesh).render_depth(invert(X_WO) @ X_WC, K)
    color = np.full((240, 320, 3), 90, np.uint8)
    color[..., 0] = 200
    view = CameraView(color, depth, CameraInfo(K, X_WC))
    folder = write_bop_frame(tmp_path / "frame", view, np.isfinite(depth), X_WO, mesh_path, symmetry="box")
    return folder, view, X_WO


def test_bop_frame_round_trip(bop_folder):
    folder, view, X_WO = bop_folder
    frame = load_bop_frame(folder)
    assert json.loads((folder / "gt.json").read_text())["unit"] == "mm"
    np.testing.assert_allclose(frame.X_WO, X_WO, atol=1e-9)  # stored as float mm: exact but for float error
    np.testing.assert_allclose(frame.view.X_WC, view.X_WC, atol=1e-12)
    assert frame.view.intrinsics == view.intrinsics and frame.symmetry == "box" and frame.label == "box"
    seen = np.isfinite(view.depth)
    np.testing.assert_array_equal(frame.mask, seen)
    # uint16 millimetres: rounding error <= 0.5 mm
    assert np.nanmax(np.abs(frame.view.depth[seen] - view.depth[seen])) <= 0.0005 + 1e-6
    assert np.all(np.isnan(frame.view.depth[~seen]))
    assert tuple(frame.view.color[0, 0]) == (200, 90, 90)  # RGB order survives OpenCV's BGR


def test_bop_frame_errors_name_the_problem(bop_folder):
    folder = bop_folder[0]
    gt = json.loads((folder / "gt.json").read_text())
    (folder / "gt.json").write_text(json.dumps(gt | {"unit": "inch"}))
    with pytest.raises(BopError, match="unit 'inch' is not one of.*mm"):
        load_bop_frame(folder)
    (folder / "gt.json").write_text(json.dumps(gt | {"mesh": "missing.obj"}))
    with pytest.raises(BopError, match="missing.obj' does not exist"):
        load_bop_frame(folder)
    (folder / "mask.png").unlink()
    with pytest.raises(BopError, match="mask 'mask.png' is missing"):
        load_bop_frame(folder)


def test_benchmark_runs_on_a_bop_frame(bop_folder):
    """The real-data path end to end on the rendered frame (noise-free, the true mesh)."""
    label, res = bench.run_bop(bop_folder[0])
    row = res["two_stage"][0]
    # noise-free depth of the true mesh: the two-stage pose is well inside BOP's 10 % (measured ~0.01)
    assert label == "box" and row["ok"] and row["mssd"] < 0.05, row


def test_mcnemar_p_matches_the_exact_binomial_tail():
    """Exact values: 5 gained and none lost is 2 / 2**5; 1 against 9 is 2 (C(10,0) + C(10,1)) / 2**10;
    a near-even split and no discordant trial at all give 1."""
    assert bench.mcnemar_p(5, 0) == pytest.approx(0.0625, abs=1e-12)
    assert bench.mcnemar_p(1, 9) == pytest.approx(2 * 11 / 1024, abs=1e-12)
    assert bench.mcnemar_p(9, 1) == bench.mcnemar_p(1, 9)  # two-sided
    assert bench.mcnemar_p(4, 5) == 1.0 and bench.mcnemar_p(0, 0) == 1.0
    with pytest.raises(ValueError, match="counts must be >= 0"):
        bench.mcnemar_p(-1, 2)


def test_paired_counts_gained_and_lost_trials_by_trial_id():
    """Matched by trial, not by list position; the time ratio is the candidate's total over the baseline's."""
    base = [{"trial": t, "ok": ok, "time": 2.0} for t, ok in [(0, True), (1, False), (2, True), (3, False)]]
    cand = [{"trial": t, "ok": ok, "time": 1.5} for t, ok in [(3, True), (2, False), (1, True), (0, True)]]
    c = bench.paired(base, cand)
    assert (c["n"], c["base"], c["candidate"], c["gained"], c["lost"]) == (4, 2, 3, [1, 3], [2])
    assert c["p"] == 1.0 and c["time_ratio"] == pytest.approx(0.75, abs=1e-12)
    line = [x.strip() for x in bench.paired_line("mug", "free", c).split("|")]
    assert line[3:10] == ["4", "2", "3", "2 (1, 3)", "1 (2)", "1.00", "0.75"]
    with pytest.raises(ValueError, match="cover different trials"):
        bench.paired(base, cand[:3])


def test_paired_run_of_the_same_config_reproduces_the_baseline(bop_folder):
    """The candidate sees the baseline's inputs and a fresh generator of the same seed: with the
    default config as the candidate, its pose is the baseline's bit for bit (any difference in a
    real comparison is the config's, not the pairing's)."""
    from drake_twin.twin.align import AlignConfig

    _, res = bench.run_bop(bop_folder[0], candidate=AlignConfig())
    base, cand = res["two_stage"][0], res["candidate"][0]
    assert np.array_equal(base["X_est"], cand["X_est"]) and base["scale"] == cand["scale"]
    assert bench.paired(res["two_stage"], res["candidate"])["gained"] == []


def test_compare_option_rejects_bad_overrides_before_running(capsys):
    """A misspelt key or a non-mapping is a clear error with exit status 2, before any trial runs."""
    assert bench.main(["--rows", "mug:free", "--compare", "{fine_turns: 3}"]) == 2
    err = capsys.readouterr().err
    assert "unknown key 'fine_turns'" in err and "fine_turn_top_k" in err  # names the valid keys
    assert bench.main(["--rows", "mug:free", "--compare", "[3]"]) == 2
    assert "expected a non-empty mapping" in capsys.readouterr().err


@pytest.mark.slow
def test_quick_benchmark_row_succeeds(tmp_path):
    """One free mug trial: the two-stage method meets MSSD < 10 % of the diameter."""
    out = tmp_path / "alignment.md"
    assert bench.main(["--quick", "--out", str(out)]) == 0
    row = next(line for line in out.read_text().splitlines() if line.startswith("| mug (ycb_mug, none) | free"))
    assert float(row.split("|")[4]) == 100.0  # measured MSSD 0.03 of the diameter
    assert out.with_suffix(".png").stat().st_size > 10_000  # the chart was drawn (a blank PNG is ~3 kB)


def test_transferred_texture_carries_the_print():
    """The generated mesh's texture (Hunyuan3D-Paint's stand-in) shows the true mesh's print
    where the true mesh has it: rendered at the same pose, the holes face of the printed
    brick correlates with the truth (select.color_agreement, the selection's own measure)."""
    from test_align import printed_brick

    from drake_twin.geometry import CameraIntrinsics
    from drake_twin.twin.align.coarse import CropView
    from drake_twin.twin.align.select import color_agreement
    from drake_twin.twin.render import MeshRenderer

    true = printed_brick()
    true.apply_scale(0.0777)
    rng = np.random.default_rng(4)
    mesh_G, c_O, extent = bench.generated_mesh(true, rng)
    textured = bench.transfer_texture(mesh_G, true, c_O, extent, rng)
    assert isinstance(textured.visual, trimesh.visual.TextureVisuals) and len(textured.faces) == len(mesh_G.faces)
    assert bench.transfer_texture(mesh_G, trimesh.creation.box((0.1, 0.1, 0.1)), c_O, extent, rng) is mesh_G
    K = CameraIntrinsics(160, 120, 400.0, 400.0, 79.5, 59.5)
    X_OC = look_at(c_O + [0.12, -0.1, 0.25], c_O)  # holes (+z) face up, in view
    X_GC = X_OC.copy()
    X_GC[:3, 3] -= c_O
    depth_t = MeshRenderer(true).render_depth(X_OC, K)
    u, v = np.meshgrid(np.arange(160.0), np.arange(120.0))
    rays = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones_like(u)], axis=-1)
    crop = CropView(K, X_OC, np.isfinite(depth_t), depth_t, np.zeros((120, 160), bool),
                    MeshRenderer(true).render_color(X_OC, K), rays)
    renderer_G = MeshRenderer(textured)
    same = color_agreement(renderer_G.render_color(X_GC, K, scale=extent), renderer_G.render_depth(X_GC, K, scale=extent),
                           crop)
    blank = MeshRenderer(mesh_G)
    flat = color_agreement(blank.render_color(X_GC, K, scale=extent), blank.render_depth(X_GC, K, scale=extent), crop)
    # measured 0.59 vs -0.05 (0.17 vs 0.06 before the correlation was pooled over the groups:
    # the holes face, the only one with print, now counts by its contrast, the plain faces'
    # noise little): the blurred, shifted texture agrees where the bare mesh (its facets'
    # shading only) does not
    assert same > 0.4 and same - flat > 0.3 and abs(flat) < 0.15, (same, flat)


def test_rows_option_selects_and_rejects_names():
    table = [("mug", "ycb_mug", None, None, False), ("mug", "ycb_mug", None, None, True)]
    assert bench.select_rows(table, ["mug:held"]) == [table[1]]
    with pytest.raises(SystemExit, match=r"unknown row\(s\) \['cup:free'\]; valid rows: \['mug:free', 'mug:held'\]"):
        bench.select_rows(table, ["cup:free"])


def test_table_line_counts_unreachable_held_trials():
    """A held trial without a reachable grasp is left out of the rates and said so."""
    row = {"ok": True, "mssd": 0.02, "add": 0.002, "adds": 0.001, "rot": 0.01, "trans": 0.001, "rmse": 0.002,
           "time": 1.0, "coarse": 0.5}
    line = bench.table_line("mug", "held", {"two_stage": [row], "direct": [dict(row, ok=False)], "skipped": 0,
                                            "unreachable": 2}, "–")
    cells = [c.strip() for c in line.split("|")]
    assert cells[3] == "1 (+2 unreachable)" and cells[4] == "100.0" and cells[5] == "0.0"  # exact counts


def test_table_line_reports_the_vsd_share_and_the_failures_vsd():
    """The VSD column: the share of trials under BOP's 0.3 per method, and of the two-stage
    MSSD failures how many are under it, with their VSD values (exact counts)."""
    row = {"ok": True, "mssd": 0.02, "add": 0.002, "adds": 0.001, "rot": 0.01, "trans": 0.001, "rmse": 0.002,
           "time": 1.0, "coarse": 0.5, "vsd": 0.05}
    two_stage = [row, dict(row, ok=False, vsd=0.12), dict(row, ok=False, vsd=0.4), row]
    line = bench.table_line("mug", "held", {"two_stage": two_stage, "direct": [dict(row, vsd=0.5)], "skipped": 0}, "–")
    assert line.split("|")[-2].strip() == "75.0 / 0.0 (1 of 2: 0.12, 0.40)"


def test_speed_benchmark_draws_the_table_i_held_observations():
    """benchmarks/align_speed.py times the alignment on Table I's own observations: its held
    draw of a trial is the one alignment.run_row makes (same rng, same grasp samples)."""
    import sys
    import zlib

    from drake_twin.world import build_world, load_scenario

    sys.path.insert(0, str(_PATH.parent))
    try:
        import align_speed
    finally:
        sys.path.remove(str(_PATH.parent))
    trial, _, mask, X_WO, *_ = next(align_speed._trials("blue_cup", True, 1, 0))
    world = build_world(load_scenario(bench._scenario("blue_cup", True)))
    mesh = trimesh.load(world.objects["target"].visual_mesh, force="mesh")
    rng = np.random.default_rng([0, trial, zlib.crc32(b"blue_cup"), 1])
    X_expected, _, _ = bench.held_pose(world, bench.grasp_samples(mesh), rng)
    # the same computation on the same draws: equal up to float error
    np.testing.assert_allclose(X_WO, X_expected, atol=1e-9)
    assert mask.any()


def test_wrist_turned_view_moves_the_held_object_with_the_tool():
    """The second view of a held object: the motion is the wrist's turn about the tool's
    approach axis (the tool origin and that axis stay put, the turn is 90 degrees, to
    1e-6), the world's object is where the motion puts it, and the new view shows it."""
    import zlib

    from drake_twin.geometry import rotation_angle
    from drake_twin.world import build_world, load_scenario
    from drake_twin.world.kinematics import tool_pose

    world = build_world(load_scenario(bench._scenario("blue_cup", True)))
    mesh = trimesh.load(world.objects["target"].visual_mesh, force="mesh")
    rng = np.random.default_rng([0, 0, zlib.crc32(b"blue_cup"), 1])
    X_WO, _, grasp = bench.held_pose(world, bench.grasp_samples(mesh), rng)
    X_WT = tool_pose(world)
    world.set_object_poses({"target": X_WO})
    bench._view(world, rng, X_WO[:3, 3])
    moved, X_WO_after = bench.wrist_turned_view(world, X_WO, grasp, 90.0, np.random.default_rng(1))
    X_WT_after = tool_pose(world)
    np.testing.assert_allclose(moved.X_moved @ X_WT, X_WT_after, atol=1e-9)
    np.testing.assert_allclose(X_WT_after[:3, 3], X_WT[:3, 3], atol=1e-6)
    np.testing.assert_allclose(X_WT_after[:3, 2], X_WT[:3, 2], atol=1e-6)
    assert abs(np.degrees(rotation_angle(moved.X_moved[:3, :3])) - 90.0) < 1e-6
    np.testing.assert_allclose(world.object_poses()["target"], X_WO_after, atol=1e-9)
    assert moved.observation.mask.any()


def test_speed_benchmark_rejects_an_unknown_texture_choice(capsys):
    """--texture names the generated meshes' texture: a typo is an argparse error (exit 2)
    naming the valid choices, before any row runs."""
    import sys

    sys.path.insert(0, str(_PATH.parent))
    try:
        import align_speed
    finally:
        sys.path.remove(str(_PATH.parent))
    with pytest.raises(SystemExit) as exit_info:
        align_speed.main(["--texture", "painted"])
    assert exit_info.value.code == 2
    assert "invalid choice: 'painted' (choose from 'none', 'transferred')" in capsys.readouterr().err


def test_vsd_counts_only_what_the_camera_could_see():
    """``vsd`` on hand-made depth images (metres; NaN = no model / no return), exact
    fractions of pixels: the same surface 0; 3 cm behind the truth (>= tau 2 cm) 1; a
    difference behind an occluder nearer than both by more than delta 0 — the camera saw
    the occluder there, not the object; a difference over a quarter of the silhouette 0.25;
    no model anywhere 1."""
    from drake_twin.twin.bop import vsd

    gt = np.full((20, 20), np.nan)
    gt[:, :10] = 0.50  # the object: the left half of the image
    scene = np.where(np.isfinite(gt), gt, 1.0)  # the table behind it, 1 m away
    assert vsd(gt, gt, scene) == 0.0
    assert vsd(gt + 0.03, gt, scene) == 1.0
    occluded = scene.copy()
    occluded[:10] = 0.40  # an occluder in front of the top half of everything
    est = gt.copy()
    est[:10] += 0.03  # the estimate differs only behind it
    assert vsd(est, gt, occluded) == 0.0
    est = gt.copy()
    est[:5] += 0.03  # differs in a quarter of the truth's (and its own) visible pixels
    assert vsd(est, gt, scene) == 0.25
    empty = np.full_like(gt, np.nan)
    assert vsd(empty, empty, scene) == 1.0
    with pytest.raises(BopError, match="three \\(H, W\\) depth images"):
        vsd(gt, gt[:5], scene)
    with pytest.raises(BopError, match="tau > 0"):
        vsd(gt, gt, scene, tau=0.0)


def test_a_hidden_handle_turned_the_wrong_way_fails_mssd_not_vsd():
    """The benchmark's ``VisibleSurface`` (the true model rendered at the truth and at an
    estimate in the trial's camera): a mug whose handle points straight away from the
    camera, estimated with the handle turned 30 degrees about the body axis — still behind
    the body — has an MSSD over twice BOP's 10 % of the diameter (the handle's tip moves
    3.6 cm; MSSD 0.27 of it) and a VSD of almost 0 (measured 0.0008: the body's silhouette
    is the same, the handle unseen either way). Turned into view (180 degrees, in front of the body) the handle
    shows: VSD 0.125 (its pixels' depths 1.5-3 cm off the body's; a pixel share, so BOP's
    0.3 still passes a part this small). The truth itself: VSD 0."""
    from drake_twin.twin.render import MeshRenderer

    body = trimesh.creation.cylinder(radius=0.04, height=0.1, sections=64)
    handle = trimesh.creation.box([0.03, 0.012, 0.06], transform=make_transform(None, [0.055, 0.0, 0.0]))
    mug = trimesh.util.concatenate([body, handle])
    # the camera on -x, 45 cm away, level: the handle (+x) points away from it
    X_WC = look_at([-0.45, 0.0, 0.05], [0.0, 0.0, 0.0])
    intrinsics = CameraIntrinsics(320, 240, 300.0, 300.0, 160.0, 120.0)
    renderer = MeshRenderer(mug)
    scene = renderer.render_depth(invert(X_WC), intrinsics)
    scene = np.where(np.isfinite(scene), scene, 2.0).astype(np.float32)  # a wall 2 m away behind it
    view = CameraView(np.zeros((240, 320, 3), np.uint8), scene, CameraInfo(intrinsics, X_WC))
    visible = bench.VisibleSurface(renderer, view, np.eye(4))
    points, sym = model_points(mug), symmetry_transforms("none")
    assert visible(np.eye(4)) == 0.0
    vsds = {}
    for degrees in (30.0, 180.0):
        X = make_transform(rotation_from_axis_angle([0, 0, 1], np.radians(degrees)), np.zeros(3))
        e = pose_errors(X, np.eye(4), points, sym)
        assert e.mssd / e.diameter > 0.2, (degrees, e.mssd / e.diameter)
        vsds[degrees] = visible(X)
    assert vsds[30.0] < 0.02 and 0.08 < vsds[180.0] < 0.2, vsds
