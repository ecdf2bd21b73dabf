"""Pose verification on constructed scans: a box bin on a floor, rendered by ray casting.

The scans are made exactly (open3d ray casting of the bin mesh and a floor through a
pinhole camera, no noise), so each case has a known answer: the true pose matches, a pose
turned by 90 degrees or shifted by 30 mm is contradicted by free space, clutter in front
of the bin is neutral, and a bin partly out of view is judged on what is in view.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from baseline_icp import refine_pose_icp

from binpose.refine import box_bin_model
from binpose.refine.select import RefineConfig, refine_and_select, verify_pose
from binpose.refine.verify import FEATURE_NAMES, PoseVerifier, scan_rays, weak_returns
from binpose.symmetry import BIN_SYMMETRY

W, H, F = 200, 150, 230.0  # pixels, focal length in px (about the PhoXi's field of view)
MODEL = box_bin_model()  # the grey box: 600 x 400 x 110 mm, 15 mm walls


def _rot(axis: str, deg: float) -> np.ndarray:
    a = math.radians(deg)
    c, s = math.cos(a), math.sin(a)
    if axis == "x":
        return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])
    if axis == "z":
        return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    raise ValueError(axis)


def _pose(yaw_deg: float = 20.0, tilt_deg: float = 15.0, t=(0.0, 0.0, 1200.0)) -> np.ndarray:
    """A bin seen from above: its z axis towards the camera, turned and tilted a little."""
    T = np.eye(4)
    T[:3, :3] = _rot("x", 180.0 + tilt_deg) @ _rot("z", yaw_deg)
    T[:3, 3] = t
    return T


def _render(T_cam_bin: np.ndarray, extra=()) -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) positions (mm, camera frame, 0 = nothing) and (H, W) validity."""
    from binpose._deps import import_open3d

    o3d = import_open3d()
    scene = o3d.t.geometry.RaycastingScene()

    def add(vertices: np.ndarray, triangles: np.ndarray) -> None:
        scene.add_triangles(
            o3d.core.Tensor(vertices.astype(np.float32)),
            o3d.core.Tensor(triangles.astype(np.uint32)),
        )

    R, t = T_cam_bin[:3, :3], T_cam_bin[:3, 3]
    add(MODEL.vertices @ R.T + t, MODEL.triangles)
    # the floor the bin stands on: a large square at the bin's bottom (z_min in the bin frame)
    z0 = MODEL.bounds[0, 2]
    fl = np.array([[-3000, -3000, z0], [3000, -3000, z0], [3000, 3000, z0], [-3000, 3000, z0]])
    add(fl @ R.T + t, np.array([[0, 1, 2], [0, 2, 3]]))
    for vertices, triangles in extra:
        add(vertices, triangles)
    v, u = np.mgrid[0:H, 0:W]
    d = np.stack([(u - W / 2) / F, (v - H / 2) / F, np.ones_like(u, dtype=float)], axis=-1)
    d /= np.linalg.norm(d, axis=-1, keepdims=True)
    rays = np.concatenate([np.zeros_like(d), d], axis=-1).reshape(-1, 6).astype(np.float32)
    t_hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().reshape(H, W)
    valid = np.isfinite(t_hit)
    xyz = np.where(valid[..., None], d * np.where(valid, t_hit, 0)[..., None], 0.0)
    return xyz.astype(np.float32), valid


