"""ICP refinement on a simulated scan (real EXR files written and read back, real open3d)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from baseline_icp import accept_refinement, refine_pose_icp
from testkit import simulate_root

from binpose.metrics import rotation_error_deg
from binpose.refine import (
    BinModel,
    FitScore,
    IcpConfig,
    box_bin_model,
    crop_points_to_bin,
    load_bin_model,
    sample_bin_model,
)
from binpose.refine.icp import visible_model_points
from binpose.symmetry import BIN_SYMMETRY, NO_SYMMETRY


def _axis_angle(axis, deg: float) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    axis = np.asarray(axis, dtype=np.float64)
    return Rotation.from_rotvec(axis / np.linalg.norm(axis) * np.radians(deg)).as_matrix()


def _perturb(T: np.ndarray, deg: float, mm: float, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    dt = rng.normal(size=3)
    out = T.copy()
    out[:3, :3] = _axis_angle(rng.normal(size=3), deg) @ T[:3, :3]
    out[:3, 3] += dt / np.linalg.norm(dt) * mm
    return out


@pytest.fixture(scope="module")
def sim_scan(tmp_path_factory):
    """One real-like grey-box scan at 172 x 129, its bin.stl and its ground truth."""
    from binpose.scans import read_scan

    root = tmp_path_factory.mktemp("icp") / "sim"
    simulate_root(root, 1, 1, (172, 129), seed=11)
    (txt,) = sorted(root.glob("*/scan_000.txt"))
    scan = read_scan(txt)
    return scan, load_bin_model(Path(txt).parent / "bin.stl")


def _errors(T: np.ndarray, T_gt: np.ndarray) -> tuple[float, float]:
    rot = float(rotation_error_deg(T[:3, :3], T_gt[:3, :3], symmetries=BIN_SYMMETRY))
    return rot, float(np.linalg.norm(T[:3, 3] - T_gt[:3, 3]))


def test_icp_recovers_a_known_perturbation(sim_scan):
    scan, model = sim_scan
    T_gt = scan.T_cam_bin
    T0 = _perturb(T_gt, 5.0, 20.0, seed=3)
    assert _errors(T0, T_gt)[0] > 4.9
    res = refine_pose_icp(scan.xyz[scan.valid], T0, model)
    rot, t = _errors(res.T_cam_bin, T_gt)
    assert res.accepted, res.reason
    assert rot < 1.0 and t < 6.0, (rot, t)  # the seeded scene: 0.02 deg, 3.7 mm
    assert res.refined.fitness > res.initial.fitness
    assert res.refined.cost_mm2 < res.initial.cost_mm2
    R = res.T_cam_bin[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) > 0
    d = res.to_dict()
    assert d["accepted"] is True and d["fitness"] == res.refined.fitness
    assert d["rmse_mm"] == res.refined.rmse_mm


def test_icp_with_the_box_fallback_also_converges(sim_scan):
    scan, model = sim_scan
    box = box_bin_model(model.bounds.T)  # an open box of the mesh's outer size
    res = refine_pose_icp(scan.xyz[scan.valid], _perturb(scan.T_cam_bin, 5.0, 20.0, 4), box)
    rot, t = _errors(res.T_cam_bin, scan.T_cam_bin)
    assert res.accepted and rot < 1.0 and t < 15.0, (rot, t, res.reason)


def test_a_refinement_that_worsens_the_fit_is_rejected(sim_scan):
    """From the true pose, one huge-distance stage drags the model towards the clutter:
    its fit at 8 mm is worse, so the initial pose must come back unchanged."""
    scan, model = sim_scan
    T_gt = scan.T_cam_bin
    cfg = IcpConfig(
        distances_mm=(150.0,), crop_margin_mm=150.0, score_distance_mm=8.0, max_iterations=20
    )
    res = refine_pose_icp(scan.xyz[scan.valid], T_gt, model, cfg)
    assert not res.accepted, res.reason
    assert res.refined.cost_mm2 > res.initial.cost_mm2
    assert np.array_equal(res.T_cam_bin, T_gt)
    assert res.fitness == res.initial.fitness  # diagnostics describe the returned pose


def test_symmetric_start_is_tried_and_the_better_kept(sim_scan):
    """A bin model whose origin is 150 mm off the symmetry axis, started from the flipped
    (R @ diag(-1, -1, 1)) pose: only the symmetric start reaches the physical pose."""
    scan, model = sim_scan
    d = np.array([150.0, 0.0, 0.0])
    shifted = BinModel(model.vertices + d, model.triangles, "shifted")
    T_gt = scan.T_cam_bin
    T_true_shifted = T_gt.copy()
    T_true_shifted[:3, 3] = T_gt[:3, 3] - T_gt[:3, :3] @ d
    T0 = T_true_shifted.copy()
    T0[:3, :3] = _axis_angle([0.6, 0.8, 0.0], 5.0) @ T_true_shifted[:3, :3] @ np.diag([-1, -1, 1])

    def physical_errors(T_shifted_pose):
        T_c = T_shifted_pose.copy()  # the pose of the centred model
        T_c[:3, 3] = T_shifted_pose[:3, 3] + T_shifted_pose[:3, :3] @ d
        return _errors(T_c, T_gt)

    pts = scan.xyz[scan.valid]
    res = refine_pose_icp(pts, T0, shifted, symmetry=BIN_SYMMETRY)
    assert len(res.candidates) == 2
    assert res.refined.cost_mm2 == min(c.cost_mm2 for c in res.candidates)
    rot, t = physical_errors(res.T_cam_bin)
    assert res.accepted and rot < 1.0 and t < 5.0, (rot, t, res.reason)

    alone = refine_pose_icp(pts, T0, shifted, symmetry=NO_SYMMETRY)
    assert len(alone.candidates) == 1
    assert physical_errors(alone.T_cam_bin)[1] > 50.0
    assert alone.fitness < res.fitness


def test_too_few_points_near_the_bin_skips_icp(sim_scan):
    scan, model = sim_scan
    far = scan.T_cam_bin.copy()
    far[:3, 3] += [5000.0, 0.0, 0.0]
    res = refine_pose_icp(scan.xyz[scan.valid], far, model)
    assert not res.accepted and res.initial is None
    assert np.array_equal(res.T_cam_bin, far)
    assert "ICP not run" in res.reason


def test_accept_rule_is_the_truncated_least_squares_cost():
    a = FitScore(fitness=0.5, rmse_mm=3.0, cost_mm2=0.5 * 9 + 0.5 * 64, tau_mm=8.0)
    better = FitScore(fitness=0.8, rmse_mm=3.5, cost_mm2=0.8 * 3.5**2 + 0.2 * 64, tau_mm=8.0)
    assert accept_refinement(a, better, 0.01)
    assert not accept_refinement(better, a, 0.01)
    assert not accept_refinement(a, a, 0.0)  # equal is not better
    with pytest.raises(ValueError, match="different tau"):
        accept_refinement(a, FitScore(0.5, 3.0, 1.0, tau_mm=20.0), 0.0)


def test_box_model_surfaces_and_visibility():
    bounds = ((-300.0, 300.0), (-200.0, 200.0), (-42.0, 68.0))
    box = box_bin_model(bounds)
    assert np.allclose(box.bounds, np.array(bounds).T)
    pts, normals = sample_bin_model(box, 5000, seed=1)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    # every sample lies on one of the box's planes (outer, inner at 15 mm, floor at 15 mm)
    planes_x = np.array([-300, -285, 285, 300.0])
    planes_y = np.array([-200, -185, 185, 200.0])
    planes_z = np.array([-42, -27, 68.0])
    on = (
        (np.abs(pts[:, :1] - planes_x).min(1) < 1e-6)
        | (np.abs(pts[:, 1:2] - planes_y).min(1) < 1e-6)
        | (np.abs(pts[:, 2:] - planes_z).min(1) < 1e-6)
    )
    assert on.all()
    # nothing is sampled inside the cavity's air or the floor slab's inside
    inside_air = (np.abs(pts[:, 0]) < 284) & (np.abs(pts[:, 1]) < 184) & (pts[:, 2] > -26)
    assert not inside_air.any()
    # seen from 1.2 m straight above the opening, the outer bottom is invisible
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # bin z towards the camera
    T[:3, 3] = [0.0, 0.0, 1200.0]
    vis = visible_model_points(box, T, pts)
    bottom = np.abs(pts[:, 2] + 42) < 1e-6
    rim = np.abs(pts[:, 2] - 68) < 1e-6
    assert not vis[bottom].any() and vis[rim].mean() > 0.99
    assert 0.2 < vis.mean() < 0.8
    with pytest.raises(ValueError, match="wall_mm"):
        box_bin_model(((-10, 10), (-10, 10), (0, 5)), wall_mm=15.0)


def test_crop_keeps_the_points_inside_the_expanded_box():
    T = np.eye(4)
    T[:3, 3] = [0.0, 0.0, 1000.0]
    pts = np.array([[0, 0, 1000], [350, 0, 1000], [0, 0, 1200], [-299, 199, 1067.0]])
    bounds = np.array([[-300, -200, -42], [300, 200, 68.0]])
    kept = crop_points_to_bin(pts, T, bounds, margin_mm=20.0)
    assert kept.tolist() == [[0, 0, 1000], [-299, 199, 1067]]


def test_load_bin_model_reports_a_corrupt_file(tmp_path):
    from binpose.errors import ScanFormatError

    bad = tmp_path / "bin.stl"
    bad.write_bytes(b"\x00" * 90)
    with pytest.raises(ScanFormatError, match=r"bin\.stl"):
        load_bin_model(bad)
    with pytest.raises(ScanFormatError, match="not found"):
        load_bin_model(tmp_path / "missing.stl")


def _planes_cloud(seed: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) points and unit normals on three orthogonal faces of a 400 mm box corner."""
    rng = np.random.default_rng(seed)
    pts, nrm = [], []
    for axis in range(3):
        p = rng.uniform(0.0, 400.0, size=(600, 3))
        p[:, axis] = 0.0
        n = np.zeros((600, 3))
        n[:, axis] = 1.0
        pts.append(p)
        nrm.append(n)
    return np.concatenate(pts), np.concatenate(nrm)


