"""The recipe's generator settings: distance range, noise scale and the named presets."""

from __future__ import annotations

import json

import numpy as np
import pytest

from binpose.cli import main as cli
from binpose.errors import BinposeError
from binpose.scans import discover, read_scan
from data_tools.simulator import ScannerModel, simulate_dataset
from data_tools.simulator.presets import HELD_OUT_CLASS, PRESETS

SMALL = {"scans_per_scene": 3, "width": 64, "height": 48, "bad_share": 0.0, "progress": False}


def test_distance_range_is_kept(tmp_path):
    simulate_dataset(tmp_path / "r", scenes=2, seed=3, distance_mm=(1500.0, 1700.0), **SMALL)
    for e in discover(tmp_path / "r").entries:
        d = float(np.linalg.norm(read_scan(e.txt_path).T_cam_bin[:3, 3]))
        assert 1500.0 <= d <= 1700.0


def test_noise_scale_scales_every_random_error():
    base = ScannerModel()
    noisy = base.with_noise_scale(1.5)
    assert noisy.sigma0_mm == pytest.approx(1.5 * base.sigma0_mm)
    assert noisy.sigma_z_mm == pytest.approx(1.5 * base.sigma_z_mm)
    assert noisy.speckle_dropout == pytest.approx(1.5 * base.speckle_dropout)
    assert noisy.intensity_noise == pytest.approx(1.5 * base.intensity_noise)
    assert base.with_noise_scale(1.0) == base
    with pytest.raises(ValueError, match="noise scale"):
        base.with_noise_scale(float("nan"))


def test_noisier_scanner_gives_noisier_points(tmp_path):
    """Same seed, same scenes and poses: only the random errors differ, by the scale."""
    kw = {"scenes": 1, "seed": 5, "clutter": False, **SMALL}
    a = simulate_dataset(tmp_path / "a", **kw)
    b = simulate_dataset(tmp_path / "b", scanner=ScannerModel().with_noise_scale(3.0), **kw)
    ideal = simulate_dataset(tmp_path / "i", scanner=ScannerModel.ideal(), **kw)
    sa, sb, si = (read_scan(s.scenes[0].scans[0]) for s in (a, b, ideal))
    both = sa.valid & sb.valid & si.valid
    err_a = np.abs(sa.xyz[both, 2] - si.xyz[both, 2]).mean()
    err_b = np.abs(sb.xyz[both, 2] - si.xyz[both, 2]).mean()
    assert 2.0 < err_b / err_a < 4.0


def test_held_out_preset_writes_only_the_held_out_class(tmp_path, capsys):
    root = tmp_path / "held"
    argv = ["data", "simulate", "--out", str(root), "--preset", "held-out", "--json"]
    assert cli([*argv, "--scenes", "2", "--scans-per-scene", "2", "--width", "64"]) == 0
    summary = json.loads(capsys.readouterr().out)
    assert {s["bin"]["name"] for s in summary["scenes"]} == {HELD_OUT_CLASS}
    assert summary["synthetic_scans"] == 0
    assert HELD_OUT_CLASS not in PRESETS["recipe-train"]["bin_classes"]
    # an explicit option wins over the preset's
    argv = ["data", "simulate", "--out", str(tmp_path / "x"), "--preset", "held-out", "--json"]
    assert cli([*argv, "--scenes", "1", "--scans-per-scene", "1", "--bin-class", "carton"]) == 0
    assert json.loads(capsys.readouterr().out)["scenes"][0]["bin"]["name"] == "carton"


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--noise-scale", "-1"], "--noise-scale: noise scale must be a finite number >= 0"),
        (["--no-noise", "--noise-scale", "2"], "contradict"),
        (["--distance", "900", "800"], "distance_mm must be (lo, hi)"),
    ],
)
def test_bad_generator_settings_are_one_line_errors(tmp_path, capsys, extra, message):
    argv = ["data", "simulate", "--out", str(tmp_path / "r"), "--scenes", "1", *extra]
    assert cli(argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and "Traceback" not in err


def test_noise_domain_randomisation_draws_a_scale_per_scene(tmp_path):
    plain = simulate_dataset(tmp_path / "p", scenes=2, seed=4, **SMALL)
    assert [s.noise_scale for s in plain.scenes] == [1.0, 1.0]
    dr = simulate_dataset(tmp_path / "d", scenes=4, seed=4, noise_scale_range=(0.5, 2.0), **SMALL)
    scales = [s.noise_scale for s in dr.scenes]
    assert all(0.5 <= v <= 2.0 for v in scales) and len(set(scales)) == 4
    again = simulate_dataset(
        tmp_path / "a", scenes=4, seed=4, noise_scale_range=(0.5, 2.0), **SMALL
    )
    assert [s.noise_scale for s in again.scenes] == scales  # seeded
    with pytest.raises(BinposeError, match="noise_scale_range"):
        simulate_dataset(tmp_path / "x", scenes=1, noise_scale_range=(2.0, 1.0), **SMALL)
