"""Writing and reading scans: round trips, the pinned text format, bad files, bytes."""

from __future__ import annotations

import numpy as np
import pytest
from scans_helpers import scan_arrays, transform
from testkit import corners_for

from binpose._deps import import_cv2
from binpose.errors import ScanFormatError
from binpose.scans import (
    decode_intensity_png,
    decode_positions_exr,
    mark_synthetic,
    read_annotation,
    read_scan,
    scan_from_arrays,
    write_prediction,
    write_scan,
)


def test_real_scan_round_trip(tmp_path):
    xyz, gray = scan_arrays(0)
    xyz[1, 1, 2] = np.nan  # non-finite -> invalid, written as 0
    T = transform(1)
    corners = corners_for(T)
    path = write_scan(tmp_path / "scene", 7, xyz, gray, T, corners)
    assert path == tmp_path / "scene" / "scan_007.txt"
    names = sorted(p.name for p in path.parent.iterdir())
    assert names == ["scan_007.txt", "scan_007_intensitymap.png", "scan_007_positions.exr"]

    scan = read_scan(path)
    expected = xyz.copy()
    expected[1, 1] = 0.0
    assert scan.xyz.dtype == np.float32 and scan.xyz.shape == (6, 8, 3)
    np.testing.assert_array_equal(scan.xyz, expected)
    valid = np.ones((6, 8), bool)
    valid[0, :2] = False
    valid[1, 1] = False
    np.testing.assert_array_equal(scan.valid, valid)
    np.testing.assert_array_equal(scan.intensity, gray.astype(np.float32) / 255.0)
    np.testing.assert_array_equal(scan.T_cam_bin, T)
    np.testing.assert_array_equal(scan.T_cam_bin_original, T)
    np.testing.assert_array_equal(scan.corners, corners)
    assert not scan.synthetic and not scan.det_fixed
    assert scan.positions_path == tmp_path / "scene" / "scan_007_positions.exr"
    assert scan.intensity_path.name == "scan_007_intensitymap.png"

    by_exr = read_scan(scan.positions_path)  # the EXR path finds the annotation too
    assert by_exr.path == path
    np.testing.assert_array_equal(by_exr.xyz, scan.xyz)
    np.testing.assert_array_equal(by_exr.T_cam_bin, T)


def test_exr_holds_xyz_in_opencv_channel_order(tmp_path):
    xyz = np.zeros((2, 3, 3), np.float32)
    xyz[..., 0], xyz[..., 1], xyz[..., 2] = 11.0, 22.0, 1333.0
    write_scan(tmp_path, 0, xyz)
    cv2 = import_cv2()
    bare = cv2.imread(
        str(tmp_path / "scan_000_positions.exr"), cv2.IMREAD_ANYCOLOR | cv2.IMREAD_ANYDEPTH
    )
    assert bare.dtype == np.float32 and bare.shape == (2, 3, 3)
    np.testing.assert_array_equal(bare[0, 0], [11.0, 22.0, 1333.0])  # [X, Y, Z]


