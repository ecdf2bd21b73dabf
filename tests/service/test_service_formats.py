"""POST /predict takes every format of binpose's shared reader, with the EXR's pose.

One scan of the service fixtures is uploaded as its dataset EXR + PNG, then as the same
points in each other format (PCD ASCII/binary/binary_compressed, PLY binary/ASCII, an
X/Y/Z-channel EXR, .npy): every answer must be the EXR upload's pose. Bad point clouds get
their 4xx naming the field. The files are real, written by hand, by open3d and by OpenEXR.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import OpenEXR
import pytest
from svc_helpers import multipart, post_predict, same_pose, scan_upload

from binpose.scans import Scan, read_scan


def _points(scan: Scan, invalid: float) -> np.ndarray:
    """(N, 3) float32 points in row-major pixel order; ``invalid`` where no measurement."""
    pts = scan.xyz.reshape(-1, 3).copy()
    pts[~scan.valid.reshape(-1)] = invalid
    return pts


def pcd_bytes(scan: Scan, encoding: str = "binary", organised: bool = True) -> bytes:
    """A PCD as PCL writes it: x y z intensity (float), NaN for unmeasured points."""
    n = scan.height * scan.width
    width, height = (scan.width, scan.height) if organised else (n, 1)
    header = (
        "VERSION 0.7\nFIELDS x y z intensity\nSIZE 4 4 4 4\nTYPE F F F F\nCOUNT 1 1 1 1\n"
        f"WIDTH {width}\nHEIGHT {height}\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n}\n"
        f"DATA {encoding}\n"
    ).encode()
    table = np.column_stack([_points(scan, np.nan), scan.intensity.reshape(-1)])
    if encoding == "ascii":
        out = io.StringIO()
        np.savetxt(out, table, fmt="%.9g")
        return header + out.getvalue().encode()
    return header + table.astype("<f4").tobytes()


def pcd_open3d_bytes(scan: Scan, tmp_path: Path) -> bytes:
    """binary_compressed, written by open3d; WIDTH/HEIGHT set to the image's."""
    from binpose._deps import import_open3d

    o3d = import_open3d()
    cloud = o3d.t.geometry.PointCloud()
    cloud.point.positions = o3d.core.Tensor(_points(scan, np.nan))
    cloud.point.intensity = o3d.core.Tensor(scan.intensity.reshape(-1, 1))
    path = tmp_path / "o3d.pcd"
    assert o3d.t.io.write_point_cloud(str(path), cloud, write_ascii=False, compressed=True)
    n = scan.height * scan.width
    return path.read_bytes().replace(
        f"WIDTH {n}\nHEIGHT 1\n".encode(), f"WIDTH {scan.width}\nHEIGHT {scan.height}\n".encode()
    )