def test_point_to_plane_icp_recovers_a_rigid_motion_and_repeats_bit_for_bit():
    from binpose.refine.icp import point_to_plane_icp

    target, normals = _planes_cloud(1)
    T_true = np.eye(4)
    T_true[:3, :3] = _axis_angle([1.0, 2.0, 0.5], 3.0)
    T_true[:3, 3] = [8.0, -5.0, 6.0]
    # the source is the target seen from the moved frame: T_true maps it back
    source = (target - T_true[:3, 3]) @ T_true[:3, :3]
    runs = [point_to_plane_icp(source, target, normals, 50.0, np.eye(4)) for _ in range(3)]
    T, fitness, rmse = runs[0]
    rot, trans = _errors(T, T_true)
    assert rot < 1e-3 and trans < 1e-3, (rot, trans)
    assert fitness == 1.0 and rmse < 1e-3
    for T_k, f_k, r_k in runs[1:]:  # the same sums in the same order: identical bits
        assert np.array_equal(T_k, T) and f_k == fitness and r_k == rmse


def test_point_to_plane_icp_without_correspondences_keeps_the_start():
    from binpose.refine.icp import point_to_plane_icp

    target, normals = _planes_cloud(2)
    T0 = np.eye(4)
    T0[:3, 3] = [5000.0, 0.0, 0.0]  # every source point 5 m from the model
    T, fitness, rmse = point_to_plane_icp(target.copy(), target, normals, 20.0, T0)
    assert np.array_equal(T, T0) and fitness == 0.0 and rmse == 0.0


