"""Every scan file a scanner SDK writes, read into the same Scan as the dataset's EXR.

The files are real: PCD and PLY written by hand (ASCII, binary, both byte orders) and by
open3d, X/Y/Z-channel EXRs written with the OpenEXR package, arrays with numpy. Each round
trip is compared with :func:`read_scan` of the same points written as a dataset scan.
"""

from __future__ import annotations

import io
import shutil
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from scans_helpers import scan_arrays, transform

from binpose._deps import import_cv2, import_open3d
from binpose.errors import ScanFormatError
from binpose.scans import (
    MissingSizeError,
    collect_scan_paths,
    decode_any_scan,
    decode_positions_exr,
    parse_size,
    read_any_scan,
    read_scan,
    scan_kind,
    write_scan,
)
from binpose.scans.formats import intensity_to_unit

H, W = 6, 8


# -- writers ------------------------------------------------------------------------------
def raw_scan() -> tuple[np.ndarray, np.ndarray]:
    """(H, W, 3) float32 mm with unmeasured (0), a NaN, one beyond the range, one behind
    the camera; (H, W) uint8 gray."""
    xyz, gray = scan_arrays(7, H, W)
    xyz[1, 2] = np.nan
    xyz[2, 3, 2] = 5000.0
    xyz[3, 4, 2] = -20.0
    return xyz, gray


@pytest.fixture
def reference(tmp_path) -> tuple:
    """The raw arrays and the dataset path's Scan of them (EXR + intensity PNG)."""
    xyz, gray = raw_scan()
    txt = write_scan(tmp_path / "dataset", 0, xyz, gray, transform(0))
    return xyz, gray, read_scan(txt)


def assert_same_scan(scan, ref, intensity: bool = True) -> None:
    np.testing.assert_array_equal(scan.xyz, ref.xyz)
    np.testing.assert_array_equal(scan.valid, ref.valid)
    assert scan.xyz.dtype == np.float32 and scan.valid.dtype == bool
    if intensity:
        assert scan.intensity is not None and scan.intensity.dtype == np.float32
        np.testing.assert_array_equal(scan.intensity, ref.intensity)
    assert scan.dropped.z_not_positive == ref.dropped.z_not_positive == 1
    assert scan.dropped.out_of_range == ref.dropped.out_of_range == 1


_NP_TO_PCD = {"f4": ("F", 4), "f8": ("F", 8), "u1": ("U", 1), "u2": ("U", 2), "u4": ("U", 4)}


def write_pcd(
    path: Path,
    xyz: np.ndarray,
    fields: dict[str, np.ndarray] | None = None,
    *,
    encoding: str = "binary",
    size: tuple[int, int] | None = None,
) -> Path:
    """A PCD as PCL writes it: points (H, W, 3) mm, NaN for the unmeasured (0, 0, 0), and
    extra (H, W) ``fields``; organised as ``size`` (default W x H; (N, 1) = unorganised)."""
    h, w = xyz.shape[:2]
    width, height = size or (w, h)
    pts = xyz.reshape(-1, 3).astype(np.float32).copy()
    pts[(pts == 0).all(axis=1)] = np.nan
    cols = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    cols.update({k: np.asarray(v).reshape(-1) for k, v in (fields or {}).items()})
    kinds = [_NP_TO_PCD[c.dtype.str[1:]] for c in cols.values()]
    header = (
        "# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\n"
        f"FIELDS {' '.join(cols)}\nSIZE {' '.join(str(s) for _, s in kinds)}\n"
        f"TYPE {' '.join(t for t, _ in kinds)}\nCOUNT {' '.join('1' for _ in cols)}\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {width * height}\n"
        f"DATA {encoding}\n"
    )
    if encoding == "ascii":
        rows = io.StringIO()
        table = np.column_stack([c.astype(np.float64) for c in cols.values()])
        fmt = ["%.9g" if t == "F" else "%d" for t, _ in kinds]
        np.savetxt(rows, table, fmt=fmt)
        path.write_text(header + rows.getvalue())
    else:
        rec = np.zeros(len(pts), [(k, c.dtype.newbyteorder("<")) for k, c in cols.items()])
        for k, c in cols.items():
            rec[k] = c
        path.write_bytes(header.encode() + rec.tobytes())
    return path