def ply_bytes(scan: Scan, fmt: str = "binary_little_endian", size_in: str = "comment") -> bytes:
    """A PLY as PhoXi writes it: x y z + red green blue (uchar gray), 0 for unmeasured; the
    size in a header comment, in PhoXi's phoxi_frame_params element, or nowhere."""
    gray = np.rint(scan.intensity.reshape(-1) * 255).astype(np.uint8)
    vertex = np.zeros(
        gray.size,
        [("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("red", "u1"), ("green", "u1"), ("blue", "u1")],
    )
    pts = _points(scan, 0.0)
    vertex["x"], vertex["y"], vertex["z"] = pts.T
    vertex["red"] = vertex["green"] = vertex["blue"] = gray
    lines = ["ply", f"format {fmt} 1.0"]
    if size_in == "comment":
        lines.append(f"comment width {scan.width} height {scan.height}")
    lines += [f"element vertex {gray.size}"]
    lines += [f"property {t} {c}" for c, t in [("x", "float"), ("y", "float"), ("z", "float"),
              ("red", "uchar"), ("green", "uchar"), ("blue", "uchar")]]  # fmt: skip
    frame = np.array([(scan.width, scan.height)], [("frame_width", "<u4"), ("frame_height", "<u4")])
    if size_in == "phoxi_frame_params":
        lines += ["element phoxi_frame_params 1", "property uint frame_width"]
        lines += ["property uint frame_height"]
    lines.append("end_header")
    head = ("\n".join(lines) + "\n").encode()
    if fmt == "ascii":
        body = io.StringIO()
        np.savetxt(body, np.column_stack([pts, gray, gray, gray]), fmt="%.9g")
        if size_in == "phoxi_frame_params":
            body.write(f"{scan.width} {scan.height}\n")
        return head + body.getvalue().encode()
    return head + vertex.tobytes() + (frame.tobytes() if size_in == "phoxi_frame_params" else b"")


def xyz_exr_bytes(scan: Scan, tmp_path: Path) -> bytes:
    """The positions with channels named X, Y, Z, written with OpenEXR."""
    channels = {c: np.ascontiguousarray(scan.xyz[..., i]) for i, c in enumerate("XYZ")}
    path = tmp_path / "xyz.exr"
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    OpenEXR.File(header, channels).write(str(path))
    return path.read_bytes()


def npy_bytes(scan: Scan) -> bytes:
    buf = io.BytesIO()
    np.save(buf, np.dstack([scan.xyz, scan.intensity]))
    return buf.getvalue()


@pytest.fixture(scope="module")
def scan0(scans: list[Path]) -> Scan:
    return read_scan(scans[0])


@pytest.fixture(scope="module")
def exr_answer(client, scans: list[Path]) -> dict:
    status, body = post_predict(client, scan_upload(scans[0]))
    assert status == 200, body
    return body


FORMATS = [
    ("npy", "scan", lambda s, t: npy_bytes(s)),
    ("pcd-binary", "scan", lambda s, t: pcd_bytes(s)),
    ("pcd-ascii", "scan", lambda s, t: pcd_bytes(s, "ascii")),
    ("pcd-binary-compressed-open3d", "scan", lambda s, t: pcd_open3d_bytes(s, t)),
    ("ply-binary-comment", "scan", lambda s, t: ply_bytes(s)),
    ("ply-binary-phoxi-frame", "scan", lambda s, t: ply_bytes(s, size_in="phoxi_frame_params")),
    ("ply-ascii-phoxi-frame", "scan", lambda s, t: ply_bytes(s, "ascii", "phoxi_frame_params")),
    ("exr-xyz-channels", "positions", lambda s, t: xyz_exr_bytes(s, t)),
]


@pytest.mark.parametrize(("field", "build"), [f[1:] for f in FORMATS], ids=[f[0] for f in FORMATS])
def test_each_format_gives_the_exr_pose(
    client, scans, scan0, exr_answer, tmp_path, field: str, build
):
    files = {field: ("upload.bin", build(scan0, tmp_path))}
    if field == "positions":
        files["intensity"] = scan_upload(scans[0])["intensity"]
    status, body = post_predict(client, files)
    assert status == 200, body
    assert same_pose(body, exr_answer)
    assert body["input_size"] == {"width": scan0.width, "height": scan0.height}
    assert body["valid_pixel_fraction"] == pytest.approx(exr_answer["valid_pixel_fraction"])


def _lying_pcd() -> bytes:
    return (
        b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\nWIDTH 100000\n"
        b"HEIGHT 100000\nPOINTS 10000000000\nDATA binary\n" + b"\0" * 64
    )


BAD = [
    # (id, files builder(scan), status, field, text in the detail)
    ("ply-without-size", lambda s: {"scan": ("c.ply", ply_bytes(s, size_in="none"))}, 422,
     "scan", "give ?size=WxH"),
    ("pcd-unorganised", lambda s: {"scan": ("c.pcd", pcd_bytes(s, organised=False))}, 422,
     "scan", "unorganised point cloud of 768 points"),
    ("ply-count-mismatch", lambda s: {"scan": ("c.ply", ply_bytes(s).replace(
        b"comment width 32 height 24", b"comment width 30 height 24"))}, 422, "scan",
     "768 points, but 30x24"),
    ("pcd-truncated", lambda s: {"scan": ("c.pcd", pcd_bytes(s)[:-100])}, 422, "scan",
     "truncated PCD"),
    ("pcd-lying-header", lambda s: {"scan": ("c.pcd", _lying_pcd())}, 422, "scan",
     "100000x100000 pixels, more than the server's limit"),
    ("ply-lying-header", lambda s: {"scan": ("c.ply", ply_bytes(s).replace(
        b"comment width 32 height 24", b"comment width 5000 height 5000").replace(
        b"element vertex 768", b"element vertex 25000000"))}, 422, "scan",
     "5000x5000 pixels, more than the server's limit"),
    ("pcd-not-a-pcd", lambda s: {"scan": ("c.pcd", b"# comment\nhello world\n")}, 415, "scan",
     "organised PCD/PLY point cloud"),
    ("exr-as-scan-truncated", lambda s: {"scan": ("x.exr", b"\x76\x2f\x31\x01" + b"\0" * 60)},
     422, "scan", "unreadable"),
]  # fmt: skip


@pytest.mark.parametrize(
    ("build", "status", "field", "text"), [c[1:] for c in BAD], ids=[c[0] for c in BAD]
)
def test_bad_point_clouds(client, scan0, build, status: int, field: str, text: str):
    body, content_type = multipart(build(scan0))
    r = client.post("/predict", content=body, headers={"Content-Type": content_type})
    assert r.status_code == status, r.text
    answer = r.json()
    assert answer["field"] == field, answer
    assert text in answer["detail"], answer
    assert "\n" not in answer["detail"]


def test_size_query_for_a_ply_without_its_size(client, scan0, exr_answer):
    files = {"scan": ("c.ply", ply_bytes(scan0, size_in="none"))}
    size = f"{scan0.width}x{scan0.height}"
    status, body = post_predict(client, files, params={"size": size})
    assert status == 200, body
    assert same_pose(body, exr_answer)
    status, body = post_predict(client, files, params={"size": "0x5"})
    assert status == 422 and body["field"] == "size", body


def test_truncated_xyz_exr_positions(client, scans, scan0, tmp_path):
    data = xyz_exr_bytes(scan0, tmp_path)
    files = {"positions": ("xyz.exr", data[: len(data) // 2])}
    files["intensity"] = scan_upload(scans[0])["intensity"]
    status, body = post_predict(client, files)
    assert status == 422 and body["field"] == "positions", body
    assert "unreadable positions EXR" in body["detail"]


def test_openapi_lists_the_formats(client):
    body = client.get("/openapi.json").json()
    description = body["paths"]["/predict"]["post"]["requestBody"]["description"]
    for word in (".npy", ".npz", ".pcd", ".ply", "X, Y, Z"):
        assert word in description, word