def test_synthetic_scan_writes_colors_and_flag(tmp_path):
    xyz, _ = scan_arrays(2)
    rgb = np.random.default_rng(0).integers(0, 256, size=(6, 8, 3), dtype=np.uint8)
    path = write_scan(tmp_path / "dataset0", 0, xyz, rgb, transform(3), synthetic=True)
    assert (tmp_path / "dataset0" / "synthetic").is_file()
    assert (tmp_path / "dataset0" / "scan_000_colors.png").is_file()
    assert not (tmp_path / "dataset0" / "scan_000_intensitymap.png").exists()
    scan = read_scan(path)
    assert scan.synthetic and scan.corners is None
    cv2 = import_cv2()
    stored = cv2.imread(str(scan.intensity_path), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(stored[..., ::-1], rgb)  # written as RGB
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255.0
    np.testing.assert_array_equal(scan.intensity, gray)


def test_mark_synthetic_and_float_intensity(tmp_path):
    xyz, _ = scan_arrays(4)
    inten = np.linspace(0.0, 1.0, 48).reshape(6, 8)
    path = write_scan(tmp_path / "s", 1, xyz, inten, transform(4))
    assert not read_scan(path).synthetic
    mark_synthetic(tmp_path / "s")
    scan = read_scan(path)
    assert scan.synthetic
    np.testing.assert_array_equal(scan.intensity, np.rint(inten * 255).astype(np.float32) / 255)


def test_numbers_round_trip_float64_exactly(tmp_path):
    rng = np.random.default_rng(5)
    T = transform(6, t=(rng.normal() * 1e3, 1e-12, 123456.789012345678))
    T[:3, :3] *= 1.0 + 1e-16  # awkward float64 values
    corners = rng.normal(size=(8, 3)) * 10.0 ** rng.integers(-8, 8, size=(8, 3))
    path = write_scan(tmp_path, 0, scan_arrays(0)[0], T_cam_bin=T, corners=corners)
    ann = read_annotation(path)
    np.testing.assert_array_equal(ann.T_cam_bin_original, T)
    np.testing.assert_array_equal(ann.corners, corners)
    assert not any(".tmp" in p.name for p in tmp_path.iterdir())  # atomic: no leftovers


def test_annotation_text_layout_is_the_reference_one(tmp_path):
    T = np.array(
        [[0.0, -1.0, 0.0, 10.5], [1.0, 0.0, 0.0, -20.0], [0.0, 0.0, 1.0, 1200.0], [0, 0, 0, 1]]
    )
    path = write_scan(tmp_path, 3, scan_arrays(0)[0], T_cam_bin=T, corners=corners_for(T))
    lines = path.read_text().split("\n")
    assert lines[0] == "0 1 0 0 -1 0 0 0 0 0 1 0 10.5 -20 1200 1"  # column-major
    assert lines[1] == ""  # unused line 2
    assert len(lines) == 11 and lines[10] == ""  # 8 corners on lines 3-10, final newline
    assert all(len(ln.split(",")) == 3 for ln in lines[2:10])


def test_hand_written_annotation_pins_column_major_order(tmp_path):
    (tmp_path / "s").mkdir()
    txt = tmp_path / "s" / "scan_000.txt"
    # R = Rz(90 deg): columns (0,1,0), (-1,0,0), (0,0,1); t = (100, 200, 1500)
    txt.write_text("0 1 0 0 -1 0 0 0 0 0 1 0 100 200 1500 1\n\n")
    ann = read_annotation(txt)
    expected = np.array(
        [[0, -1, 0, 100], [1, 0, 0, 200], [0, 0, 1, 1500], [0, 0, 0, 1]], dtype=np.float64
    )
    np.testing.assert_array_equal(ann.T_cam_bin, expected)
    assert not ann.det_fixed and ann.corners is None


def test_hand_written_left_handed_annotation_is_det_fixed(tmp_path):
    xyz, gray = scan_arrays(0)
    write_scan(tmp_path, 4, xyz, gray)  # points only; the annotation written by hand
    txt = tmp_path / "scan_004.txt"
    # columns x = (1,0,0), y = (0,1,0), z = (0,0,-1): det = -1 (a left-handed annotation)
    txt.write_text("1 0 0 0 0 1 0 0 0 0 -1 0 5 6 700 1\nignored line two\n")
    scan = read_scan(txt)
    assert scan.det_fixed
    np.testing.assert_array_equal(
        scan.T_cam_bin_original,
        [[1, 0, 0, 5], [0, 1, 0, 6], [0, 0, -1, 700], [0, 0, 0, 1]],
    )
    np.testing.assert_array_equal(
        scan.T_cam_bin, [[1, 0, 0, 5], [0, -1, 0, 6], [0, 0, -1, 700], [0, 0, 0, 1]]
    )
    assert np.linalg.det(scan.T_cam_bin[:3, :3]) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("1 0 0 0 0 1 0 0 0 0 1 0 1 2 3\n", "line 1: expected 16 numbers"),
        ("1 0 0 0 0 1 0 0 0 0 1 0 1 2 3 1 7\n", "found 17"),
        ("1 0 0 0 0 1 0 0 0 0 1 0 1 2 abc 1\n", "line 1: 'abc' is not a number"),
        ("1 0 0 0 0 1 0 0 0 0 1 0 1 nan 3 1\n", "line 1: non-finite value 'nan'"),
        ("1 0 0 0 0 1 0 0 0 0 1 0 1 2 inf 1\n", "non-finite"),
        ("1 0 0 0.5 0 1 0 0 0 0 1 0 1 2 3 1\n", "bottom row"),
        ("", "line 1: empty"),
        ("1 0 0 0 0 1 0 0 0 0 1 0 1 2 3 1\n\n" + "1,2,3\n" * 7, "expected 8 corner lines"),
        ("1 0 0 0 0 1 0 0 0 0 1 0 1 2 3 1\n\n" + "1,2,3\n" * 3 + "1,2\n" + "1,2,3\n" * 4,
         "line 6: expected a corner 'x,y,z'"),
        ("1 0 0 0 0 1 0 0 0 0 1 0 1 2 3 1\n\n" + "1,2,3\n" * 7 + "1,x,3\n",
         "line 10: 'x' is not a number"),
    ],
)  # fmt: skip
def test_bad_annotations_name_file_and_line(tmp_path, text, fragment):
    write_scan(tmp_path, 0, scan_arrays(0)[0])
    txt = tmp_path / "scan_000.txt"
    txt.write_text(text)
    with pytest.raises(ScanFormatError) as err:
        read_scan(txt)
    assert err.value.path == txt
    assert fragment in err.value.message
    assert str(txt) in str(err.value)