def write_pcd_open3d(path: Path, xyz: np.ndarray, gray: np.ndarray, organised: bool) -> Path:
    """A binary_compressed PCD written by open3d (always WIDTH N, HEIGHT 1); organised: the
    header's WIDTH/HEIGHT are set to the image's (the compressed data does not change)."""
    o3d = import_open3d()
    pts = xyz.reshape(-1, 3).astype(np.float32).copy()
    pts[(pts == 0).all(axis=1)] = np.nan
    cloud = o3d.t.geometry.PointCloud()
    cloud.point.positions = o3d.core.Tensor(pts)
    cloud.point.intensity = o3d.core.Tensor(gray.reshape(-1, 1).astype(np.float32) / 255)
    assert o3d.t.io.write_point_cloud(str(path), cloud, write_ascii=False, compressed=True)
    data = path.read_bytes()
    assert b"DATA binary_compressed" in data
    if organised:
        h, w = xyz.shape[:2]
        data = data.replace(
            f"WIDTH {h * w}\nHEIGHT 1\n".encode(), f"WIDTH {w}\nHEIGHT {h}\n".encode()
        )
        path.write_bytes(data)
    return path


_NP_TO_PLY = {"f4": "float", "f8": "double", "u1": "uchar", "u2": "ushort", "u4": "uint"}


def write_ply(
    path: Path,
    xyz: np.ndarray,
    props: dict[str, np.ndarray] | None = None,
    *,
    fmt: str = "binary_little_endian",
    comments: tuple[str, ...] = (),
    phoxi_size: tuple[int, int] | None = None,
) -> Path:
    """A PLY as PhoXi writes it: one vertex per pixel, row-major, (0, 0, 0) for invalid
    (NaN written as 0 too); extra vertex ``props`` (H, W); header ``comments`` lines
    (``comment ...`` / ``obj_info ...``); PhoXi's camera and phoxi_frame_params elements."""
    pts = np.nan_to_num(xyz.reshape(-1, 3).astype(np.float32), nan=0.0)
    cols = {"x": pts[:, 0], "y": pts[:, 1], "z": pts[:, 2]}
    cols.update({k: np.asarray(v).reshape(-1) for k, v in (props or {}).items()})
    elements = [("vertex", cols)]
    if phoxi_size is not None:
        elements.append(("camera", {f"c{i}": np.zeros(1, np.float32) for i in range(12)}))
        frame = {
            "frame_width": np.array([phoxi_size[0]], np.uint32),
            "frame_height": np.array([phoxi_size[1]], np.uint32),
            "frame_index": np.array([3], np.uint32),
            "frame_start_time": np.array([1.5], np.float32),
            "frame_duration": np.array([0.2], np.float32),
        }
        elements.append(("phoxi_frame_params", frame))
    lines = ["ply", f"format {fmt} 1.0", *comments]
    for name, c in elements:
        lines.append(f"element {name} {len(next(iter(c.values())))}")
        lines += [f"property {_NP_TO_PLY[v.dtype.str[1:]]} {k}" for k, v in c.items()]
    lines.append("end_header")
    body = b""
    for _, c in elements:
        if fmt == "ascii":
            table = np.column_stack([v.astype(np.float64) for v in c.values()])
            kinds = ["%.9g" if v.dtype.kind == "f" else "%d" for v in c.values()]
            out = io.StringIO()
            np.savetxt(out, table, fmt=kinds)
            body += out.getvalue().encode()
        else:
            order = "<" if fmt == "binary_little_endian" else ">"
            rec = np.zeros(
                len(next(iter(c.values()))),
                [(k, v.dtype.newbyteorder(order)) for k, v in c.items()],
            )
            for k, v in c.items():
                rec[k] = v
            body += rec.tobytes()
    path.write_bytes(("\n".join(lines) + "\n").encode() + body)
    return path


def write_xyz_exr(path: Path, xyz: np.ndarray, names=("X", "Y", "Z"), dtype=np.float32) -> Path:
    """An EXR whose channels are named X, Y, Z (as other SDKs write), with OpenEXR."""
    channels = {n: np.ascontiguousarray(xyz[..., i]).astype(dtype) for i, n in enumerate(names)}
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, channels).write(str(path))
    return path


def _one_line_error(err: pytest.ExceptionInfo, path: Path, fragment: str) -> None:
    assert err.value.path == path
    assert str(err.value).startswith(f"{path}: ")
    assert "\n" not in str(err.value)
    assert fragment in err.value.message, err.value.message


