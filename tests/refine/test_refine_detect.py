"""Pose hypotheses from the scan (binpose.refine.detect) on simulated scans: the support
plane, the bin found standing on it, and the refinement that reaches a bin the network's
pose is far from."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from testkit import simulate_root

from binpose.metrics import rotation_error_deg
from binpose.refine import load_bin_model
from binpose.refine.detect import DetectConfig, Plane, box_hypotheses, support_planes
from binpose.refine.select import RefineConfig, refine_and_select
from binpose.symmetry import BIN_SYMMETRY


def _errors(T: np.ndarray, T_gt: np.ndarray) -> tuple[float, float]:
    rot = float(rotation_error_deg(T[:3, :3], T_gt[:3, :3], symmetries=BIN_SYMMETRY))
    return rot, float(np.linalg.norm(T[:3, 3] - T_gt[:3, 3]))


@pytest.fixture(scope="module")
def scans(tmp_path_factory):
    """Three real-like scans of one scene (258 x 193), each with its bin model."""
    from binpose.scans import read_scan

    root = tmp_path_factory.mktemp("detect") / "sim"
    simulate_root(root, 1, 3, (258, 193), seed=23)
    txts = sorted(root.glob("*/scan_*.txt"))
    assert len(txts) == 3
    return [(read_scan(t), load_bin_model(Path(t).parent / "bin.stl")) for t in txts]


def test_support_plane_is_the_floor_under_the_bin(scans):
    for scan, model in scans:
        (floor, *_) = support_planes(scan.xyz[scan.valid])
        assert isinstance(floor, Plane) and floor.share > 0.2
        T = scan.T_cam_bin
        bottom = T[:3, :3] @ np.array([0.0, 0.0, model.bounds[0, 2]]) + T[:3, 3]
        assert abs(float(floor.height(bottom[None])[0])) < 15.0  # the bin stands on it
        assert float(floor.normal @ T[:3, 2]) > np.cos(np.radians(3.0))  # and is level
        assert floor.offset_mm < 0  # oriented toward the camera


def test_some_box_hypothesis_is_the_bin_whatever_the_network_said(scans):
    """A hypothesis within 3 deg and 20 mm of the annotation, from a network rotation
    turned by 70 degrees: the headings of the footprint do not need it."""
    from binpose.transforms import rot_z

    for scan, model in scans:
        T = scan.T_cam_bin
        wrong = T[:3, :3] @ rot_z(np.radians(70.0))
        hyps = box_hypotheses(scan.xyz, scan.valid, model, wrong)
        assert hyps and all(T_h.shape == (4, 4) for _, T_h in hyps)
        best = min((_errors(T_h, T) for _, T_h in hyps), key=lambda e: e[0] + e[1] / 10)
        assert best[0] < 3.0 and best[1] < 20.0, best


def test_box_hypotheses_are_deterministic_and_empty_without_a_scene(scans):
    scan, model = scans[0]
    R = scan.T_cam_bin[:3, :3]
    a = box_hypotheses(scan.xyz, scan.valid, model, R)
    b = box_hypotheses(scan.xyz, scan.valid, model, R)
    assert [n for n, _ in a] == [n for n, _ in b]
    assert all(np.array_equal(x, y) for (_, x), (_, y) in zip(a, b, strict=True))
    none = np.zeros_like(scan.valid)
    assert box_hypotheses(scan.xyz, none, model, R) == []
    assert box_hypotheses(scan.xyz, scan.valid, model, R, DetectConfig(max_planes=0)) == []


def test_refinement_reaches_a_bin_the_network_missed_by_far(scans):
    """The network's pose 400 mm and 60 degrees off: ICP from it and its turns never
    reaches the bin; the box hypotheses do, and only when they are asked for."""
    from binpose.transforms import rot_z

    scan, model = scans[1]
    T = scan.T_cam_bin
    start = T.copy()
    start[:3, :3] = T[:3, :3] @ rot_z(np.radians(60.0))
    start[:3, 3] += 400.0 * T[:3, 0]
    without = refine_and_select(
        scan.xyz, scan.valid, start, model, RefineConfig(box_search=None), accept=lambda v: False
    )
    assert _errors(without.T_cam_bin, T)[1] > 100.0
    sel = refine_and_select(scan.xyz, scan.valid, start, model, accept=lambda v: False)
    rot, trans = _errors(sel.T_cam_bin, T)
    assert rot < 2.0 and trans < 10.0, sel.reason
    assert sel.chosen.source.startswith("box") and "box hypotheses" in sel.reason
    # a verified first candidate needs no search
    quick = refine_and_select(scan.xyz, scan.valid, T, model, accept=lambda v: True)
    assert not any(c.source.startswith("box") for c in quick.candidates)


def test_box_hypotheses_mostly_out_of_view_are_dropped(scans):
    """A refined box hypothesis counts only while at most ``max_unseeable_share`` of its
    model is out of view or unseeable: with a bound below every pose's share, none does."""
    from binpose.transforms import rot_z

    scan, model = scans[1]
    start = scan.T_cam_bin.copy()
    start[:3, :3] = start[:3, :3] @ rot_z(np.radians(60.0))
    start[:3, 3] += 400.0 * scan.T_cam_bin[:3, 0]
    kept = refine_and_select(scan.xyz, scan.valid, start, model, accept=lambda v: False)
    box = [c for c in kept.candidates if c.source.startswith("box")]
    assert box and all(c.verification.unseeable_share <= 0.5 for c in box)
    least = min(c.verification.unseeable_share for c in box)
    strict = RefineConfig(box_search=DetectConfig(max_unseeable_share=least - 1e-6))
    none = refine_and_select(scan.xyz, scan.valid, start, model, strict, accept=lambda v: False)
    assert not any(c.source.startswith("box") for c in none.candidates)