def test_point_to_plane_icp_tukey_kernel_ignores_far_outliers():
    from binpose.refine.icp import point_to_plane_icp

    target, normals = _planes_cloud(3)
    T_true = np.eye(4)
    T_true[:3, 3] = [0.0, 0.0, 4.0]
    source = target - T_true[:3, 3]
    rng = np.random.default_rng(4)
    # a fifth of the points 30..60 mm in front of the z = 0 face: clutter near the bin
    out = rng.uniform([0, 0, 30.0], [400, 400, 60.0], size=(len(source) // 5, 3))
    noisy = np.concatenate([source, out])
    plain, _, _ = point_to_plane_icp(noisy, target, normals, 100.0, np.eye(4))
    robust, _, _ = point_to_plane_icp(noisy, target, normals, 100.0, np.eye(4), tukey_mm=10.0)
    err_plain = _errors(plain, T_true)[1]
    err_robust = _errors(robust, T_true)[1]
    assert err_robust < 0.5 < err_plain, (err_robust, err_plain)


def test_a_fine_crop_gets_a_coarser_grid_and_the_same_pose(sim_scan):
    """Over IcpConfig.max_points, the voxel grid grows by the square root of the excess
    (ICP's cost stops growing with the resolution); the pose stays where it was."""
    from binpose.refine.icp import IcpConfig, IcpProblem

    scan, model = sim_scan
    pts, T_gt = scan.xyz[scan.valid], scan.T_cam_bin
    full = IcpProblem(pts, [T_gt], model, IcpConfig(max_points=0))
    assert full.voxel_mm == 5.0 and full.n_points > 1500
    budget = IcpProblem(pts, [T_gt], model, IcpConfig(max_points=1000))
    # this scan is sparser than the 5 mm grid, so fewer points merge than the rule says
    assert budget.voxel_mm > 5.0 and budget.n_points < full.n_points / 2
    T0 = _perturb(T_gt, 3.0, 10.0, seed=5)
    for problem in (full, budget):
        rot, t = _errors(problem.run(T0)[0], T_gt)
        assert rot < 0.5 and t < 6.0, (rot, t, problem.n_points)
    with pytest.raises(ValueError, match="max_points"):
        IcpConfig(max_points=-1)
