"""Every bad input gets its own clear 4xx naming the field and the problem, never a 500.

The bad files are real files made by hand: written by OpenCV / numpy, cut short,
mislabelled, resized. The TestClient re-raises any server exception, so a 500 fails here.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from conftest import wait_client_ready
from fastapi.testclient import TestClient
from svc_helpers import bin_pose, multipart, render_scan, scan_upload

from service.app import create_app
from service.settings import Settings


def _exr(arr: np.ndarray) -> bytes:
    from binpose._deps import import_cv2

    cv2 = import_cv2()
    ok, buf = cv2.imencode(".exr", arr, [cv2.IMWRITE_EXR_TYPE, cv2.IMWRITE_EXR_TYPE_FLOAT])
    assert ok
    return buf.tobytes()


def _png(arr: np.ndarray, ext: str = ".png") -> bytes:
    from binpose._deps import import_cv2

    ok, buf = import_cv2().imencode(ext, arr)
    assert ok
    return buf.tobytes()


def _npy(arr: np.ndarray, allow_pickle: bool = False) -> bytes:
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=allow_pickle)
    return buf.getvalue()


def _scan_arrays():
    return render_scan(bin_pose(60))


def _lying_npy_header() -> bytes:
    """A valid .npy header claiming a (100000, 100000, 3) float32 array, and 16 bytes."""
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": "<f4", "fortran_order": False, "shape": (100000, 100000, 3)}
    )
    return buf.getvalue() + b"\0" * 16


def _npz(**arrays: np.ndarray) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def _few_valid(n: int) -> bytes:
    xyz, _ = _scan_arrays()
    flat = xyz.reshape(-1, 3)
    flat[n:] = 0.0
    return _exr(flat.reshape(xyz.shape))


Files = dict[str, tuple[str | None, bytes] | tuple[str, bytes]]
CASES: list[tuple[str, Callable[[dict], Files], int, str | None, str]] = [
    # (id, files builder(scan files), status, field, text in the detail)
    ("intensity-only", lambda s: {"intensity": s["intensity"]}, 422, "positions", "no scan"),
    ("positions-not-exr", lambda s: {"positions": ("p.exr", b"hello world, no EXR")}, 415,
     "positions", "expected an OpenEXR"),
    ("positions-is-png", lambda s: {"positions": s["intensity"]}, 415, "positions", "a PNG image"),
    ("positions-empty", lambda s: {"positions": ("p.exr", b"")}, 422, "positions", "empty"),
    ("positions-truncated", lambda s: {"positions": ("p.exr", s["positions"][1][:300])}, 422,
     "positions", "unreadable"),
    ("positions-1-channel", lambda s: {"positions": ("p.exr", _exr(_scan_arrays()[0][..., 2]))},
     422, "positions", "3 channels"),
    ("positions-4-channels", lambda s: {"positions": ("p.exr", _exr(
        np.dstack([_scan_arrays()[0], np.ones((24, 32), np.float32)])))}, 422, "positions",
     "3 channels"),
    ("positions-all-invalid", lambda s: {"positions": ("p.exr", _few_valid(0)), "intensity":
                                         s["intensity"]}, 422, "positions", "valid points"),
    ("positions-too-few-valid", lambda s: {"positions": ("p.exr", _few_valid(60)), "intensity":
                                           s["intensity"]}, 422, "positions", "at least 100"),
    ("intensity-not-png", lambda s: {"positions": s["positions"], "intensity": ("i.png",
                                     b"GIF89a......")}, 415, "intensity", "a GIF image"),
    ("intensity-is-jpeg", lambda s: {"positions": s["positions"], "intensity": ("i.jpg", _png(
        np.full((24, 32), 128, np.uint8), ".jpg"))}, 415, "intensity", "JPEG"),
    ("intensity-truncated", lambda s: {"positions": s["positions"], "intensity": ("i.png",
                                       s["intensity"][1][:40])}, 422, "intensity", "unreadable"),
    ("intensity-size-mismatch", lambda s: {"positions": s["positions"], "intensity": ("i.png",
                                           _png(np.full((12, 16), 99, np.uint8)))}, 422,
     "intensity", "16x12 but the positions are 32x24"),
    ("intensity-missing-for-xyzi", lambda s: {"positions": s["positions"]}, 422, "positions",
     "intensity"),
    ("scan-and-positions", lambda s: {"positions": s["positions"], "scan": ("s.npy", _npy(
        np.dstack(_scan_arrays())))}, 422, "scan", "not both"),
    ("scan-not-array", lambda s: {"scan": ("s.npy", b"\x00\x01\x02 garbage")}, 415, "scan",
     "NumPy"),
    ("scan-png-as-scan", lambda s: {"scan": s["intensity"]}, 415, "scan", "a PNG image"),
    ("scan-2-channels", lambda s: {"scan": ("s.npy", _npy(_scan_arrays()[0][..., :2]))}, 422,
     "scan", "(H, W, 3)"),
    ("scan-2d", lambda s: {"scan": ("s.npy", _npy(_scan_arrays()[0][..., 2]))}, 422, "scan",
     "got (24, 32)"),
    ("scan-int-dtype", lambda s: {"scan": ("s.npy", _npy(_scan_arrays()[0].astype(np.int32)))},
     422, "scan", "dtype int32"),
    ("scan-pickled-object", lambda s: {"scan": ("s.npy", _npy(np.array([{"a": 1}], dtype=object),
                                                              allow_pickle=True))}, 422, "scan",
     "object"),
    ("scan-truncated", lambda s: {"scan": ("s.npy", _npy(np.dstack(_scan_arrays()))[:500])}, 422,
     "scan", "truncated"),
    ("scan-lying-header", lambda s: {"scan": ("s.npy", _lying_npy_header())}, 422, "scan",
     "more than the server's limit"),
    ("scan-intensity-out-of-range", lambda s: {"scan": ("s.npy", _npy(np.dstack(
        [_scan_arrays()[0], np.full((24, 32), 200.0, np.float32)])))}, 422, "scan", "[0, 1]"),
    ("scan-all-invalid", lambda s: {"scan": ("s.npy", _npy(np.zeros((24, 32, 4), np.float32)))},
     422, "scan", "valid points"),
    ("npz-two-unknown-arrays", lambda s: {"scan": ("s.npz", _npz(a=np.zeros(3), b=np.zeros(3)))},
     422, "scan", "found ['a', 'b']"),
    ("npz-corrupt", lambda s: {"scan": ("s.npz", b"PK\x03\x04" + b"\x00" * 60)}, 422, "scan",
     "unreadable .npz"),
    ("npz-intensity-size-mismatch", lambda s: {"scan": ("s.npz", _npz(
        xyz=_scan_arrays()[0], intensity=np.zeros((5, 5), np.float32)))}, 422, "scan",
     "intensity is 5x5"),
    # physically impossible points are dropped: nothing left is a 422 that counts them
    ("positions-scaled-1e30", lambda s: {"positions": ("p.exr", _exr(_scan_arrays()[0] * 1e30)),
                                         "intensity": s["intensity"]}, 422, "positions",
     "outside the working range"),
    ("positions-z-negated", lambda s: {"positions": ("p.exr", _exr(
        _scan_arrays()[0] * np.array([1, 1, -1], np.float32))), "intensity": s["intensity"]}, 422,
     "positions", "with z <= 0"),
    ("positions-all-nan", lambda s: {"positions": ("p.exr", _exr(np.full((24, 32, 3), np.nan,
                                     np.float32))), "intensity": s["intensity"]}, 422,
     "positions", "768 non-finite"),
    ("scan-inf-and-behind", lambda s: {"scan": ("s.npy", _npy(np.dstack([np.where(
        np.arange(32) % 2, np.inf, -1.0).astype(np.float32)[None, :, None].repeat(24, 0).repeat(
        3, 2), np.full((24, 32), 0.5, np.float32)])))}, 422, "scan", "384 non-finite"),
    ("unknown-field", lambda s: {**s, "extra": ("x.txt", b"hi")}, 422, "extra", "unknown form"),
    ("text-instead-of-file", lambda s: {"positions": (None, b"just text")}, 422, "positions",
     "must be a file"),
]  # fmt: skip


@pytest.fixture(scope="module", params=["open", "token"])
def client(request, checkpoint: Path):
    """The app without and with access control: every bad input is the same clean 4xx
    with the token on (the client sends it)."""
    token = "bad-input-token" if request.param == "token" else None
    settings = Settings(checkpoint=checkpoint, torch_threads=1, max_upload_bytes=1024 * 1024,
                        refine="none", api_token=token)  # fmt: skip
    headers = {"Authorization": f"Bearer {token}"} if token else {}
    with TestClient(create_app(settings), headers=headers) as c:
        wait_client_ready(c)
        yield c


@pytest.fixture(scope="module")
def upload(scans: list[Path]) -> dict:
    return scan_upload(scans[0])


@pytest.mark.parametrize(
    ("build", "status", "field", "text"), [c[1:] for c in CASES], ids=[c[0] for c in CASES]
)
def test_bad_upload(client, upload, build, status: int, field: str | None, text: str):
    body, content_type = multipart(build(upload))
    r = client.post("/predict", content=body, headers={"Content-Type": content_type})
    assert r.status_code == status, r.text
    answer = r.json()
    assert answer["field"] == field, answer
    assert text in answer["detail"], answer
    assert r.headers["content-type"] == "application/json"


def test_no_body_and_not_multipart(client):
    r = client.post("/predict")
    assert r.status_code == 422 and "no scan uploaded" in r.json()["detail"]
    r = client.post("/predict", json={"positions": "abc"})
    assert r.status_code == 422 and r.json()["field"] == "positions"


def test_duplicate_field(client, upload):
    body = (
        b'--B\r\nContent-Disposition: form-data; name="positions"; filename="a.exr"\r\n\r\n'
        + upload["positions"][1]
        + b'\r\n--B\r\nContent-Disposition: form-data; name="positions"; filename="b.exr"'
        b"\r\n\r\n" + upload["positions"][1] + b"\r\n--B--\r\n"
    )
    r = client.post(
        "/predict", content=body, headers={"Content-Type": "multipart/form-data; boundary=B"}
    )
    assert r.status_code == 422 and "send one file" in r.json()["detail"]


def test_malformed_multipart(client):
    r = client.post(
        "/predict",
        content=b"--X\r\nthis is no part header\r\n\r\n",
        headers={"Content-Type": "multipart/form-data; boundary=X"},
    )
    assert r.status_code == 400, r.text
    assert r.json()["detail"].startswith("malformed multipart body")


def test_bad_refine_query(client, upload):
    r = client.post("/predict", files=upload, params={"refine": "sometimes"})
    assert r.status_code == 422
    assert r.json()["field"] == "refine" and "'icp' or 'none'" in r.json()["detail"]


def test_too_large_with_content_length(client):
    """The client fixture's limit is 1 MiB: a 2 MiB body is refused before it is read."""
    body, content_type = multipart({"positions": ("p.exr", b"\0" * (2 * 1024 * 1024))})
    r = client.post("/predict", content=body, headers={"Content-Type": content_type})
    assert r.status_code == 413
    assert "1 MiB" in r.json()["detail"] and "BINPOSE_MAX_UPLOAD_BYTES" in r.json()["detail"]


