"""Named bins, the fill level and the region of interest on simulated scans (real files,
the shipped model)."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest

from binpose.bins.catalogue import BinCatalogue
from binpose.bins.fill import fill_level, parse_grid
from binpose.bins.shapes import BIN_CLASSES
from binpose.cli import main
from binpose.errors import BinposeError
from binpose.scans import read_scan
from binpose.scans.roi import parse_roi


def _simulate(out, seed, bins=("golden_bin",), scenes=1, scans=1, **kw):
    from data_tools.simulator import simulate_dataset
    from data_tools.simulator.presets import PRESETS

    settings = {**PRESETS["bins-exact"], **kw}
    settings.pop("noise_scale", None)
    simulate_dataset(out, scenes=scenes, scans_per_scene=scans, width=258, height=193,
                     seed=seed, bin_specs=[BIN_CLASSES[b] for b in bins], progress=False,
                     left_handed_share=0.0, bad_share=0.0, **settings)  # fmt: skip
    return sorted(out.glob("*/scan_*.txt"))


@pytest.fixture(scope="module")
def fill_roots(tmp_path_factory):
    """Golden bins: empty (no clutter), half full, full, overfilled; one scan each."""
    from data_tools.simulator.scene import SceneVariety

    base = tmp_path_factory.mktemp("fill")
    kinds = {
        "empty": {"clutter": False},
        "half": {"variety": SceneVariety(full_prob=1.0, fill_range=(0.45, 0.5))},
        "full": {"variety": SceneVariety(full_prob=1.0, fill_range=(0.9, 0.95))},
        "over": {"variety": SceneVariety(full_prob=1.0, fill_range=(1.35, 1.4))},
    }
    return {k: _simulate(base / k, 7100 + i, **kw)[0] for i, (k, kw) in enumerate(kinds.items())}


def test_fill_levels_of_empty_half_and_full_bins_in_order(fill_roots):
    model = BinCatalogue().get("golden_bin").model()
    got = {}
    for kind, path in fill_roots.items():
        scan = read_scan(path)
        got[kind] = fill_level(scan.xyz, scan.valid, scan.T_cam_bin, model, grid=(2, 4))
        truth = json.loads((path.parent / "fill_truth.json").read_text())
        assert abs(got[kind].level - truth["level"]) <= 0.1, (kind, got[kind].level, truth)
    assert got["empty"].level < 0.02 and got["empty"].empty and not got["empty"].overfilled
    assert 0.3 < got["half"].level < 0.6 and not got["half"].empty
    assert 0.8 < got["full"].level < 1.05 and not got["full"].overfilled
    assert got["over"].level > 1.15 and got["over"].overfilled
    assert got["empty"].level < got["half"].level < got["full"].level < got["over"].level
    for f in got.values():
        assert len(f.grid) == 2 and all(len(row) == 4 for row in f.grid)
    # a wrong pose (the bin 80 mm lower) reads the floor as contents: the fill follows the pose
    scan = read_scan(fill_roots["empty"])
    T = scan.T_cam_bin.copy()
    T[:3, 3] -= T[:3, 2] * 80.0
    assert fill_level(scan.xyz, scan.valid, T, model).level > 0.3


def test_fill_grid_text():
    assert parse_grid("3x3") == (3, 3) and parse_grid("10X1") == (10, 1)
    for bad in ("3", "0x3", "11x2", "axb"):
        with pytest.raises(ValueError):
            parse_grid(bad)


def test_a_non_grey_bin_is_verified_only_with_its_bin_named(tmp_path, capsys):
    scan_txt = _simulate(tmp_path / "sim", 7200, bins=("small_white_basket",))[0]
    upload = tmp_path / "upload"  # what a user has: the scanner's files, no bin.stl
    upload.mkdir()
    stem = scan_txt.name.removesuffix(".txt")
    for suffix in ("_positions.exr", "_intensitymap.png"):
        shutil.copy(scan_txt.parent / f"{stem}{suffix}", upload / f"{stem}{suffix}")
    exr = upload / f"{stem}_positions.exr"
    truth = read_scan(scan_txt).T_cam_bin
    runs = {}
    for name in (None, "small_white_basket"):
        argv = ["predict", "pretrained", str(exr), "--json", "--no-write"]
        assert main(argv + (["--bin", name] if name else [])) == 0
        runs[name] = json.loads(capsys.readouterr().out)[0]
    named, unnamed = runs["small_white_basket"], runs[None]
    assert unnamed["bin"]["name"] == "default" and not unnamed["verified"]
    assert named["bin"] == {"name": "small_white_basket", "source": "built-in",
                            "size_mm": [384.0, 286.0, 170.0]}  # fmt: skip
    assert named["verified"], named["unverified_reason"]
    R = np.array(named["rotation_matrix"])
    from binpose.metrics import rotation_error_deg
    from binpose.symmetry import BIN_SYMMETRY

    assert rotation_error_deg(R, truth[:3, :3], symmetries=BIN_SYMMETRY) < 2.0
    assert named["fill"]["level"] is not None and named["fill"]["region_mm"]["rim_z"] == 95.0


def _two_bins():
    """A scan of a grey box and a small basket side by side, and their true poses."""
    from binpose.bins.shapes import make_bin_mesh
    from binpose.scans import scan_from_arrays
    from data_tools.simulator.meshes import look_at, make_transform, rot_z
    from data_tools.simulator.scanner import (
        REFERENCE_CAMERA,
        RayScene,
        ScannerModel,
        SceneObject,
        simulate_scan,
    )
    from data_tools.simulator.scene import floor_mesh

    placed = {}
    objects = [SceneObject(floor_mesh(), 0.3, "floor")]
    for name, y, yaw, albedo in (("grey_box", -380.0, 0.3, 0.4),
                                 ("small_white_basket", 340.0, -0.5, 0.8)):  # fmt: skip
        spec = BIN_CLASSES[name]
        T = make_transform(rot_z(yaw), (0.0, y, -spec.z_min))
        objects.append(SceneObject(make_bin_mesh(spec).transformed(T), albedo, name))
        placed[name] = T
    T_cam_world = np.linalg.inv(look_at(np.array([-700.0, 0.0, 1300.0]), np.zeros(3)))
    camera = REFERENCE_CAMERA.scaled(258, 193)
    sim = simulate_scan(RayScene(objects), T_cam_world, camera, ScannerModel(),
                        np.random.default_rng(0))  # fmt: skip
    scan = scan_from_arrays(sim.xyz, sim.intensity)
    return scan, {k: T_cam_world @ T for k, T in placed.items()}


def test_the_region_of_interest_picks_one_of_two_bins():
    from binpose.predictor import Predictor

    scan, truth = _two_bins()
    p = Predictor.from_checkpoint("pretrained", refine="icp")
    catalogue = BinCatalogue()
    for roi, name in (("0,0,129,193", "grey_box"), ("129,0,258,193", "small_white_basket")):
        pose = p.predict(scan, bin_model=catalogue.get(name).model(), roi=parse_roi(roi))
        err = pose.errors_to(truth[name])
        assert err.rotation_deg < 2.0 and err.translation_mm < 10.0, (name, err)
        assert pose.verified and pose.bin["name"] == name
    # a box in the camera frame (mm) around the basket picks it as well
    t = truth["small_white_basket"][:3, 3]
    box = ",".join(f"{v:g}" for v in (*(t - 350), *(t + 350)))
    pose = p.predict(scan, bin_model=catalogue.get("small_white_basket").model(),
                     roi=parse_roi(box))  # fmt: skip
    assert pose.errors_to(truth["small_white_basket"]).translation_mm < 10.0


def test_roi_masks_and_refusals():
    scan, _ = _two_bins()
    cut = parse_roi("10,20,50,60").apply(scan)
    assert cut.valid[:20].sum() == 0 and cut.valid[60:].sum() == 0 and cut.valid[:, 50:].sum() == 0
    assert cut.valid[20:60, 10:50].sum() == scan.valid[20:60, 10:50].sum()
    assert np.all(cut.xyz[~cut.valid] == 0)
    for bad, msg in (("1,2,3", "3 numbers"), ("5,5,2,9", "empty"), ("a,b,c,d", "give x0"),
                     ("0,0,1.5,4", "integers"), ("0,0,0,1,1,0", "empty")):  # fmt: skip
        with pytest.raises(BinposeError, match=msg):
            parse_roi(bad)
    from binpose.errors import ScanFormatError

    with pytest.raises(ScanFormatError, match="outside its 258x193 image"):
        parse_roi("300,0,400,10").mask(scan)


def test_bin_auto_keeps_the_right_bin(tmp_path):
    from binpose.cli._outputs import bin_choice
    from binpose.predictor import Predictor

    scan = read_scan(_simulate(tmp_path / "sim", 7300, bins=("carton",))[0])
    p = Predictor.from_checkpoint("pretrained", refine="icp")
    pose = p.predict(scan, bin_model=bin_choice("auto"))
    assert pose.bin["name"] == "carton", pose.bin
    assert [t["name"] for t in pose.bin["auto"]] == list(BIN_CLASSES)


def test_bin_auto_searches_the_scan_for_boxes_only_where_no_bin_verifies(tmp_path):
    """--bin auto tries every bin without the box search first: a wrong bin never verifies,
    and searching for each would cost every scan; the search runs where no bin verifies."""
    from binpose.cli._outputs import bin_choice
    from binpose.predictor import Predictor

    scan = read_scan(_simulate(tmp_path / "sim", 7301, bins=("grey_box",))[0])
    p = Predictor.from_checkpoint("pretrained", refine="icp")

    def boxes(pose):
        return [c.source for c in pose.refinement.candidates if c.source.startswith("box")]

    pose = p.predict(scan, bin_model=bin_choice("auto"))
    assert pose.bin["name"] == "grey_box" and pose.verified, pose.bin
    assert not any(t["source"].startswith("box") for t in pose.bin["auto"]), pose.bin["auto"]
    assert not boxes(pose)
    p.calibration = dataclasses.replace(p.calibration, threshold=1.0)  # nothing verifies
    pose = p.predict(scan, bin_model=bin_choice("auto"))
    assert not pose.verified and boxes(pose)
    # the first pass's context: no box hypotheses even where nothing verifies
    context = p.context_for(scan, bin_choice("grey_box"))
    assert context.accept is not None and not context.accept(context.verify(pose.T_cam_bin))
    plain = context.without_box_search()
    assert plain.verifier is context.verifier  # one verifier for both passes
    first = plain.refine(pose.network.T_cam_bin)
    assert not any(c.source.startswith("box") for c in first.candidates)
    assert any(
        c.source.startswith("box") for c in context.refine(pose.network.T_cam_bin).candidates
    )
