"""`binpose view` recordings, read back with rerun's own reader (rerun.chunk.RrdReader)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
from vizdata import ReviewData, Rrd

from binpose.metrics import rotation_error_deg, translation_error_mm
from binpose.scans import read_scan
from binpose.symmetry import BIN_SYMMETRY
from binpose.viz import recording as E
from binpose.viz.pipeline import ViewOptions, run_view
from binpose.viz.sources import PredictionFileSource


def _view(data: ReviewData, tmp_path: Path, **kw) -> tuple[object, Rrd]:
    out = tmp_path / "review.rrd"
    opts = ViewOptions(out=out, progress=False, **kw)
    result = run_view(data.paths, [PredictionFileSource("file")], opts)
    return result, Rrd(out)


def test_recording_layout_one_step_per_scan(review_data: ReviewData, tmp_path: Path):
    result, rrd = _view(review_data, tmp_path, show_symmetric=True)
    n = len(review_data.paths)
    assert len(result.logged) == n
    assert len(rrd.recordings) == 1 and len(rrd.blueprints) == 1  # the default layout
    assert {
        ("3D", "world"), ("2D", "world/camera"), ("TimeSeries", "errors/rotation_deg"),
        ("TimeSeries", "errors/translation_mm"), ("TimeSeries", "checks"), ("TextDocument", "info"),
    } == rrd.views()  # fmt: skip
    assert rrd.blueprint_rows["TimePanelBlueprint:timeline"] == [["scan"]]
    expected = {
        "/world", "/world/axes", "/world/scan", "/world/camera/intensity", "/world/annotation",
        "/world/annotation/box", "/world/annotation/mesh", "/world/annotation_corners",
        "/world/annotation_raw", "/world/annotation_symmetric", "/world/predictions/file",
        "/world/predictions/file/box", "/errors/rotation_deg/file",
        "/errors/translation_mm/file", "/checks/corner_disagreement_mm", "/info",
    }  # fmt: skip
    assert expected <= rrd.entities, expected - rrd.entities
    # static: the camera frame as world (RDF) and its axes
    assert rrd.static("/world")["ViewCoordinates:xyz"] is not None
    axes = np.array(rrd.static("/world/axes")["Arrows3D:vectors"])
    assert axes.shape == (3, 3) and np.allclose(axes, np.eye(3) * axes[0, 0])
    # one step per scan on the `scan` timeline, each logged once
    for entity, comp in ((E.POINTS, "Points3D:positions"), (E.INFO, "TextDocument:text")):
        values = rrd.steps("/" + entity, comp)
        assert sorted(values) == list(range(n))
        assert set(rrd.last_counts.values()) == {1}
    # in name order, each step's text names its file, real/synthetic and the det fix
    texts = rrd.steps("/info", "TextDocument:text")
    for step, path in enumerate(review_data.paths):
        text = texts[step][0]
        assert str(path) in text
        assert ("synthetic" in text) == (path.parent.name == "c_synth")
    left = review_data.paths.index(review_data.left_handed)
    assert "left-handed" in texts[left][0]
    raw_steps = rrd.steps("/world/annotation_raw", "Arrows3D:vectors")
    assert left in raw_steps  # the file's left-handed axes are drawn ...
    cleared = rrd.steps("/world/annotation_raw", "Clear:is_recursive")
    assert left + 1 in cleared  # ... and cleared on the next (right-handed) scan


def test_logged_bin_transforms_equal_annotations(review_data: ReviewData, tmp_path: Path):
    _, rrd = _view(review_data, tmp_path)
    mats = rrd.steps("/world/annotation", "Transform3D:mat3x3")
    trans = rrd.steps("/world/annotation", "Transform3D:translation")
    for step, path in enumerate(review_data.paths):
        scan = read_scan(path)
        R = np.array(mats[step][0]).reshape(3, 3).T  # rerun stores column-major
        t = np.array(trans[step][0])
        np.testing.assert_allclose(R, scan.T_cam_bin[:3, :3], atol=1e-6)
        np.testing.assert_allclose(t, scan.T_cam_bin[:3, 3], atol=1e-3)
        assert np.linalg.det(R) > 0  # the det-fixed one, not the file's reflection


def test_error_scalars_equal_metrics(review_data: ReviewData, tmp_path: Path):
    _, rrd = _view(review_data, tmp_path)
    rot = rrd.steps("/errors/rotation_deg/file", "Scalars:scalars")
    trans = rrd.steps("/errors/translation_mm/file", "Scalars:scalars")
    assert sorted(rot) == list(range(len(review_data.paths)))
    for step, path in enumerate(review_data.paths):
        T_gt = read_scan(path).T_cam_bin
        T_pred = review_data.predictions[path]
        want_r = rotation_error_deg(T_pred[:3, :3], T_gt[:3, :3], symmetries=BIN_SYMMETRY)
        want_t = translation_error_mm(T_pred[:3, 3], T_gt[:3, 3])
        assert rot[step][0] == pytest.approx(float(want_r), rel=1e-6, abs=1e-6)
        assert trans[step][0] == pytest.approx(float(want_t), rel=1e-6)
    far = review_data.paths.index(review_data.far_prediction)
    assert rot[far][0] == pytest.approx(70.0, abs=1e-3)
    assert max(rot.values(), key=lambda v: v[0]) == rot[far]  # the worst stands out


def test_points_thinned_to_budget_and_invalid_dropped(review_data: ReviewData, tmp_path: Path):
    budget = 300
    _, rrd = _view(review_data, tmp_path, max_points=budget)
    points = rrd.steps("/world/scan", "Points3D:positions")
    colors = rrd.steps("/world/scan", "Points3D:colors")
    for step, path in enumerate(review_data.paths):
        scan = read_scan(path)
        p = np.array(points[step], dtype=np.float64).reshape(-1, 3)
        assert len(p) == min(budget, int(scan.valid.sum()))
        assert not np.any(np.all(p == 0.0, axis=1))  # no invalid (0, 0, 0) point
        assert len(colors[step]) == len(p)
    image = rrd.steps("/world/camera/intensity", "Image:buffer")
    fmt = rrd.steps("/world/camera/intensity", "Image:format")
    assert sorted(image) == list(range(len(review_data.paths)))
    assert len(image[0][0]) == 24 * 32  # the (H, W) uint8 intensity image
    assert (fmt[0][0]["width"], fmt[0][0]["height"]) == (32, 24)
    gray = np.array(image[0][0], dtype=np.uint8).reshape(24, 32)
    scan = read_scan(review_data.paths[0])
    np.testing.assert_allclose(gray / 255.0, scan.intensity, atol=0.5 / 255 + 1e-6)


def test_report_lists_the_wrong_scans(review_data: ReviewData, tmp_path: Path):
    result, _ = _view(review_data, tmp_path)
    assert result.report_markdown == tmp_path / "review.md"
    with open(tmp_path / "review.csv", newline="") as fh:
        rows = {Path(r["path"]): r for r in csv.DictReader(fh)}
    assert set(rows) == {
        review_data.wrong_corners,
        review_data.all_invalid,
        review_data.far_prediction,
    }
    assert "corners-disagree" in rows[review_data.wrong_corners]["flags"]
    # without bin.stl only the part that breaks the box's shape is seen: <= the 40 mm shift
    assert 20.0 < float(rows[review_data.wrong_corners]["corner_disagreement_mm"]) <= 40.0
    assert "all-invalid" in rows[review_data.all_invalid]["flags"]
    assert "far-rotation file" in rows[review_data.far_prediction]["flags"]
    md = (tmp_path / "review.md").read_text()
    for p in rows:
        assert str(p) in md
    # the left-handed annotation and the bin.stl scene agree with their corners
    reviews = {r.path: r for r in result.reviews}
    assert reviews[review_data.left_handed].corner_disagreement_mm < 1e-3
    assert reviews[review_data.paths[4]].box_source == "bin.stl"
    assert reviews[review_data.paths[4]].corner_disagreement_mm < 1e-3


def test_worst_logs_the_k_worst_first(review_data: ReviewData, tmp_path: Path):
    result, rrd = _view(review_data, tmp_path, worst=2)
    # all-invalid scans rank first, then the largest rotation error
    assert [r.path for r in result.logged] == [review_data.all_invalid, review_data.far_prediction]
    assert len(result.reviews) == len(review_data.paths)  # the report still covers all
    rot = rrd.steps("/errors/rotation_deg/file", "Scalars:scalars")
    assert sorted(rot) == [0, 1] and rot[1][0] == pytest.approx(70.0, abs=1e-3)
    texts = rrd.steps("/info", "TextDocument:text")
    assert str(review_data.far_prediction) in texts[1][0]
    assert sorted(rrd.steps("/world/scan", "Points3D:positions")) == [0, 1]


def test_every_takes_every_nth_scan(review_data: ReviewData, tmp_path: Path):
    result, rrd = _view(review_data, tmp_path, every=3)
    assert [r.path for r in result.logged] == review_data.paths[::3]
    assert sorted(rrd.steps("/info", "TextDocument:text")) == list(range(len(result.logged)))


def test_simulated_dataset_roundtrip(tmp_path: Path):
    """Scans from the scanner simulator (bin.stl per scene, left-handed annotations)."""
    from binpose.scans import write_prediction
    from binpose.scans.discovery import discover
    from data_tools.simulator import simulate_dataset

    sim = simulate_dataset(
        tmp_path / "sim", scenes=2, scans_per_scene=2, width=64, height=48, seed=3,
        clutter=False, synthetic_share=0.5, left_handed_share=0.5, bad_share=0.0,
        progress=False,
    )  # fmt: skip
    paths = [e.txt_path for e in discover(tmp_path / "sim").entries]
    assert len(paths) == 4 and sim.left_handed
    rng = np.random.default_rng(0)
    preds = {}
    for p in paths:
        T = read_scan(p).T_cam_bin.copy()
        T[:3, 3] += rng.normal(scale=20.0, size=3)
        preds[p] = T
        write_prediction(p, T)
    out = tmp_path / "sim.rrd"
    result = run_view(paths, [PredictionFileSource("file")], ViewOptions(out=out, progress=False))
    rrd = Rrd(out)
    assert "/world/annotation/mesh" in rrd.entities  # bin.stl drawn under the annotation
    mats = rrd.steps("/world/annotation", "Transform3D:mat3x3")
    trans = rrd.steps("/errors/translation_mm/file", "Scalars:scalars")
    assert sorted(mats) == [0, 1, 2, 3]
    raw = rrd.steps("/world/annotation_raw", "Arrows3D:vectors")
    for step, p in enumerate(paths):
        scan = read_scan(p)
        R = np.array(mats[step][0]).reshape(3, 3).T
        np.testing.assert_allclose(R, scan.T_cam_bin[:3, :3], atol=1e-6)
        want = translation_error_mm(preds[p][:3, 3], scan.T_cam_bin[:3, 3])
        assert trans[step][0] == pytest.approx(float(want), rel=1e-6)
        assert (step in raw) == scan.det_fixed == (p in sim.left_handed)
    # the simulator writes consistent corners (checked against bin.stl): nothing flagged
    assert result.flagged == []
    assert all(r.box_source == "bin.stl" for r in result.reviews)


def test_unreadable_scan_is_reported_not_logged(review_data: ReviewData, tmp_path: Path):
    broken = review_data.paths[1]
    exr = broken.with_name(broken.stem + "_positions.exr")
    exr.write_bytes(exr.read_bytes()[:100])  # truncated
    result, rrd = _view(review_data, tmp_path)
    assert len(result.logged) == len(review_data.paths) - 1
    assert sorted(rrd.steps("/info", "TextDocument:text")) == list(range(len(result.logged)))
    flagged = {r.path: r for r in result.flagged}
    assert flagged[broken].flags[0].startswith("unreadable")
    assert str(exr) in (tmp_path / "review.md").read_text()  # the message names the file
    with open(tmp_path / "review.csv", newline="") as fh:
        row = next(r for r in csv.DictReader(fh) if Path(r["path"]) == broken)
    assert row["valid_fraction"] == "" and row["flags"].startswith("unreadable")


def test_a_crash_leaves_no_recording(review_data: ReviewData, tmp_path: Path):
    class Boom:
        labels = ("boom",)
        calls = 0

        def estimate(self, scan):
            Boom.calls += 1
            if Boom.calls == 2:
                raise RuntimeError("bug in a source")
            return []

    out = tmp_path / "crash.rrd"
    with pytest.raises(RuntimeError, match="bug in a source"):
        run_view(review_data.paths, [Boom()], ViewOptions(out=out, progress=False))
    assert list(tmp_path.glob("*crash*")) == []  # neither the file nor its temporary


def test_unverified_poses_come_first_in_the_report(tmp_path: Path):
    from binpose.viz.review import PoseEstimate, ReviewThresholds, ScanReview, write_report

    T = np.eye(4)
    T[2, 3] = 1000.0

    def review(name: str, verified: bool, confidence: float, err_deg: float) -> ScanReview:
        r = ScanReview(
            path=tmp_path / name / "scan_000.txt", has_annotation=True, valid_fraction=0.5
        )
        c, s = np.cos(np.radians(err_deg)), np.sin(np.radians(err_deg))
        est = PoseEstimate("m+icp", np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]]), T[:3, 3],
                           refined=True, confidence=confidence, verified=verified)  # fmt: skip
        r.add_estimate(est, T)
        r.apply_thresholds(ReviewThresholds())
        return r

    reviews = [
        review("far_but_verified", True, 0.95, 40.0),  # (a wrong label, say)
        review("unsure", False, 0.6, 1.0),
        review("fine", True, 0.99, 0.5),
        review("very_unsure", False, 0.1, 2.0),
    ]
    md, csv_path = tmp_path / "review.md", tmp_path / "review.csv"
    flagged = write_report(reviews, md, csv_path, ReviewThresholds())
    assert [r.path.parent.name for r in flagged] == ["very_unsure", "unsure", "far_but_verified"]
    assert "unverified m+icp (confidence 0.10)" in flagged[0].flags
    text = md.read_text()
    assert text.index("very_unsure") < text.index("unsure/") < text.index("far_but_verified")
    assert "fine" not in text


def test_the_scanner_is_a_pinhole_so_boxes_project_onto_the_image(tmp_path: Path):
    """A simulated (truly organised) scan: its fitted pinhole is logged at world/camera."""
    from binpose.scans.pinhole import fit_pinhole
    from data_tools.simulator import simulate_dataset

    root = tmp_path / "sim"
    simulate_dataset(root, scenes=1, scans_per_scene=1, width=64, height=48, seed=5,
                     synthetic_share=0.0, progress=False)  # fmt: skip
    paths = sorted(root.glob("*/scan_000.txt"))
    out = tmp_path / "review.rrd"
    run_view(paths, [], ViewOptions(out=out, progress=False))
    rrd = Rrd(out)
    pin = fit_pinhole(read_scan(paths[0]).xyz, read_scan(paths[0]).valid)
    assert pin is not None and pin.rms_px < 0.5
    (K,) = rrd.steps("/world/camera", "Pinhole:image_from_camera").values()
    K = np.array(K, dtype=np.float64).reshape(3, 3).T  # rerun stores it column-major
    np.testing.assert_allclose([K[0, 0], K[1, 1]], [pin.fx, pin.fy], rtol=1e-5)
    np.testing.assert_allclose(K[:2, 2], [pin.cx + 0.5, pin.cy + 0.5], atol=1e-3)
    # the simulator's camera is the PhoXi's scaled to 64 px: fx = 2362 * 64 / 2064
    assert abs(pin.fx - 2362 * 64 / 2064) < 0.5
    assert rrd.steps("/world/camera/intensity", "Image:buffer")
    assert ("2D", "world/camera") in rrd.views()