# -- the dataset's files and other EXRs ---------------------------------------------------
def test_dataset_files_are_read_as_read_scan(reference):
    _, _, ref = reference
    for path in (ref.path, ref.positions_path):
        scan = read_any_scan(path)
        assert_same_scan(scan, ref)
        assert scan.path == ref.path and scan.intensity_path == ref.intensity_path
        np.testing.assert_array_equal(scan.T_cam_bin, ref.T_cam_bin)


@pytest.mark.parametrize(
    ("exr_name", "png_name", "found"),
    [
        ("capture7.exr", "capture7_intensitymap.png", True),
        ("capture7.exr", "capture7_intensity.png", True),
        ("capture7.exr", "capture7.png", True),
        ("capture7_positions.exr", "capture7_colors.png", True),
        ("capture7_positions.exr", "capture7.png", True),
        ("capture7.exr", "capture8.png", False),  # not named after it: not taken
        ("capture7.exr", "intensity.png", False),
    ],
)
def test_exr_of_any_name_takes_only_its_own_png(tmp_path, reference, exr_name, png_name, found):
    _, _, ref = reference
    exr = tmp_path / "sdk" / exr_name
    exr.parent.mkdir()
    shutil.copy(ref.positions_path, exr)
    shutil.copy(ref.intensity_path, exr.parent / png_name)
    scan = read_any_scan(exr)
    assert_same_scan(scan, ref, intensity=found)
    assert scan.path == exr and scan.positions_path == exr and scan.T_cam_bin is None
    if found:
        assert scan.intensity_path == exr.parent / png_name
    else:
        assert scan.intensity is None and scan.intensity_path is None


@pytest.mark.parametrize(
    ("names", "dtype"),
    [
        (("X", "Y", "Z"), np.float32),
        (("x", "y", "z"), np.float32),
        (("P.X", "P.Y", "P.Z"), np.float32),
        (("X", "Y", "Z"), np.float16),
    ],
    ids=["XYZ", "xyz", "layer-P", "half"],
)
def test_xyz_channel_exr(tmp_path, reference, names, dtype):
    xyz, gray, ref = reference
    stored = xyz.astype(dtype).astype(np.float32)
    exr = write_xyz_exr(tmp_path / "cam.exr", xyz, names, dtype)
    cv2 = import_cv2()
    img = cv2.imread(str(exr), cv2.IMREAD_UNCHANGED)
    assert img is None or img.ndim == 2  # what OpenCV makes of it: not the points
    cv2.imwrite(str(tmp_path / "cam_intensitymap.png"), gray)
    scan = read_any_scan(exr)
    want = read_scan(write_scan(tmp_path / "ref", 0, stored, gray))
    assert_same_scan(scan, want)
    if dtype == np.float32:
        assert_same_scan(scan, ref)
    # the same bytes uploaded, and under the dataset's name through read_scan
    up = decode_any_scan(exr.read_bytes(), "upload.exr")
    np.testing.assert_array_equal(up.xyz, want.xyz)
    xyz_b, valid_b = decode_positions_exr(exr.read_bytes(), "upload.exr")
    np.testing.assert_array_equal(xyz_b, want.xyz)
    np.testing.assert_array_equal(valid_b, want.valid)
    shutil.copy(exr, want.positions_path)
    assert_same_scan(read_scan(want.path), want)


def test_xyz_channels_in_a_later_part(tmp_path, reference):
    xyz, _, ref = reference
    head = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    first = OpenEXR.Part(dict(head), {"R": np.ones((H, W), np.float32)}, "preview")
    points = OpenEXR.Part(
        dict(head), {c: np.ascontiguousarray(xyz[..., i]) for i, c in enumerate("XYZ")}, "points"
    )
    path = tmp_path / "multi.exr"
    OpenEXR.File([first, points]).write(str(path))
    assert_same_scan(read_any_scan(path), ref, intensity=False)


