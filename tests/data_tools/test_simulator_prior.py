"""The real cells' simulator: the real pose prior, scene variety, roots at the real poses.

The prior reads the real annotations from ``../shared/real-annotations`` (where CI and the
development machines have them; a test that needs them says so when they are absent) or
from a small folder in the same format written here.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from binpose.errors import BinposeError
from data_tools.simulator import (
    BIN_CLASSES,
    REFERENCE_CAMERA,
    build_scene,
    make_bin_mesh,
    sample_bin_spec,
    simulate_dataset,
)
from data_tools.simulator.bins import RANDOM_SIZE_CLASS, sample_random_bin_spec
from data_tools.simulator.prior import (
    CameraPrior,
    load_real_poses,
    pose_stats,
    real_annotations_dir,
    sample_prior_pose,
    visible_share,
)
from data_tools.simulator.scene import SceneVariety

REAL = real_annotations_dir()
needs_real = pytest.mark.skipif(
    not (REAL / "train_val_small.json").is_file(),
    reason=f"the real annotations are not at {REAL} (set BINPOSE_REAL_ANNOTATIONS)",
)


def _entry(scene: str, T: np.ndarray) -> dict:
    return {
        "dir": scene,
        "txt_path": f"{scene}\\scan_{abs(hash(T.tobytes())) % 1000:03d}.txt",
        "corners": [],
        "orig_transform": T.tolist(),
        "proper_transform": T.tolist(),
    }


@pytest.fixture()
def small_annotations(tmp_path: Path) -> Path:
    """A folder in the real annotations' format: four real scans, one synthetic."""
    rng = np.random.default_rng(0)
    entries = []
    for k, scene in enumerate(("GrayBoxPad", "SmallGoldenBox", "TestCarton", "dataset0")):
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # the bin's z towards the camera
        T[:3, 3] = [rng.uniform(-100, 100), rng.uniform(-100, 100), 1000.0 + 100 * k]
        entries.append(_entry(scene, T))
    for name in ("train_val_small.json", "train_val_large.json"):
        (tmp_path / name).write_text(json.dumps(entries))
    (tmp_path / "test_small.json").write_text("not read by the prior")
    return tmp_path


def test_the_prior_reads_the_real_train_val_scans_only(small_annotations: Path):
    poses = load_real_poses(str(small_annotations))
    assert len(poses) == 3  # dataset0 is synthetic: not the PhoXi's prior
    assert set(poses.bin_class) == {"grey_box", "golden_bin", "carton"}
    assert np.allclose(np.linalg.det(poses.R_cam_bin), 1.0)
    with pytest.raises(BinposeError, match=r"test_small\.json: unreadable"):
        load_real_poses(str(small_annotations), "test")  # the test split is its own call


def test_missing_annotations_are_one_clear_error(tmp_path: Path):
    with pytest.raises(BinposeError, match="BINPOSE_REAL_ANNOTATIONS"):
        load_real_poses(str(tmp_path / "nowhere"))


def test_draws_show_at_least_half_the_bin_and_meet_a_condition(small_annotations: Path):
    rng = np.random.default_rng(1)
    cam = REFERENCE_CAMERA.scaled(258, 193)
    spec = BIN_CLASSES["grey_box"]
    prior = CameraPrior(kind="real", annotations=str(small_annotations))
    for _ in range(20):
        T = sample_prior_pose(rng, prior, spec, cam)
        assert visible_share(T, spec, cam) >= 0.5
        assert T[2, 2] < 0  # the bin faces the scanner
    near = CameraPrior(kind="wide", min_visible=1.0, distance_mm=(600.0, 900.0))
    small = BIN_CLASSES["small_grey_basket"]
    for _ in range(10):
        T = sample_prior_pose(rng, near, small, cam)
        assert 600.0 <= np.linalg.norm(T[:3, 3]) <= 900.0
        assert visible_share(T, small, cam) == 1.0
    steep = CameraPrior(kind="wide", tilt_deg=(40.0, 60.0))
    T = sample_prior_pose(rng, steep, spec, cam)
    assert 40.0 <= np.degrees(np.arccos(-T[2, 2])) <= 60.0


def test_an_impossible_condition_is_a_clear_error():
    prior = CameraPrior(kind="wide", min_visible=1.0, distance_mm=(600.0, 601.0))
    with pytest.raises(BinposeError, match="no scanner pose of the wide prior"):
        sample_prior_pose(
            np.random.default_rng(0), prior, BIN_CLASSES["large_wooden_box"], REFERENCE_CAMERA,
            max_tries=50,
        )  # fmt: skip


@needs_real
def test_the_real_prior_matches_the_real_scans():
    from scipy.stats import ks_2samp

    real = load_real_poses()
    assert len(real) > 400  # 513 real PhoXi scans in train_val
    rng = np.random.default_rng(0)
    prior = CameraPrior(kind="real")
    T, specs = [], []
    for _ in range(800):
        spec = sample_bin_spec(rng, real.bin_class[int(rng.integers(len(real)))], 0.1)
        T.append(sample_prior_pose(rng, prior, spec, REFERENCE_CAMERA))
        specs.append(spec)
    sim = pose_stats(np.array(T), specs)
    ref = pose_stats(real.transforms(), [BIN_CLASSES[c] for c in real.bin_class])
    for q in ("distance_mm", "tilt_deg", "u", "v", "outside"):
        assert ks_2samp(sim[q], ref[q]).statistic <= 0.1, q
    assert np.mean(sim["outside"] > 0) > 0.1  # bins partly out of view are common