def _plate(center_cam, size_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """A square facing the camera (camera frame), for clutter in front of the bin."""
    cx, cy, cz = center_cam
    h = size_mm / 2
    v = np.array(
        [[cx - h, cy - h, cz], [cx + h, cy - h, cz], [cx + h, cy + h, cz], [cx - h, cy + h, cz]]
    )
    return v, np.array([[0, 1, 2], [0, 2, 3]])


def _turned(T: np.ndarray, deg: float) -> np.ndarray:
    out = T.copy()
    out[:3, :3] = T[:3, :3] @ _rot("z", deg)
    return out


@pytest.fixture(scope="module")
def bin_scan():
    T = _pose()
    xyz, valid = _render(T)
    return T, xyz, valid


def test_true_pose_is_matched_and_free_of_violations(bin_scan):
    T, xyz, valid = bin_scan
    v = PoseVerifier(xyz, valid, MODEL).verify(T)
    assert v.model_pixels > 3000
    assert v.inlier_share > 0.97 and v.violation_share < 0.01, v
    assert v.score > 0.96
    assert v.inlier_rmse_mm < 0.5  # an exact rendering: round-off only


def test_a_pose_turned_by_90_degrees_is_seen_through(bin_scan):
    T, xyz, valid = bin_scan
    verifier = PoseVerifier(xyz, valid, MODEL)
    good, turned = verifier.verify(T), verifier.verify(_turned(T, 90.0))
    # the turned box's long walls hang over the floor: the scanner saw through them
    assert turned.violation_share > 0.15, turned
    assert turned.score < good.score - 0.3


def test_a_pose_shifted_by_30_mm_is_contradicted(bin_scan):
    T, xyz, valid = bin_scan
    verifier = PoseVerifier(xyz, valid, MODEL)
    shifted = T.copy()
    shifted[:3, 3] += T[:3, :3] @ np.array([30.0, 0.0, 0.0])  # along the bin's long side
    s = verifier.verify(shifted)
    assert s.violation_share > 0.03, s
    assert s.score < verifier.verify(T).score - 0.1


def test_clutter_in_front_is_neutral():
    T = _pose()
    # a plate 300 mm in front of the bin hides part of it
    xyz, valid = _render(T, extra=[_plate((0.0, 0.0, 800.0), 260.0)])
    v = PoseVerifier(xyz, valid, MODEL).verify(T)
    assert v.occluded_share > 0.2, v
    assert v.violation_share < 0.01  # hidden is not contradicted
    turned = PoseVerifier(xyz, valid, MODEL).verify(_turned(T, 90.0))
    assert v.score > turned.score + 0.2


def test_a_bin_partly_out_of_view_is_judged_on_what_is_in_view():
    T = _pose(t=(380.0, 0.0, 1200.0))  # about a third of the bin beyond the image's right edge
    xyz, valid = _render(T)
    v = PoseVerifier(xyz, valid, MODEL).verify(T)
    assert v.score > 0.95, v
    full = PoseVerifier(*_render(_pose())[0:2], MODEL).verify(_pose())
    assert v.model_pixels < 0.9 * full.model_pixels  # really partly out of view


def test_the_score_is_the_same_for_the_symmetric_twin(bin_scan):
    T, xyz, valid = bin_scan
    verifier = PoseVerifier(xyz, valid, MODEL)
    twin = T.copy()
    twin[:3, :3] = T[:3, :3] @ BIN_SYMMETRY.elements[1]
    a, b = verifier.verify(T), verifier.verify(twin)
    assert a.score == pytest.approx(b.score, abs=1e-12)


def test_missing_measurements_on_the_model_are_counted_as_missing(bin_scan):
    T, xyz, valid = bin_scan
    holed = valid.copy()
    holed[60:90, 80:120] = False  # a dropout patch on the bin
    xyz_h = np.where(holed[..., None], xyz, 0.0)
    rays = scan_rays(xyz_h, holed)
    assert rays.pinhole  # the grid's rays are recovered from the valid pixels
    v = PoseVerifier(xyz_h, holed, MODEL).verify(T)
    assert v.missing_share > 0.05 and v.violation_share < 0.01, v


def test_an_unorganised_cloud_falls_back_to_its_valid_pixels(bin_scan):
    T, xyz, valid = bin_scan
    rng = np.random.default_rng(0)
    order = rng.permutation(H * W)
    xyz_s = xyz.reshape(-1, 3)[order].reshape(H, W, 3)
    valid_s = valid.reshape(-1)[order].reshape(H, W)
    rays = scan_rays(xyz_s, valid_s)
    assert not rays.pinhole
    v = PoseVerifier(xyz_s, valid_s, MODEL).verify(T)
    assert v.missing_share == 0.0 and v.score > 0.96
    assert not v.pinhole  # so the Predictor never marks such a pose verified


def test_turn_margin_and_features(bin_scan):
    T, xyz, valid = bin_scan
    v = verify_pose(xyz, valid, T, MODEL)
    assert v.turn_margin is not None and v.turn_margin > 0.3
    f = v.features()
    assert f.shape == (len(FEATURE_NAMES),) and np.all(np.isfinite(f))
    wrong = verify_pose(xyz, valid, _turned(T, 90.0), MODEL)
    assert wrong.turn_margin < 0  # the turned pose's own turn is the right one


def test_selection_recovers_a_pose_turned_by_90_degrees(bin_scan):
    from binpose.metrics import rotation_error_deg

    T, xyz, valid = bin_scan
    start = _turned(T, 90.0)
    start[:3, 3] += np.array([10.0, -5.0, 8.0])

    def err(T_est: np.ndarray) -> float:
        return float(rotation_error_deg(T_est[:3, :3], T[:3, :3], symmetries=BIN_SYMMETRY))

    old = refine_pose_icp(xyz[valid], start, MODEL)
    sel = refine_and_select(xyz, valid, start, MODEL)
    assert err(sel.T_cam_bin) < 1.0, sel.reason
    assert sel.chosen.source.startswith("yaw90")
    assert sel.verification.score > 0.9
    assert err(old.T_cam_bin) > 45.0  # ICP alone from there stays turned
    usual = [c for c in sel.candidates if not c.source.startswith("box")]
    assert len(usual) == 6  # the network's pose + 2 hypotheses x 2 twins + robust
    assert 1 <= len(sel.candidates) - len(usual) <= 3  # no accept: the box search too
    assert "stopped early" not in sel.reason  # no accept given: every hypothesis tried


def test_a_clear_winner_stops_the_search_and_a_doubtful_one_does_not(bin_scan):
    """With an ``accept``, the network's pose refined once is kept when it is verified
    with clear margins; the turned hypothesis is tried only when it is not."""
    T, xyz, valid = bin_scan
    start = T.copy()
    start[:3, 3] += np.array([6.0, -4.0, 3.0])
    quick = refine_and_select(xyz, valid, start, MODEL, accept=lambda v: True)
    assert [c.source for c in quick.candidates] == ["network", "network+icp"]
    assert "stopped early" in quick.reason and quick.verification.free == ()
    assert min(quick.verification.turn_margin, *quick.verification.slide_margins) >= 0.1
    full = refine_and_select(xyz, valid, start, MODEL, accept=lambda v: False)
    assert "stopped early" not in full.reason
    assert len([c for c in full.candidates if not c.source.startswith("box")]) == 6
    assert "box hypotheses" in full.reason  # never verified: the scan's own hypotheses too
    never = RefineConfig(early_stop_margin=None)
    always = refine_and_select(xyz, valid, start, MODEL, never, accept=lambda v: True)
    assert len(always.candidates) == 6
    # the full search's winner (another ICP run, a hair better) is the same pose
    assert np.abs(quick.T_cam_bin[:3, 3] - full.T_cam_bin[:3, 3]).max() < 1.0
    assert np.abs(quick.T_cam_bin[:3, :3] - full.T_cam_bin[:3, :3]).max() < 2e-3
    turned = _turned(T, 90.0)  # a wrong start: never a clear winner, the search goes on
    sel = refine_and_select(xyz, valid, turned, MODEL, accept=lambda v: True)
    assert sel.chosen.source.startswith("yaw90") and "stopped early" not in sel.reason


def test_a_mesh_its_symmetry_maps_onto_itself_is_cast_once_per_pose(bin_scan):
    """The box is invariant under its symmetry: one cast per pose gives the score of both
    twins. A mesh 3 mm off the axis is not: both twins are cast."""
    from binpose.refine.bin_model import BinModel

    T, xyz, valid = bin_scan
    assert MODEL.invariant_under(BIN_SYMMETRY.elements)
    off = BinModel(MODEL.vertices + np.array([3.0, 0.0, 0.0]), MODEL.triangles, "off-axis")
    assert not off.invariant_under(BIN_SYMMETRY.elements)
    assert off.named("again").invariant_under(BIN_SYMMETRY.elements) is False  # cached
    fast, both = PoseVerifier(xyz, valid, MODEL), PoseVerifier(xyz, valid, off)
    assert fast.twins_alike and not both.twins_alike
    twin = T.copy()
    twin[:3, :3] = T[:3, :3] @ BIN_SYMMETRY.elements[1]
    assert fast.verify(twin).score == fast.verify(T).score
    # the same verdict as casting every twin (the verifier of the box, made to cast both)
    every = PoseVerifier(xyz, valid, MODEL)
    every._elements = list(enumerate(BIN_SYMMETRY.elements))
    for pose in (T, twin, _turned(T, 90.0)):
        assert every.verify(pose).score == fast.verify(pose).score


def test_selection_work_is_bounded(bin_scan):
    T, xyz, valid = bin_scan
    one = RefineConfig(max_icp_runs=1, box_search=None)
    sel = refine_and_select(xyz, valid, T, MODEL, one)
    assert [c.source for c in sel.candidates] == ["network", "network+icp"]
    zero = RefineConfig(yaw_turns_deg=(), max_icp_runs=0, box_search=None)
    none = refine_and_select(xyz, valid, T, MODEL, zero)
    assert [c.source for c in none.candidates] == ["network"] and not none.refined
    # the box search adds at most DetectConfig.refine ICP runs
    boxed = refine_and_select(xyz, valid, T, MODEL, RefineConfig(max_icp_runs=1))
    extra = [c.source for c in boxed.candidates[2:]]
    assert 1 <= len(extra) <= 3 and all(e.startswith("box") for e in extra), extra


# -- what the scan cannot show: free directions, contents, the projector's shadow -----------


def test_a_fully_seen_bin_is_pinned_down(bin_scan):
    T, xyz, valid = bin_scan
    v = verify_pose(xyz, valid, T, MODEL)
    assert v.free == () and not v.ambiguous, v
    assert v.slide_margins is not None and min(v.slide_margins) > 0.05


def test_a_bin_whose_short_walls_are_out_of_view_is_free_along_its_long_side():
    # 450 mm away the image spans +-207 mm at the floor's depth: the short walls (inner faces
    # at x = +-285) lie far beyond it (a 25 mm slide does not bring them in), a long wall
    # (y = -200, shifted 120 mm into view) and the floor are seen: nothing tells x
    T = _pose(yaw_deg=0.0, tilt_deg=0.0, t=(0.0, 120.0, 450.0))
    xyz, valid = _render(T)
    v = verify_pose(xyz, valid, T, MODEL)
    assert v.score > 0.9  # what is seen fits perfectly...
    assert "x" in v.free and "y" not in v.free and v.ambiguous, v  # ...but x is free
    slid = T.copy()
    slid[:3, 3] += T[:3, 0] * 100.0  # the failure: slid along the long side
    s = verify_pose(xyz, valid, slid, MODEL)
    assert s.score > 0.9 and "x" in s.free, s  # fits as well, and is flagged, not verified


def test_contents_inside_the_bin_are_told_apart_from_clutter():
    T = _pose()
    # a slab filling the cavity 60 mm above the inner floor, in the bin frame
    lo, hi = np.array([-270.0, -170.0, -27.0]), np.array([270.0, 170.0, 33.0])
    k = np.arange(8)
    corners = lo + np.stack([k & 1, (k >> 1) & 1, (k >> 2) & 1], 1) * (hi - lo)
    faces = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    )  # fmt: skip
    slab = (corners @ T[:3, :3].T + T[:3, 3], faces)
    xyz, valid = _render(T, extra=[slab])
    v = PoseVerifier(xyz, valid, MODEL).verify(T)
    assert v.contents_share > 0.3 and v.occluded_share < 0.02, v
    assert v.violation_share < 0.01
    # judged on what the contents leave in view: the rim and the walls above the slab
    assert v.visible_inlier_share > 0.9 > v.inlier_share, v