@pytest.mark.parametrize(
    ("build", "fragment"),
    [
        (lambda p, xyz: write_xyz_exr(p, xyz[..., :2], ("X", "Y")), "3 channels"),
        (lambda p, xyz: OpenEXR.File(
            {"type": OpenEXR.scanlineimage},
            {c: np.ones((H, W), np.uint32) for c in "XYZ"}).write(str(p)), "found uint32"),
        (lambda p, xyz: p.write_bytes(write_xyz_exr(p, xyz).read_bytes()[:300]),
         "truncated or corrupt"),
    ],
    ids=["only-X-Y", "uint32", "truncated"],
)  # fmt: skip
def test_bad_xyz_exr(tmp_path, build, fragment):
    path = tmp_path / "bad.exr"
    build(path, raw_scan()[0])
    with pytest.raises(ScanFormatError) as err:
        read_any_scan(path)
    _one_line_error(err, path, fragment)


# -- arrays ---------------------------------------------------------------------------------
@pytest.mark.parametrize("layout", ["npy4", "npy3", "npz1", "npz_xyz_intensity"])
def test_arrays_round_trip(tmp_path, reference, layout):
    xyz, gray, ref = reference
    g = gray.astype(np.float32) / np.float32(255.0)
    path = tmp_path / ("scan.npy" if layout.startswith("npy") else "scan.npz")
    if layout == "npy4":
        np.save(path, np.dstack([xyz, g]))
    elif layout == "npy3":
        np.save(path, xyz)
    elif layout == "npz1":
        np.savez_compressed(path, anything=np.dstack([xyz, g]))
    else:
        np.savez(path, xyz=xyz, intensity=g)
    scan = read_any_scan(path)
    assert_same_scan(scan, ref, intensity=layout != "npy3")
    assert scan.path == path and scan.positions_path == path
    assert scan.dropped.non_finite == 1  # the NaN (the EXR writer stores it as 0)


# -- PCD ----------------------------------------------------------------------------------
@pytest.mark.parametrize("encoding", ["ascii", "binary"])
@pytest.mark.parametrize("texture", ["float", "uint8", "rgb-float", "rgb-uint32", "none"])
def test_pcd_round_trip(tmp_path, reference, encoding, texture):
    xyz, gray, ref = reference
    g = gray.astype(np.float32) / np.float32(255.0)
    packed = (gray.astype(np.uint32) << 16) | (gray.astype(np.uint32) << 8) | gray
    fields = {
        "float": {"intensity": g},
        "uint8": {"intensity": gray},
        "rgb-float": {"rgb": packed.view(np.float32)},  # PCL's packed float
        "rgb-uint32": {"rgb": packed},
        "none": {},
    }[texture]
    path = write_pcd(tmp_path / "cloud.pcd", xyz, fields, encoding=encoding)
    scan = read_any_scan(path)
    assert_same_scan(scan, ref, intensity=texture != "none")
    assert scan.intensity is not None or texture == "none"
    # the unmeasured pixels are NaN in a PCD (PCL's convention): unmeasured, not dropped
    assert scan.dropped.non_finite == 0
    assert scan.dropped.total == ref.dropped.total  # the out-of-range and behind points


def test_pcd_binary_compressed_written_by_open3d(tmp_path, reference):
    xyz, gray, ref = reference
    path = write_pcd_open3d(tmp_path / "o3d.pcd", xyz, gray, organised=True)
    assert_same_scan(read_any_scan(path), ref)
    up = decode_any_scan(path.read_bytes(), "upload.pcd")  # through a temporary file
    assert_same_scan(up, ref)
    flat = write_pcd_open3d(tmp_path / "flat.pcd", xyz, gray, organised=False)
    with pytest.raises(MissingSizeError) as err:
        read_any_scan(flat)
    _one_line_error(err, flat, f"unorganised point cloud of {H * W} points")
    assert_same_scan(read_any_scan(flat, size=(W, H)), ref)


def test_unorganised_pcd_takes_the_size(tmp_path, reference):
    xyz, gray, ref = reference
    g = {"intensity": gray.astype(np.float32) / 255}
    path = write_pcd(tmp_path / "flat.pcd", xyz, g, size=(H * W, 1))
    with pytest.raises(MissingSizeError, match="HEIGHT > 1"):
        read_any_scan(path)
    assert_same_scan(read_any_scan(path, size=(W, H)), ref)
    assert_same_scan(read_any_scan(write_pcd(tmp_path / "o.pcd", xyz, g), size=(W, H)), ref)
    cases = [
        (tmp_path / "o.pcd", (H, W), "the file is 8x6 (WIDTH x HEIGHT) but the given size is 6x8"),
        (path, (W, H + 1), "48 points, but 8x7 (the given size) is 56 pixels"),
    ]
    for file, size, fragment in cases:
        with pytest.raises(ScanFormatError) as err:
            read_any_scan(file, size=size)
        _one_line_error(err, file, fragment)


