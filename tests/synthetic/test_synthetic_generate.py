"""``python -m synthetic generate`` / ``render``: files on disk, resuming, errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from binpose._deps import import_cv2
from synthetic.cli import main, parse_rotation
from synthetic.datasets import sample_dataset, split_sizes, zeta_deg
from synthetic.generate import GenerateSettings, generate_dataset
from synthetic.render import CubeRenderer
from synthetic.storage import DatasetFormatError, image_path, png_is_valid, read_labels

SCALE = 0.004  # 32 / 8 / 4 images
SIZE = 24


def _read_rgb(path):
    return import_cv2().imread(str(path))[..., ::-1]


def test_generate_writes_labels_images_plot_and_summary(tmp_path, capsys):
    out = tmp_path / "big"
    rc = main(
        [
            "generate",
            "--dataset",
            "big-hole",
            "--out",
            str(out),
            "--scale",
            str(SCALE),
            "--size",
            str(SIZE),
            "--seed",
            "2",
            "--workers",
            "1",
        ]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "ζ (median distance test -> train) =" in printed and "(paper: 17.5°)" in printed
    assert "hole check passed (φ = 50.0°)" in printed

    sizes = split_sizes(SCALE)
    expected = sample_dataset("big-hole", sizes, seed=2)
    manifest = json.loads((out / "dataset.json").read_text())
    assert manifest["status"] == "complete" and manifest["sizes"] == sizes
    assert manifest["zeta_deg"] == pytest.approx(zeta_deg(expected), abs=1e-12)
    assert manifest["holes"]["min_train_distance_deg"] >= 50.0
    assert manifest["images"] == {"total": 44, "rendered_now": 44, "already_present": 0}
    assert (out / "distribution.png").stat().st_size > 10_000

    renderer = CubeRenderer("voronoi", SIZE)
    for split, n in sizes.items():
        ids, R = read_labels(out / f"{split}.csv")
        np.testing.assert_array_equal(ids, np.arange(n))
        np.testing.assert_array_equal(R, expected[split])  # %.17g round-trips float64
        for i in (0, n - 1):
            img = _read_rgb(image_path(out, split, i))
            np.testing.assert_array_equal(img, renderer.render(R[i]))
    assert sorted(p.name for p in (out / "test").iterdir()) == [f"{i:06d}.png" for i in range(4)]


def test_generate_resumes_and_refuses_other_settings(tmp_path):
    out = tmp_path / "mono"
    settings = GenerateSettings("monochrome", scale=SCALE, size=SIZE)
    generate_dataset(out, settings, workers=1, progress=False, plot=False)
    victim = image_path(out, "train", 3)
    before = victim.read_bytes()
    victim.unlink()
    truncated = image_path(out, "val", 1)
    truncated.write_bytes(truncated.read_bytes()[:50])  # as if a copy broke off
    untouched = image_path(out, "test", 0)
    mtime = untouched.stat().st_mtime_ns

    m = generate_dataset(out, settings, workers=1, progress=False, plot=False)
    assert m["images"] == {"total": 44, "rendered_now": 2, "already_present": 42}
    assert victim.read_bytes() == before  # deterministic: the same bytes again
    assert png_is_valid(truncated, SIZE, SIZE)
    assert untouched.stat().st_mtime_ns == mtime
    assert not list(out.rglob(".*.tmp*"))  # no temporary files left behind

    with pytest.raises(DatasetFormatError, match="size: 24 there, 32 asked"):
        generate_dataset(out, GenerateSettings("monochrome", scale=SCALE, size=32), workers=1)
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(DatasetFormatError, match="not empty"):
        generate_dataset(tmp_path / "other", settings, workers=1)


def test_parallel_workers_give_the_same_images(tmp_path):
    settings = GenerateSettings("textured", scale=0.01, size=16)  # 80 + 20 + 10
    a = generate_dataset(tmp_path / "a", settings, workers=2, progress=False, plot=False)
    b = generate_dataset(tmp_path / "b", settings, workers=1, progress=False, plot=False)
    assert a["images"]["rendered_now"] == b["images"]["rendered_now"] == 110
    for split in ("train", "test"):
        for i in (0, 9):
            pa, pb = image_path(tmp_path / "a", split, i), image_path(tmp_path / "b", split, i)
            assert pa.read_bytes() == pb.read_bytes()


def test_render_command_and_rotation_formats(tmp_path, capsys):
    out = tmp_path / "one.png"
    assert main(["render", "--rotation", "30", "-45", "60", "--size", "32", "--out", str(out)]) == 0
    img = _read_rgb(out)
    assert img.shape == (32, 32, 3)
    R = parse_rotation([30, -45, 60])
    np.testing.assert_array_equal(img, CubeRenderer("voronoi", 32).render(R))
    # The same rotation in the other formats.
    from scipy.spatial.transform import Rotation

    ref = Rotation.from_euler("xyz", [30, -45, 60], degrees=True)
    np.testing.assert_allclose(R, ref.as_matrix(), atol=1e-14)
    np.testing.assert_allclose(parse_rotation(list(ref.as_quat())), R, atol=1e-12)
    np.testing.assert_allclose(
        parse_rotation(list(np.degrees(ref.as_rotvec())), "rotvec"), R, atol=1e-12
    )
    np.testing.assert_allclose(parse_rotation(list(R.ravel())), R)
    np.testing.assert_array_equal(parse_rotation(None), np.eye(3))

    assert main(["render", "--rotation", "1", "2", "--out", str(out)]) == 2
    assert main(["render", "--rotation", *"1 2 3 4 5 6 7 8 9".split(), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "error: --rotation got 2 numbers" in err and "not a rotation matrix" in err


def test_storage_reports_bad_label_files(tmp_path):
    bad = tmp_path / "train.csv"
    with pytest.raises(DatasetFormatError, match="not found"):
        read_labels(bad)
    bad.write_text("id,a\n0,1\n")
    with pytest.raises(DatasetFormatError, match="header must be"):
        read_labels(bad)
    header = "id,r11,r12,r13,r21,r22,r23,r31,r32,r33\n"
    bad.write_text(header + "0,1,0,0,0,1,0,0,0,x\n")
    with pytest.raises(DatasetFormatError, match="line 2"):
        read_labels(bad)
    bad.write_text(header + "0,1,0,0,0,1,0,0,0,1\n1,2,0,0,0,1,0,0,0,1\n")
    with pytest.raises(DatasetFormatError, match="line 3: the 9 numbers are not a rotation"):
        read_labels(bad)
    assert not png_is_valid(tmp_path / "missing.png", 8, 8)


def test_module_entry_point_help():
    out = subprocess.run(
        [sys.executable, "-m", "synthetic", "generate", "--help"],
        capture_output=True,
        text=True,
        check=True,
    )
    assert "--dataset {random,big-hole,many-holes,textured,monochrome}" in out.stdout
    assert "(default: 1.0)" in out.stdout