def _exr_bytes(tmp_path, img):
    cv2 = import_cv2()
    p = tmp_path / "tmp_img.exr"
    assert cv2.imwrite(str(p), img)
    data = p.read_bytes()
    p.unlink()
    return data


def test_missing_truncated_and_corrupt_exr(tmp_path):
    path = write_scan(tmp_path, 0, *scan_arrays(0), T_cam_bin=transform(0))
    exr = tmp_path / "scan_000_positions.exr"
    good = exr.read_bytes()
    for cut in (len(good) // 2, 40, 3):
        exr.write_bytes(good[:cut])
        with pytest.raises(ScanFormatError, match=r"truncated or corrupt|not an OpenEXR") as e:
            read_scan(path)
        assert e.value.path == exr
    exr.write_bytes(b"\x00" * 200)
    with pytest.raises(ScanFormatError, match="not an OpenEXR file"):
        read_scan(path)
    exr.unlink()
    with pytest.raises(ScanFormatError, match="positions EXR not found") as e:
        read_scan(path)
    assert e.value.path == exr


@pytest.mark.parametrize(
    ("img", "fragment"),
    [
        (np.ones((4, 5), np.float32), "must have 3 channels (X, Y, Z), found 1"),
        (np.ones((4, 5, 4), np.float32), "must have 3 channels (X, Y, Z), found 4"),
    ],
)
def test_wrong_channel_count(tmp_path, img, fragment):
    path = write_scan(tmp_path, 0, *scan_arrays(0), T_cam_bin=transform(0))
    (tmp_path / "scan_000_positions.exr").write_bytes(_exr_bytes(tmp_path, img))
    with pytest.raises(ScanFormatError, match=fragment.replace("(", r"\(").replace(")", r"\)")):
        read_scan(path)


def test_wrong_dtype_png_in_exr_clothing(tmp_path):
    path = write_scan(tmp_path, 0, *scan_arrays(0), T_cam_bin=transform(0))
    cv2 = import_cv2()
    png = cv2.imencode(".png", np.zeros((6, 8, 3), np.uint8))[1].tobytes()
    (tmp_path / "scan_000_positions.exr").write_bytes(png)
    with pytest.raises(ScanFormatError, match="float32"):
        read_scan(path)


def test_intensity_of_another_size(tmp_path):
    path = write_scan(tmp_path, 0, *scan_arrays(0), T_cam_bin=transform(0))
    cv2 = import_cv2()
    cv2.imwrite(str(tmp_path / "scan_000_intensitymap.png"), np.zeros((3, 4), np.uint8))
    with pytest.raises(ScanFormatError, match="must match") as e:
        read_scan(path)
    assert e.value.path.name == "scan_000_intensitymap.png"


def test_not_a_scan_name(tmp_path):
    (tmp_path / "notes.txt").write_text("x")
    with pytest.raises(ScanFormatError, match="not a scan file name"):
        read_scan(tmp_path / "notes.txt")
    with pytest.raises(ScanFormatError, match="annotation file not found"):
        read_scan(tmp_path / "scan_001.txt")


def test_prediction_written_beside(tmp_path):
    T = transform(9)
    path = write_scan(tmp_path, 12, scan_arrays(0)[0], T_cam_bin=T)
    pred = write_prediction(path, T)
    assert pred == tmp_path / "prediction_scan_012.txt"
    np.testing.assert_array_equal(read_annotation(pred).T_cam_bin, T)
    assert write_prediction(tmp_path / "scan_012_positions.exr", T) == pred


def test_writer_validates_inputs(tmp_path):
    xyz = scan_arrays(0)[0]
    with pytest.raises(ValueError, match="xyz must be"):
        write_scan(tmp_path, 0, xyz[..., :2])
    with pytest.raises(ValueError, match="bottom row"):
        write_scan(tmp_path, 0, xyz, T_cam_bin=np.ones((4, 4)))
    with pytest.raises(ValueError, match="suffix"):
        write_scan(tmp_path, 0, xyz, suffix="../x")
    with pytest.raises(ValueError, match="index"):
        write_scan(tmp_path, -1, xyz)
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        write_scan(tmp_path, 0, xyz, np.full((6, 8), 2.0))
    assert list(tmp_path.iterdir()) == []  # nothing half-written


def test_decode_bytes_matches_files(tmp_path):
    xyz, gray = scan_arrays(3)
    xyz[2, 3] = (np.inf, 1.0, 1.0)
    path = write_scan(tmp_path, 0, xyz, gray, transform(0))
    scan = read_scan(path)
    xyz_b, valid_b = decode_positions_exr(scan.positions_path.read_bytes(), "upload.exr")
    np.testing.assert_array_equal(xyz_b, scan.xyz)
    np.testing.assert_array_equal(valid_b, scan.valid)
    assert not valid_b[2, 3] and (xyz_b[2, 3] == 0).all()
    gray_b = decode_intensity_png(scan.intensity_path.read_bytes(), "upload.png")
    np.testing.assert_array_equal(gray_b, scan.intensity)
    before = xyz.copy()
    arr = scan_from_arrays(xyz, gray)
    np.testing.assert_array_equal(xyz, before)  # the caller's array is left alone
    np.testing.assert_array_equal(arr.valid, scan.valid)
    np.testing.assert_array_equal(arr.xyz, scan.xyz)
    np.testing.assert_array_equal(arr.intensity, scan.intensity)
    assert arr.T_cam_bin is None


def test_decode_bad_bytes_names_input(tmp_path):
    good = _exr_bytes(tmp_path, np.ones((4, 5, 3), np.float32))
    for data, fragment in [
        (b"", "empty upload"),
        (good[: len(good) // 2], "truncated or corrupt"),
        (b"GIF89a" + b"\x00" * 50, "not an OpenEXR"),
        (_exr_bytes(tmp_path, np.ones((4, 5), np.float32)), "found 1"),
    ]:
        with pytest.raises(ScanFormatError, match=fragment) as e:
            decode_positions_exr(data, "my_upload.exr")
        assert str(e.value).startswith("my_upload.exr: ")
    with pytest.raises(ScanFormatError, match="unreadable intensity") as e:
        decode_intensity_png(b"not a png at all", "up.png")
    assert e.value.path.name == "up.png"
    with pytest.raises(ScanFormatError, match="empty upload"):
        decode_intensity_png(b"")
    with pytest.raises(ScanFormatError, match="must match"):
        scan_from_arrays(np.ones((4, 5, 3)), np.ones((4, 4)))
    with pytest.raises(ScanFormatError, match="within"):
        scan_from_arrays(np.ones((4, 5, 3)), np.full((4, 5), 1.5))


def test_reference_loader_reads_our_annotations(tmp_path):
    """The reference code's own parsing (np.loadtxt) gets the same T and corners."""
    T = transform(11)
    corners = corners_for(T)
    path = write_scan(tmp_path, 0, scan_arrays(0)[0], T_cam_bin=T, corners=corners)
    ref_T = np.loadtxt(path, max_rows=1).reshape([4, 4]).T
    ref_corners = np.loadtxt(path, skiprows=2, delimiter=",")
    np.testing.assert_array_equal(ref_T, T)
    np.testing.assert_array_equal(ref_corners, corners)


def test_scan_without_annotation(tmp_path):
    xyz, gray = scan_arrays(1)
    path = write_scan(tmp_path, 5, xyz, gray)
    assert path == tmp_path / "scan_005_positions.exr"
    scan = read_scan(path)
    assert scan.path == path and scan.T_cam_bin is None and scan.corners is None
    np.testing.assert_array_equal(scan.intensity, gray / np.float32(255.0))