# -- PLY ----------------------------------------------------------------------------------
@pytest.mark.parametrize("fmt", ["binary_little_endian", "binary_big_endian", "ascii"])
@pytest.mark.parametrize(
    "comments",
    [
        (f"comment width {W} height {H}",),
        (f"obj_info Photoneo PLY PointCloud (Width = {W}; Height = {H}; Ordered)",),
        ("comment Created by a scanner", f"comment Width: {W}", f"comment Height: {H}"),
    ],
    ids=["comment", "obj_info", "two-lines"],
)
def test_ply_round_trip_size_from_header(tmp_path, reference, fmt, comments):
    xyz, gray, ref = reference
    path = write_ply(tmp_path / "cloud.ply", xyz, {"intensity": gray}, fmt=fmt, comments=comments)
    scan = read_any_scan(path)
    assert_same_scan(scan, ref)
    assert scan.dropped.non_finite == 0  # PhoXi writes 0, not NaN


@pytest.mark.parametrize("fmt", ["binary_little_endian", "ascii"])
def test_phoxi_layout_with_frame_params(tmp_path, reference, fmt):
    """PhoXi Control's own layout: normals, RGB, Texture32, Depth32 per vertex, the size in
    the element phoxi_frame_params after the vertices."""
    xyz, gray, ref = reference
    props = {
        "nx": np.zeros((H, W), np.float32),
        "ny": np.zeros((H, W), np.float32),
        "nz": np.ones((H, W), np.float32),
        "red": gray, "green": gray, "blue": gray,
        "Texture32": gray.astype(np.float32) * 4.0,
        "Depth32": np.nan_to_num(xyz[..., 2]),
    }  # fmt: skip
    path = write_ply(tmp_path / "phoxi.ply", xyz, props, fmt=fmt, phoxi_size=(W, H))
    assert_same_scan(read_any_scan(path), ref)  # gray from red/green/blue
    with pytest.raises(ScanFormatError) as err:
        read_any_scan(path, size=(H, W))
    _one_line_error(err, path, "(phoxi_frame_params) but the given size is 6x8")


@pytest.mark.parametrize(
    ("props", "want"),
    [
        ({"intensity": "float"}, "gray"),
        ({"intensity": "uint16"}, "gray16"),
        ({"red": "rgb", "green": "rgb", "blue": "rgb"}, "colors"),
        ({"Texture32": "texture"}, "texture"),
    ],
)
def test_ply_intensity_sources(tmp_path, reference, props, want):
    xyz, gray, _ = reference
    rgb = np.random.default_rng(1).integers(0, 256, (H, W, 3), dtype=np.uint8)
    tex = gray.astype(np.float32) * 3.7
    values = {
        "float": gray.astype(np.float32) / 255,
        "uint16": gray.astype(np.uint16) * 257,
        "texture": tex,
    }
    columns = {}
    for i, (name, kind) in enumerate(props.items()):
        columns[name] = rgb[..., i] if kind == "rgb" else values[kind]
    path = write_ply(tmp_path / "c.ply", xyz, columns, comments=(f"comment width {W} height {H}",))
    scan = read_any_scan(path)
    if want == "colors":  # as the dataset's colors.png
        ref = read_scan(write_scan(tmp_path / "syn", 0, xyz, rgb, synthetic=True))
        np.testing.assert_array_equal(scan.intensity, ref.intensity)
    elif want == "texture":  # no fixed range: divided by its largest value
        np.testing.assert_allclose(scan.intensity, tex / tex.max(), rtol=1e-6)
    elif want == "gray16":
        np.testing.assert_allclose(scan.intensity, gray / 255.0, rtol=1e-6)
    else:
        np.testing.assert_array_equal(scan.intensity, gray.astype(np.float32) / 255)