def test_legacy_roots_reproduce(tmp_path: Path):
    """Without the new options a root is what the simulator wrote before they existed
    (the digest was taken with the code of that time)."""
    from binpose.scans import read_scan

    simulate_dataset(
        tmp_path, scenes=4, scans_per_scene=3, width=129, height=97, seed=3, progress=False
    )
    h = hashlib.sha256()
    for f in sorted(tmp_path.glob("*/scan_*.txt")):
        s = read_scan(f)
        h.update(np.round(s.xyz.astype(np.float64), 2).tobytes())
        h.update(np.round(s.T_cam_bin, 4).tobytes())
    assert h.hexdigest()[:16] == "ba49984628aff242"


def test_a_full_bin_is_filled_and_flagged():
    rng = np.random.default_rng(2)
    spec = BIN_CLASSES["grey_box"]
    scene = build_scene(rng, spec, variety=SceneVariety(full_prob=1.0))
    items = [o for o in scene.objects if o.label == "item"]
    assert scene.full and len(items) >= 3
    inner_depth = spec.z_max - spec.z_min - spec.floor
    tops = [
        (
            np.linalg.inv(scene.T_world_bin)
            @ np.c_[o.mesh.vertices, np.ones(len(o.mesh.vertices))].T
        )[2].max()
        for o in items
    ]
    assert max(tops) - (spec.z_min + spec.floor) > 0.4 * inner_depth  # filled, not a few items


def test_a_drafted_bin_tapers_and_keeps_its_opening():
    import dataclasses

    spec = dataclasses.replace(BIN_CLASSES["carton"], draft_deg=6.0)
    mesh = make_bin_mesh(spec)
    lo, hi = spec.bounds
    assert np.allclose(mesh.vertices.max(0), hi) and np.isclose(mesh.vertices[:, 0].min(), lo[0])
    bottom = mesh.vertices[np.isclose(mesh.vertices[:, 2], lo[2])]
    expected = (hi[2] - lo[2]) * np.tan(np.radians(6.0))
    assert np.isclose(hi[1] - bottom[:, 1].max(), expected, atol=0.5)
    with pytest.raises(ValueError, match="draft"):
        dataclasses.replace(BIN_CLASSES["carton"], draft_deg=12.0)


def test_random_sizes_stay_in_their_range():
    rng = np.random.default_rng(4)
    for _ in range(30):
        s = sample_random_bin_spec(rng, (780.0, 900.0))
        assert s.name == RANDOM_SIZE_CLASS and 779.0 <= s.x_max - s.x_min <= 901.0
        assert s.y_half * 2 < s.x_max - s.x_min and s.z_max > 0 > s.z_min


def test_a_preset_root_records_its_variety(tmp_path: Path, small_annotations: Path):
    summary = simulate_dataset(
        tmp_path / "root", scenes=3, scans_per_scene=2, width=129, height=97, seed=1,
        synthetic_share=0.0, progress=False,
        pose_prior=CameraPrior(kind="real", annotations=str(small_annotations)),
        variety=SceneVariety(full_prob=1.0), random_size_share=1.0, draft_share=1.0,
        focal_scale_range=(0.6, 1.7),
    )  # fmt: skip
    d = summary.to_dict()
    assert all(s["full"] for s in d["scenes"])
    assert all(0.6 <= s["focal_scale"] <= 1.7 for s in d["scenes"])
    assert all(s["bin"]["name"] == RANDOM_SIZE_CLASS for s in d["scenes"])
    assert all(s["bin"]["draft_deg"] > 0 for s in d["scenes"])


@needs_real
def test_a_root_at_the_real_test_poses_holds_those_poses(tmp_path: Path):
    from binpose.scans import read_scan
    from data_tools.simulator.replay import simulate_at_real_poses

    summary = simulate_at_real_poses(tmp_path, split="test", max_scenes=2, progress=False)
    real = load_real_poses(None, "test")
    first = sorted(set(real.scene))[:2]
    expected = real.transforms()[[i for i, s in enumerate(real.scene) if s in first]]
    got = [read_scan(p).T_cam_bin for s in summary.scenes for p in s.scans]
    assert len(got) == len(expected)
    assert np.allclose(
        sorted(map(tuple, np.array(got)[:, :3, 3])),
        sorted(map(tuple, expected[:, :3, 3])),
        atol=1e-3,
    )
    assert [s.bin.name for s in summary.scenes] == [
        real.bin_class[real.scene.index(n)] for n in first
    ]


def test_a_root_without_the_real_annotations_is_refused_before_anything_is_written(
    tmp_path: Path,
):
    out = tmp_path / "root"
    prior = CameraPrior(kind="real", annotations=str(tmp_path / "nowhere"))
    with pytest.raises(BinposeError, match="train_val_small"):
        simulate_dataset(out, scenes=1, scans_per_scene=1, pose_prior=prior, progress=False)
    assert not out.exists()