# -- dark bins: weak returns the intensity map explains ---------------------------------


def test_weak_returns_are_the_unmeasured_pixels_of_rarely_measured_brightness():
    rng = np.random.default_rng(0)
    intensity = rng.uniform(0.0, 1.0, (60, 80))
    valid = intensity > 0.2  # this scanner measures nothing darker than 0.2
    valid[::7, ::5] = False  # and drops a few bright pixels at random
    weak = weak_returns(intensity, valid)
    assert weak.shape == valid.shape and not (weak & valid).any()
    assert weak[intensity < 0.15].all()  # dark and unmeasured: explained
    assert not weak[(intensity > 0.3) & ~valid].any()  # bright and unmeasured: not
    assert not weak_returns(np.full((60, 80), np.nan), valid).any()
    with pytest.raises(ValueError, match="differ"):
        weak_returns(intensity[:10], valid)


def _dark_scene(bin_gray: float, floor_gray: float, floor_measured: bool, seed: int = 1):
    """The bin of :func:`_pose` with an intensity map: a bin of ``bin_gray`` whose weak
    returns drop 85 % of its pixels when dark, on a floor of ``floor_gray``."""
    T = _pose()
    xyz, valid = _render(T)
    d, _ = PoseVerifier(xyz, valid, MODEL)._cast(T)
    on_bin = np.isfinite(d).reshape(H, W)
    rng = np.random.default_rng(seed)
    intensity = np.where(on_bin, bin_gray, floor_gray) * rng.uniform(0.8, 1.2, (H, W))
    if bin_gray < 0.1:
        valid &= ~(on_bin & (rng.random((H, W)) < 0.85))
    if not floor_measured:
        valid &= on_bin
    xyz = np.where(valid[..., None], xyz, 0.0).astype(np.float32)
    return T, xyz, valid, intensity.astype(np.float32)