def test_ply_written_by_open3d_needs_its_size(tmp_path):
    o3d = import_open3d()
    xyz, _ = raw_scan()
    rgb = np.random.default_rng(2).integers(0, 256, (H, W, 3), dtype=np.uint8)
    cloud = o3d.t.geometry.PointCloud()
    cloud.point.positions = o3d.core.Tensor(np.nan_to_num(xyz.reshape(-1, 3)))
    cloud.point.colors = o3d.core.Tensor(rgb.reshape(-1, 3))
    path = tmp_path / "o3d.ply"
    assert o3d.t.io.write_point_cloud(str(path), cloud, write_ascii=False)
    ref = read_scan(write_scan(tmp_path / "syn", 0, np.nan_to_num(xyz), rgb, synthetic=True))
    with pytest.raises(MissingSizeError) as err:
        read_any_scan(path)
    _one_line_error(err, path, "width W height H")
    assert_same_scan(read_any_scan(path, size=(W, H)), ref)
    data = path.read_bytes().replace(
        b"end_header\n", f"comment width {W} height {H}\nend_header\n".encode()
    )
    path.write_bytes(data)
    assert_same_scan(read_any_scan(path), ref)


# -- recognised by content ----------------------------------------------------------------
def test_other_names_are_read_by_content(tmp_path, reference):
    xyz, gray, ref = reference
    g = {"intensity": gray}
    ply = write_ply(tmp_path / "a.ply", xyz, g, comments=(f"comment width {W} height {H}",))
    pcd = write_pcd(tmp_path / "b.pcd", xyz, g)
    npy = tmp_path / "c.npy"
    np.save(npy, np.dstack([xyz, gray / np.float32(255)]))
    for src, kind in [(ply, "ply"), (pcd, "pcd"), (npy, "npy"), (ref.positions_path, "exr")]:
        renamed = tmp_path / f"{kind}_scan.bin"
        shutil.copy(src, renamed)
        assert scan_kind(renamed.read_bytes()) == kind
        assert_same_scan(read_any_scan(renamed), ref, intensity=kind != "exr")
        assert_same_scan(decode_any_scan(renamed.read_bytes(), "up"), ref, intensity=kind != "exr")


# -- bad input ------------------------------------------------------------------------------
def _ply_bytes(tmp_path, **kw) -> bytes:
    xyz, gray = raw_scan()
    return write_ply(tmp_path / "tmp.ply", xyz, {"intensity": gray}, **kw).read_bytes()


def _pcd_bytes(tmp_path, **kw) -> bytes:
    xyz, gray = raw_scan()
    return write_pcd(tmp_path / "tmp.pcd", xyz, {"intensity": gray}, **kw).read_bytes()


