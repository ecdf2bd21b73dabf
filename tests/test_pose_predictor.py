"""The one Pose through the stages: the Predictor's final and network poses, the review's
series, the annotation, and the old ICP's result."""

from __future__ import annotations

import numpy as np
import pytest
from testkit import save_tiny_checkpoint, simulate_root

from binpose.pose import Pose
from binpose.predictor import Pose as PredictorPose
from binpose.predictor import Predictor
from binpose.scans import read_annotation, read_scan
from binpose.viz.review import PoseEstimate


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    """One real-like scene, 1 scan at 129 x 97 (bin.stl beside it), seed 32."""
    return simulate_root(tmp_path_factory.mktemp("pose") / "sim", 1, 1, (129, 97), seed=32).root


@pytest.fixture(scope="module")
def predictor(tmp_path_factory):
    path = save_tiny_checkpoint(tmp_path_factory.mktemp("ck") / "best.pt", 18)
    return Predictor.from_checkpoint(path)


def _scan(root):
    return read_scan(sorted(root.glob("*/scan_*.txt"))[0])


def test_one_pose_type_everywhere():
    assert PredictorPose is Pose and PoseEstimate is Pose


def test_final_pose_holds_the_network_pose(root, predictor):
    scan = _scan(root)
    pose = predictor.predict(scan, refine="none")
    assert pose.source == "network" and not pose.refined
    net = pose.network
    assert net is not None and net.source == "network" and net.network is None
    assert net.confidence is None and net.verified is None  # not judged on its own
    assert pose.symmetry == predictor.symmetry and net.symmetry == predictor.symmetry
    np.testing.assert_array_equal(pose.R_cam_bin, net.R_cam_bin)
    np.testing.assert_array_equal(pose.T_network, net.T_cam_bin)
    assert pose.path == str(scan.path) and pose.config == "gs6d-ere"
    d = pose.to_dict()
    assert d["network"] == {
        "rotation_matrix": net.R_cam_bin.tolist(),
        "translation_mm": net.t_cam_bin_mm.tolist(),
    }


def test_refined_pose_is_labelled_by_the_chosen_candidate(root, predictor):
    pose = predictor.predict(_scan(root), refine="icp")
    assert pose.refinement is not None
    assert pose.source == pose.refinement.chosen.source
    assert pose.refined == (pose.source != "network")
    assert pose.network is not None and pose.network.source == "network"


def test_checkpoint_source_series_are_relabelled_poses(root, predictor):
    from binpose.viz.sources import CheckpointSource

    scan = _scan(root)
    net, final = CheckpointSource(predictor, "m", refine="icp").estimate(scan)
    assert (net.source, final.source) == ("m", "m+icp")
    assert net.confidence is None and net.verified is None and not net.refined
    assert final.confidence is not None and isinstance(final.verified, bool)
    np.testing.assert_array_equal(net.R_cam_bin, final.R_network)
    (only,) = CheckpointSource(predictor, "m").estimate(scan)
    assert only.source == "m" and only.verified is not None


def test_errors_against_the_annotation_pose_match_evaluate(root, predictor):
    from binpose.evaluation import evaluate_predictors, select_entries

    entries = select_entries(root)
    (ev,) = evaluate_predictors([predictor], entries, batch_size=1, progress=False)
    scan = read_scan(entries[0].txt_path)
    truth = read_annotation(entries[0].txt_path).pose(symmetry=predictor.symmetry)
    err = predictor.predict(scan).network_pose.errors_to(truth)
    assert ev.results[0].rot_err_deg == err.rotation_deg
    assert ev.results[0].t_err_mm == err.translation_mm


def test_old_icp_result_as_a_pose():
    from baseline_icp import RefineResult

    from binpose.symmetry import NO_SYMMETRY

    T = np.eye(4)
    T[2, 3] = 1000.0
    accepted = RefineResult(T_cam_bin=T, accepted=True, initial=None, symmetry=NO_SYMMETRY)
    assert accepted.pose.source == "icp" and accepted.pose.refined
    assert accepted.pose.symmetry is NO_SYMMETRY
    np.testing.assert_array_equal(accepted.pose.T_cam_bin, T)
    kept = RefineResult(T_cam_bin=T, accepted=False, initial=None)
    assert kept.pose.source == "initial" and not kept.pose.refined