def test_a_dark_bins_missing_returns_are_explained_by_its_intensity():
    T, xyz, valid, intensity = _dark_scene(0.05, 0.4, floor_measured=True)
    blind = PoseVerifier(xyz, valid, MODEL).verify(T)
    seeing = PoseVerifier(xyz, valid, MODEL, intensity=intensity).verify(T, margins=True)
    assert blind.missing_share > 0.5 and blind.score < 0, blind  # evidence against
    assert seeing.missing_share < 0.05 and seeing.score > 0.8, seeing
    assert seeing.unseeable_share > 0.5 and not seeing.ambiguous, seeing
    # a pose turned by 90 degrees still hangs its walls over the measured floor
    turned = PoseVerifier(xyz, valid, MODEL, intensity=intensity).verify(_turned(T, 90.0))
    assert turned.score < seeing.score - 0.3 and turned.violation_share > 0.2, turned


def test_a_dark_floor_does_not_excuse_a_bright_bins_wrong_pose():
    """A bright bin on a black floor the scanner cannot measure: the turned pose's walls
    over the floor are missing, and a missing wall that should be bright stays evidence."""
    T, xyz, valid, intensity = _dark_scene(0.6, 0.03, floor_measured=False)
    verifier = PoseVerifier(xyz, valid, MODEL, intensity=intensity)
    right, turned = verifier.verify(T), verifier.verify(_turned(T, 90.0))
    blind = PoseVerifier(xyz, valid, MODEL).verify(_turned(T, 90.0))
    assert right.score > 0.8, right
    assert turned.missing_share == pytest.approx(blind.missing_share) and turned.missing_share > 0.1
    assert turned.score < right.score - 0.2, turned