_SIZE = (f"comment width {W} height {H}",)
BAD = [
    # (id, file name, bytes builder, fragment of the message)
    ("ply-no-size", "a.ply", lambda t: _ply_bytes(t), "unorganised point cloud of 48 points"),
    ("ply-count-mismatch", "a.ply", lambda t: _ply_bytes(t, comments=("comment width 7 height 6",)),
     "48 points, but 7x6 (header comment) is 42 pixels"),
    ("ply-frame-mismatch", "a.ply", lambda t: _ply_bytes(t, phoxi_size=(9, 9)),
     "48 points, but 9x9 (phoxi_frame_params)"),
    ("ply-truncated-binary", "a.ply", lambda t: _ply_bytes(t, comments=_SIZE)[:-30],
     "truncated PLY"),
    ("ply-truncated-ascii", "a.ply", lambda t: b"\n".join(_ply_bytes(
        t, comments=_SIZE, fmt="ascii").split(b"\n")[:-5]), "truncated PLY"),
    ("ply-frame-params-cut", "a.ply", lambda t: _ply_bytes(t, phoxi_size=(W, H))[:-3],
     "inside element 'phoxi_frame_params'"),
    ("ply-no-xyz", "a.ply", lambda t: b"ply\nformat ascii 1.0\nelement vertex 1\n"
     b"property float a\nend_header\n1\n", "no element vertex with properties x, y, z"),
    ("ply-bad-number", "a.ply", lambda t: b"ply\nformat ascii 1.0\ncomment width 2 height 1\n"
     b"element vertex 2\nproperty float x\nproperty float y\nproperty float z\nend_header\n"
     b"1 2 3\n1 abc 3\n", "unreadable PLY ASCII data"),
    ("ply-vertex-list", "a.ply", lambda t: b"ply\nformat ascii 1.0\nelement vertex 1\n"
     b"property float x\nproperty float y\nproperty float z\nproperty list uchar int i\n"
     b"end_header\n1 2 3 1 0\n", "list properties"),
    ("ply-no-format", "a.ply", lambda t: b"ply\nelement vertex 0\nend_header\n", "no 'format"),
    ("ply-no-end", "a.ply", lambda t: b"ply\nformat ascii 1.0\nelement vertex 3\n",
     "no 'end_header' line"),
    ("ply-garbage", "a.ply", lambda t: b"\x00\x01garbage", "not a PLY file"),
    ("pcd-no-size", "a.pcd", lambda t: _pcd_bytes(t, size=(48, 1)), "HEIGHT > 1"),
    ("pcd-points-mismatch", "a.pcd", lambda t: _pcd_bytes(t).replace(b"POINTS 48", b"POINTS 40"),
     "POINTS 40 does not match WIDTH x HEIGHT = 8x6 = 48"),
    ("pcd-truncated-binary", "a.pcd", lambda t: _pcd_bytes(t)[:-7],
     "declares 48 points, the data holds 47"),
    ("pcd-truncated-ascii", "a.pcd", lambda t: b"\n".join(_pcd_bytes(
        t, encoding="ascii").split(b"\n")[:-4]), "the ASCII data has 45 rows"),
    ("pcd-ragged-ascii", "a.pcd", lambda t: _pcd_bytes(t, encoding="ascii") + b"1 2\n",
     "unreadable PCD ASCII data"),
    ("pcd-no-xyz", "a.pcd", lambda t: _pcd_bytes(t).replace(b"FIELDS x y z", b"FIELDS a b c"),
     "no x, y, z fields"),
    ("pcd-bad-type", "a.pcd", lambda t: _pcd_bytes(t).replace(b"TYPE F F F U", b"TYPE F F F Q"),
     "unsupported TYPE Q"),
    ("pcd-no-data-line", "a.pcd", lambda t: _pcd_bytes(t).split(b"DATA")[0], "no 'DATA' line"),
    ("pcd-garbage", "a.pcd", lambda t: b"garbage\n" * 4, "not a PCD file"),
    ("npy-2-channels", "a.npy", lambda t: _npy(np.ones((4, 5, 2), np.float32)), "(H, W, 3)"),
    ("npy-int", "a.npy", lambda t: _npy(np.ones((4, 5, 3), np.int32)), "dtype int32"),
    ("npy-truncated", "a.npy", lambda t: _npy(np.ones((40, 50, 3), np.float32))[:300],
     "truncated"),
    ("npz-two-arrays", "a.npz", lambda t: _npz(a=np.zeros(3), b=np.zeros(3)), "found ['a', 'b']"),
    ("unknown-content", "a.bin", lambda t: b"hello, no scan", "not a scan file"),
    ("empty-ply", "a.ply", lambda t: b"", "not a PLY file"),
]  # fmt: skip


def _npy(arr: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr)
    return buf.getvalue()


def _npz(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


@pytest.mark.parametrize(
    ("name", "build", "fragment"), [c[1:] for c in BAD], ids=[c[0] for c in BAD]
)
def test_bad_files_give_one_line_naming_the_file(tmp_path, name, build, fragment):
    path = tmp_path / name
    path.write_bytes(build(tmp_path))
    with pytest.raises(ScanFormatError) as err:
        read_any_scan(path)
    _one_line_error(err, path, fragment)
    with pytest.raises(ScanFormatError) as err:  # the same bytes uploaded
        decode_any_scan(path.read_bytes(), "upload")
    assert str(err.value).startswith("upload: ") and "\n" not in str(err.value)


def test_missing_file_and_bad_size_argument(tmp_path):
    for name in ("gone.ply", "gone.exr", "gone.npz"):
        with pytest.raises(ScanFormatError) as err:
            read_any_scan(tmp_path / name)
        _one_line_error(err, tmp_path / name, "not found")
    ply = write_ply(tmp_path / "a.ply", raw_scan()[0])
    for size in ((0, 6), (8,), "8x6", (8.0, 6)):
        with pytest.raises(ValueError, match="size"):
            read_any_scan(ply, size=size)


def test_header_size_is_checked_before_the_points_are_read(tmp_path):
    """A header claiming 100000 x 100000 points over a few bytes reaches ``check_size``
    first: nothing is allocated for it."""
    seen = []

    class TooLarge(Exception):
        pass

    def check(width: int, height: int) -> None:
        seen.append((width, height))
        raise TooLarge

    pcd = _pcd_bytes(tmp_path).replace(b"WIDTH 8\nHEIGHT 6", b"WIDTH 100000\nHEIGHT 100000")
    pcd = pcd.replace(b"POINTS 48", b"POINTS 10000000000")
    ply = _ply_bytes(tmp_path, comments=("comment width 100000 height 100000",))
    ply = ply.replace(b"element vertex 48", b"element vertex 10000000000")
    for data in (pcd, ply, _npy_header((100000, 100000, 3))):
        seen.clear()
        with pytest.raises(TooLarge):
            decode_any_scan(data, "up", check_size=check)
        assert seen == [(100000, 100000)]


def _npy_header(shape: tuple[int, ...]) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "<f4", "fortran_order": False, "shape": shape}
    )
    return buf.getvalue() + b"\0" * 16


