"""binpose.pose.Pose: the one pose type of the network, refined, annotated and file poses."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from binpose.frames import OutputFrame
from binpose.metrics import rotation_error_deg, translation_error_mm
from binpose.pose import REFINE_MODES, Pose, PoseErrors
from binpose.scans.annotation import parse_annotation, read_annotation, write_annotation
from binpose.symmetry import BIN_SYMMETRY, NO_SYMMETRY, cyclic_z

# the keys of binpose predict --json / Pose.to_dict() (the service and files depend on them)
TO_DICT_KEYS = {
    "path", "config", "rotation_matrix", "quaternion_xyzw", "translation_mm", "T_cam_bin",
    "symmetric_equivalent", "confidence", "verified", "verification", "head_confidence",
    "valid_pixel_fraction", "dropped_pixels", "calibration", "refined", "network",
    "refinement", "translation_source", "timing_ms",
    "ambiguous", "free_directions", "unverified_reason",  # issue 23: why not verified
    "bin", "fill",  # issue 24: the bin aligned and how full it is
    "frame", "units",  # issue 26: one serialiser for the CLI and the service names the frame
}  # fmt: skip


def _random_rotations(n: int, seed: int) -> np.ndarray:
    return Rotation.random(n, random_state=seed).as_matrix()


def _transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def test_refine_modes_are_the_literal():
    assert set(REFINE_MODES) == {"none", "icp"} and len(REFINE_MODES) == 2


def test_positional_construction_converts_and_copies():
    R = np.eye(3, dtype=np.float32)
    t = [1, 2, 3]
    p = Pose("net", R, t)
    assert p.R_cam_bin.dtype == np.float64 and p.t_cam_bin_mm.dtype == np.float64
    assert p.t_cam_bin_mm.shape == (3,) and p.t_cam_bin_mm.tolist() == [1.0, 2.0, 3.0]
    R[0, 0] = 5.0  # the pose holds its own copy
    assert p.R_cam_bin[0, 0] == 1.0
    assert p.refined is False and p.confidence is None and p.verified is None
    assert p.symmetry is BIN_SYMMETRY and p.network is None and p.timing_ms == {}
    assert Pose("m+icp", R, t, refined=True, confidence=0.5, verified=False).verified is False


@pytest.mark.parametrize(
    ("R", "t"), [(np.eye(4), np.zeros(3)), (np.eye(3), np.zeros(4)), (np.eye(3)[:2], [0, 0, 0])]
)
def test_bad_shapes_are_value_errors_naming_them(R, t):
    with pytest.raises(ValueError, match=r"expected R \(3, 3\) and t \(3,\)"):
        Pose("x", R, t)


def test_from_transform_round_trips():
    R = _random_rotations(1, 0)[0]
    T = _transform(R, np.array([10.0, -20.0, 1200.0]))
    p = Pose.from_transform(T, "annotation", symmetry=NO_SYMMETRY)
    assert p.source == "annotation" and p.symmetry is NO_SYMMETRY
    np.testing.assert_array_equal(p.T_cam_bin, T)
    np.testing.assert_array_equal(p.R_cam_bin, R)
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        Pose.from_transform(np.eye(3), "x")


def test_quaternion_convention_is_xyzw_with_w_nonnegative():
    Rs = _random_rotations(50, 1)
    # 180 degrees about x, y and z: the w = 0 branches
    Rs = np.concatenate([Rs, np.stack([np.diag([1.0, -1.0, -1.0]), np.diag([-1.0, 1.0, -1.0])])])
    for R in Rs:
        q = Pose("x", R, np.zeros(3)).quaternion_xyzw
        q_ref = Rotation.from_matrix(R).as_quat()  # scipy: (x, y, z, w)
        q_ref = q_ref if q_ref[3] >= 0 else -q_ref
        assert q.shape == (4,) and q[3] >= 0
        # at w = 0, q and -q are both (x, y, z, 0): compare up to sign there
        assert np.allclose(q, q_ref, atol=1e-9) or np.allclose(q, -q_ref, atol=1e-9)
    # 90 degrees about z: (0, 0, sin 45, cos 45)
    Rz = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    np.testing.assert_allclose(
        Pose("x", Rz, np.zeros(3)).quaternion_xyzw, [0, 0, np.sqrt(0.5), np.sqrt(0.5)], atol=1e-12
    )


def test_symmetric_equivalent_uses_the_groups_second_element():
    R = _random_rotations(1, 2)[0]
    np.testing.assert_allclose(
        Pose("x", R, np.zeros(3)).symmetric_equivalent, R @ np.diag([-1.0, -1.0, 1.0])
    )
    np.testing.assert_array_equal(
        Pose("x", R, np.zeros(3), symmetry=NO_SYMMETRY).symmetric_equivalent, R
    )
    square = cyclic_z(4)
    np.testing.assert_allclose(
        Pose("x", R, np.zeros(3), symmetry=square).symmetric_equivalent, R @ square.elements[1]
    )


def test_network_pose_defaults_to_the_pose_itself():
    R_net, R_fin = _random_rotations(2, 3)
    net = Pose("network", R_net, [0.0, 0.0, 1000.0])
    final = Pose("network+icp", R_fin, [1.0, 0.0, 1000.0], refined=True, network=net)
    assert final.network_pose is net and net.network_pose is net
    np.testing.assert_array_equal(final.R_network, R_net)
    np.testing.assert_array_equal(final.t_network_mm, [0.0, 0.0, 1000.0])
    np.testing.assert_array_equal(final.T_network, net.T_cam_bin)
    np.testing.assert_array_equal(net.T_network, net.T_cam_bin)


def test_relabel_keeps_every_field():
    net = Pose("network", np.eye(3), np.zeros(3))
    p = Pose("network+icp", np.eye(3), [0, 0, 5], confidence=0.9, verified=True, network=net,
             timing_ms={"total": 1.0}, config="gs6d-ere")  # fmt: skip
    q = p.relabel("gs6d-ere+icp")
    assert q.source == "gs6d-ere+icp" and p.source == "network+icp"
    assert (q.confidence, q.verified, q.network, q.timing_ms, q.config) == (
        0.9, True, net, {"total": 1.0}, "gs6d-ere",
    )  # fmt: skip
    np.testing.assert_array_equal(q.T_cam_bin, p.T_cam_bin)


def test_errors_to_is_symmetry_aware_and_matches_the_metrics():
    Rs = _random_rotations(20, 4)
    rng = np.random.default_rng(4)
    for R_pred, R_gt in zip(Rs[:10], Rs[10:], strict=True):
        t_pred, t_gt = rng.normal(size=3) * 100, rng.normal(size=3) * 100
        pred = Pose("network", R_pred, t_pred)
        truth = Pose("annotation", R_gt, t_gt)
        err = pred.errors_to(truth)
        assert isinstance(err, PoseErrors)
        assert err.rotation_deg == float(rotation_error_deg(R_pred, R_gt, BIN_SYMMETRY))
        assert err.translation_mm == float(translation_error_mm(t_pred, t_gt))
        assert pred.errors_to(_transform(R_gt, t_gt)) == err  # a 4x4 works the same
    # the symmetric twin is the same pose for a rectangular bin, 180 degrees off without
    R = Rs[0]
    twin = Pose("annotation", R @ np.diag([-1.0, -1.0, 1.0]), np.zeros(3))
    assert Pose("x", R, np.zeros(3)).errors_to(twin).rotation_deg == pytest.approx(0, abs=1e-6)
    no_sym = Pose("x", R, np.zeros(3), symmetry=NO_SYMMETRY)
    assert no_sym.errors_to(twin).rotation_deg == pytest.approx(180.0, abs=1e-6)


def test_to_dict_keys_and_values():
    net = Pose("network", np.eye(3), [0.0, 0.0, 1000.0])
    R = Rotation.from_euler("z", 30, degrees=True).as_matrix()
    p = Pose(
        "network+icp",
        R,
        [5.0, 0.0, 1000.0],
        refined=True,
        confidence=0.75,
        verified=False,
        network=net,
        valid_pixel_fraction=0.5,
        timing_ms={"preprocess": 1.0, "inference": 2.0, "refine": 3.0, "total": 6.0},
        path="scene/scan_000.txt",
        config="gs6d-ere",
    )
    d = json.loads(json.dumps(p.to_dict()))
    assert set(d) == TO_DICT_KEYS and (d["frame"], d["units"]) == ("camera", "mm")
    assert set(p.to_dict(OutputFrame())) == TO_DICT_KEYS  # the camera frame: nothing added
    base = OutputFrame("base", np.diag([1.0, -1.0, -1.0, 1.0]), "m", "cell.json")
    out = p.to_dict(base)["output"]
    assert out["frame"] == "base" and out["units"] == "m"
    np.testing.assert_allclose(out["translation"], [0.005, 0.0, -1.0])
    np.testing.assert_allclose(d["rotation_matrix"], R)
    np.testing.assert_allclose(d["T_cam_bin"], p.T_cam_bin)
    np.testing.assert_allclose(d["quaternion_xyzw"], p.quaternion_xyzw)
    np.testing.assert_allclose(d["symmetric_equivalent"], R @ np.diag([-1.0, -1.0, 1.0]))
    assert d["network"] == {"rotation_matrix": np.eye(3).tolist(), "translation_mm": [0, 0, 1000]}
    assert (d["confidence"], d["verified"], d["refined"]) == (0.75, False, True)
    assert d["timing_ms"]["total"] == 6.0 and d["translation_source"] == "network"
    # the dict round-trips into an equal pose
    back = Pose.from_transform(np.array(d["T_cam_bin"]), "copy")
    np.testing.assert_allclose(back.R_cam_bin, p.R_cam_bin, atol=0)
    np.testing.assert_allclose(back.t_cam_bin_mm, p.t_cam_bin_mm, atol=0)


def test_annotation_pose(tmp_path):
    R = _random_rotations(1, 5)[0]
    T = _transform(R, np.array([12.5, -3.0, 1500.0]))
    path = write_annotation(tmp_path / "scan_000.txt", T)
    ann = read_annotation(path)
    p = ann.pose()
    assert p.source == "annotation" and p.path == str(path) and p.symmetry is BIN_SYMMETRY
    np.testing.assert_array_equal(p.T_cam_bin, ann.T_cam_bin)
    assert p.confidence is None and p.verified is None and not p.refined
    f = ann.pose("file", NO_SYMMETRY)
    assert f.source == "file" and f.symmetry is NO_SYMMETRY


def test_annotation_pose_is_the_det_fixed_transform():
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, 1.0])  # left-handed, as some human annotations
    T[2, 3] = 900.0
    text = " ".join(str(v) for v in T.T.reshape(-1)) + "\n\n"
    ann = parse_annotation(text, "scan_000.txt")
    assert ann.det_fixed
    R = ann.pose().R_cam_bin
    assert np.linalg.det(R) > 0
    np.testing.assert_array_equal(R, ann.T_cam_bin[:3, :3])


def test_the_reason_a_pose_is_not_verified():
    import numpy as np

    from binpose.pose import Pose
    from binpose.refine.verify import Verification

    def checked(free: tuple[str, ...]) -> Verification:
        return Verification(0.5, 900, 0.6, 0.05, 0.0, 0.05, 1.1, free=free)

    ver = checked(("x", "yaw90"))
    p = Pose("network+icp", np.eye(3), [0, 0, 1000], verified=False, confidence=0.9,
             verification=ver)  # fmt: skip
    assert p.ambiguous is True and p.free_directions == ["x", "yaw90"]
    assert p.unverified_reason == (
        "ambiguous: the scan fits the pose as well slid along x, turned by 90 deg"
    )
    pinned = checked(())
    low = Pose("network", np.eye(3), [0, 0, 1000], verified=False, confidence=0.3,
               verification=pinned, calibration={"threshold": 0.7})  # fmt: skip
    assert (
        low.ambiguous is False
        and low.unverified_reason == "confidence 0.30 below the threshold 0.70"
    )
    ok = Pose("network", np.eye(3), [0, 0, 1000], verified=True, confidence=0.99,
              verification=checked(()))  # fmt: skip
    assert ok.unverified_reason is None and ok.to_dict()["unverified_reason"] is None
    assert Pose("network", np.eye(3), [0, 0, 1]).ambiguous is None  # never checked