def test_too_large_chunked_without_content_length(client):
    body, content_type = multipart({"positions": ("p.exr", b"\0" * (3 * 1024 * 1024))})

    def chunks():  # an iterator body: httpx sends it chunked, without Content-Length
        for i in range(0, len(body), 65536):
            yield body[i : i + 65536]

    r = client.post("/predict", content=chunks(), headers={"Content-Type": content_type})
    assert r.status_code == 413, r.text
    assert "upload limit" in r.json()["detail"]


def test_npz_member_claiming_too_many_pixels(client):
    """An .npz member whose header claims more pixels than allowed is refused from its
    header alone (nothing is inflated or allocated for it)."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        head = io.BytesIO()
        np.lib.format.write_array_header_1_0(
            head, {"descr": "<f4", "fortran_order": False, "shape": (4100, 4100, 3)}
        )
        z.writestr("scan.npy", head.getvalue() + b"\0" * 1000)
    r = client.post("/predict", files={"scan": ("s.npz", buf.getvalue())})
    assert r.status_code == 422, r.text
    assert "4100x4100 pixels, more than the server's limit" in r.json()["detail"]


def test_server_still_serves_after_bad_input(client, upload):
    client.post("/predict", files={"positions": ("p.exr", b"junk")})
    assert client.post("/predict", files=upload).status_code == 200


def test_pickle_is_never_loaded(client, tmp_path: Path):
    """An .npy holding a pickle that would write a file when unpickled is refused unread."""
    marker = tmp_path / "pwned"

    class Evil:
        def __reduce__(self):
            return (Path.write_text, (marker, "x"))

    arr = np.empty(1, dtype=object)
    arr[0] = Evil()
    buf = io.BytesIO()
    np.save(buf, arr, allow_pickle=True)
    assert b"write_text" in buf.getvalue()
    r = client.post("/predict", files={"scan": ("s.npy", buf.getvalue())})
    assert r.status_code == 422
    assert not marker.exists()