def test_projector_shadows_are_unseeable_not_missing():
    from binpose.refine.bin_model import BinModel
    from binpose.refine.verify import VerifyConfig
    from data_tools.simulator import (
        BIN_CLASSES,
        REFERENCE_CAMERA,
        RayScene,
        ScannerModel,
        build_scene,
        sample_camera_pose,
        simulate_scan,
    )

    rng = np.random.default_rng(3)
    scene = build_scene(rng, BIN_CLASSES["large_wooden_box"], clutter=False)
    camera = REFERENCE_CAMERA.scaled(258, 193)
    T_cam_world = sample_camera_pose(rng, scene, camera)
    sim = simulate_scan(RayScene(scene.objects), T_cam_world, camera, ScannerModel.ideal(), rng)
    T = T_cam_world @ scene.T_world_bin
    model = BinModel(scene.bin_mesh.vertices, scene.bin_mesh.triangles)
    xyz = np.where(sim.valid[..., None], sim.xyz, 0.0)
    blind = PoseVerifier(xyz, sim.valid, model, VerifyConfig(projector_mm=None)).verify(T)
    seeing = PoseVerifier(xyz, sim.valid, model).verify(T)  # the projector 350 mm along +x
    assert blind.missing_share > 0.03, blind  # the deep box's walls shadow its floor
    assert seeing.missing_share < 0.2 * blind.missing_share, seeing
    assert seeing.unseeable_share > 0.03 and seeing.score > blind.score