# -- many files -----------------------------------------------------------------------------
def test_collect_scan_paths_of_folders_and_files(tmp_path):
    xyz, gray = raw_scan()
    scene = tmp_path / "data" / "scene"
    for i in (10, 2, 0):
        write_scan(scene, i, xyz, gray, transform(i))
    (scene / "scan_000_normals.exr").write_bytes(b"")
    write_scan(scene, 5, xyz, gray)  # positions only: no annotation
    write_scan(scene, 3, xyz, gray, transform(3), suffix="_bad")  # a failed annotation only
    (scene / "prediction_scan_000.txt").write_text("x")
    (scene / "notes.txt").write_text("x")
    sdk = tmp_path / "data" / "sdk"
    sdk.mkdir()
    for name in ("cam_2.exr", "cam_10.ply", "cam_1.pcd", "arr.npy", "arr.npz", "cam_2_normals.exr"):
        (sdk / name).write_bytes(b"")
    (sdk / ".hidden.ply").write_bytes(b"")
    (sdk / ".cache").mkdir()
    (sdk / ".cache" / "x.ply").write_bytes(b"")
    found = collect_scan_paths([tmp_path / "data"])
    rel = [str(p.relative_to(tmp_path / "data")) for p in found]
    assert rel == [
        "scene/scan_000.txt",
        "scene/scan_002.txt",
        "scene/scan_003_positions.exr",  # only scan_003_bad.txt: the EXR stands for it
        "scene/scan_005_positions.exr",
        "scene/scan_010.txt",
        "sdk/arr.npy",
        "sdk/arr.npz",
        "sdk/cam_1.pcd",
        "sdk/cam_2.exr",
        "sdk/cam_10.ply",
    ]
    # files as given, each scan once: the EXR and annotation of one scan, a file also in a
    # folder given after it
    given = [
        scene / "scan_002_positions.exr",
        sdk / "cam_1.pcd",
        scene / "scan_002.txt",
        scene / "notes.txt",
        sdk,
    ]
    assert collect_scan_paths(given) == [
        scene / "scan_002.txt",
        sdk / "cam_1.pcd",
        scene / "notes.txt",  # a file given is kept: reading it says what is wrong
        sdk / "arr.npy",
        sdk / "arr.npz",
        sdk / "cam_2.exr",
        sdk / "cam_10.ply",
    ]
    with pytest.raises(ScanFormatError) as err:
        collect_scan_paths([tmp_path / "nothing"])
    _one_line_error(err, tmp_path / "nothing", "no such file or folder")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ScanFormatError) as err:
        collect_scan_paths([tmp_path / "empty"])
    _one_line_error(err, tmp_path / "empty", "no scan files in this folder")


def test_parse_size_and_intensity_scaling():
    assert parse_size("2064x1544") == (2064, 1544)
    assert parse_size(" 8 X 6 ") == (8, 6)
    for bad in ("8", "0x6", "8x", "axb", "-8x6"):
        with pytest.raises(ValueError, match="WIDTHxHEIGHT"):
            parse_size(bad)
    np.testing.assert_array_equal(intensity_to_unit(np.array([0, 255], np.uint8)), [0.0, 1.0])
    np.testing.assert_array_equal(intensity_to_unit(np.array([0, 65535], np.uint16)), [0, 1])
    np.testing.assert_array_equal(intensity_to_unit(np.array([0.25, 0.5])), [0.25, 0.5])
    np.testing.assert_array_equal(
        intensity_to_unit(np.array([np.nan, -3.0, 100.0, 400.0])), [0, 0, 0.25, 1.0]
    )