def test_a_context_verifies_and_refines_with_one_verifier(bin_scan):
    from binpose.metrics import rotation_error_deg
    from binpose.refine.context import RefineContext

    T, xyz, valid = bin_scan
    ctx = RefineContext(xyz, valid, MODEL)
    v = ctx.verify(T)
    verifier = ctx.verifier
    sel = ctx.refine(_turned(T, 90.0))
    assert ctx.verifier is verifier  # one verifier for every pose of this scan
    assert v.free == () and v.slide_margins is not None
    assert sel.verification.free == () and not sel.verification.ambiguous
    err = rotation_error_deg(sel.T_cam_bin[:3, :3], T[:3, :3], symmetries=BIN_SYMMETRY)
    assert float(err) < 1.0
    with pytest.raises(ValueError, match="need xyz"):
        RefineContext(xyz[..., :2], valid, MODEL)


# -- the slide search: a pose ICP left shifted along a bin axis ---------------------------


def test_a_pose_shifted_along_the_bins_axis_is_searched_back(bin_scan):
    from binpose.refine.select import Candidate, _slide_search

    T, xyz, valid = bin_scan
    verifier = PoseVerifier(xyz, valid, MODEL)
    height = float(MODEL.bounds[1, 2] - MODEL.bounds[0, 2])
    right = Candidate("network+icp", T, verifier.verify(T))
    assert _slide_search(verifier, right, verifier.with_margins(right.verification, T), 60.0,
                         height) is None  # fmt: skip  # pinned down: nothing to search
    for axis, d in ((2, 35.0), (0, -30.0)):  # raised onto contents; slid along the long side
        S = T.copy()
        S[:3, 3] += d * T[:3, axis]
        off = Candidate("network+icp", S, verifier.verify(S))
        found = _slide_search(verifier, off, verifier.with_margins(off.verification, S), 60.0,
                              height)  # fmt: skip
        assert found is not None and found.source == f"network+icp+slide-{'xyz'[axis]}"
        assert np.linalg.norm(found.T_cam_bin[:3, 3] - T[:3, 3]) <= 5.0 + 1e-6, found.T_cam_bin
        assert found.verification.score > off.verification.score
    assert _slide_search(verifier, off, verifier.with_margins(off.verification, S), 0.0,
                         height) is None  # fmt: skip  # disabled


def test_refine_config_refuses_a_negative_slide_search():
    with pytest.raises(ValueError, match="slide_search_mm"):
        RefineConfig(slide_search_mm=-1.0)


def test_the_pose_does_not_depend_on_the_icp_threads(bin_scan):
    """Several ICP starts side by side or one after the other: the same bits."""
    from binpose.refine import select

    T, xyz, valid = bin_scan
    start = _turned(T, 90.0)
    start[:3, 3] += np.array([10.0, -5.0, 8.0])
    before = select.ICP_THREADS
    try:
        select.set_icp_threads(1)
        one = refine_and_select(xyz, valid, start, MODEL, accept=lambda v: False)
        select.set_icp_threads(2)
        two = refine_and_select(xyz, valid, start, MODEL, accept=lambda v: False)
    finally:
        select.ICP_THREADS = before
    assert np.array_equal(one.T_cam_bin, two.T_cam_bin)
    assert [c.source for c in one.candidates] == [c.source for c in two.candidates]
    with pytest.raises(ValueError, match=">= 1"):
        select.set_icp_threads(0)
