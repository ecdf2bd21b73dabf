"""``POST /predict``: a scan in (multipart), the bin's pose out.

The order of work, chosen so that an overloaded or unready server refuses cheaply:

1. 503 when the model is not ready, or when every inference slot is busy and the queue
   is full (``Retry-After``), **before** the body is read;
2. the multipart body streams in on the event loop (Starlette spools files beyond 1 MiB
   to temporary files; :mod:`service.limits` stops it at the upload limit with 413), so
   a slow upload never holds a slot or stalls other clients;
3. in a slot of the :class:`~service.inference.InferenceRunner` (a worker thread):
   the bytes are decoded (:mod:`service.decode`, binpose's decoders) and the one
   :class:`binpose.predictor.Predictor` estimates the pose; the rerun logger, when on,
   gets the scan and pose without waiting.
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING, Annotated, Any

from fastapi import APIRouter, Depends, Query, Request
from starlette.datastructures import FormData, UploadFile

from binpose.bins.catalogue import AUTO, BinCatalogue
from binpose.errors import BinposeError, ScanFormatError
from binpose.jsontypes import JsonDict
from binpose.pose import RefineMode
from binpose.scans import parse_size
from binpose.scans.roi import parse_roi
from service.decode import SCAN_FIELDS, Upload, check_fields, uploads_to_scan
from service.errors import ServiceError
from service.inference import QueueFull
from service.metrics import METRICS
from service.schemas import ErrorResponse, PredictResponse, finite_json
from service.state import ServiceState, get_state, ready_predictor

if TYPE_CHECKING:
    from binpose.bins.catalogue import CatalogueBin
    from binpose.frames import OutputFrame
    from binpose.pose import Pose
    from binpose.predictor import BinChoice, Predictor
    from binpose.scans.roi import Roi
    from binpose.scans.types import Scan

router = APIRouter(tags=["predict"])

FORM_LIMITS = {"max_files": 3, "max_fields": 3, "max_part_size": 64 * 1024}
"""Starlette's multipart limits: the three fields at most (files have the body limit)."""

_FILE_FIELD = {"type": "string", "format": "binary"}
REQUEST_BODY: JsonDict = {
    "required": True,
    "description": (
        "Either `positions` (the scanner's positions EXR, told by its content: 3 float32 "
        "channels in mm, camera frame, (0, 0, 0) = no measurement, X in B, Y in G, Z in R as "
        "the dataset's (OpenCV's order), or named X, Y, Z like other SDKs write them) "
        "with an `intensity` (the intensity PNG, 8- or 16-bit gray, same size; required by "
        "models whose input includes "
        "intensity, xyzi/xyzin, as the pretrained model's does; a 422 names it when "
        "missing), or `scan`, one file told by its content: a NumPy `.npy` array "
        "(H, W, 3) XYZ in mm or (H, W, 4) XYZ + intensity in [0, 1], float32, or an `.npz` "
        "holding such an array (or `xyz` (H, W, 3) and `intensity` (H, W)); or an organised "
        "point cloud, camera frame, mm: a PCL `.pcd` (ASCII, binary or binary_compressed; "
        "WIDTH x HEIGHT with HEIGHT > 1, NaN = no measurement; fields x, y, z and optionally "
        "intensity or rgb) or a PhoXi-style `.ply` (one vertex per pixel, row-major, "
        "(0, 0, 0) = no measurement; the size in a header comment `width W height H` or in "
        "PhoXi's phoxi_frame_params element; intensity, red/green/blue or Texture32). A point "
        "cloud that does not carry its size is a 422."
    ),
    "content": {
        "multipart/form-data": {
            "schema": {
                "type": "object",
                "properties": {
                    "positions": {**_FILE_FIELD, "description": "scan_NNN_positions.exr"},
                    "intensity": {**_FILE_FIELD, "description": "scan_NNN_intensitymap.png"},
                    "scan": {
                        **_FILE_FIELD,
                        "description": ".npy / .npz (H, W, 3|4) float32, or organised .pcd / .ply",
                    },
                },
                "additionalProperties": False,
            },
            "encoding": {
                "positions": {"contentType": "image/x-exr, application/octet-stream"},
                "intensity": {"contentType": "image/png, application/octet-stream"},
                "scan": {"contentType": "application/octet-stream"},
            },
        }
    },
}

_RETRY_AFTER = {"Retry-After": {"schema": {"type": "string"}, "description": "seconds"}}
RESPONSES: dict[int | str, dict[str, Any]] = {
    400: {"model": ErrorResponse, "description": "malformed multipart body"},
    413: {"model": ErrorResponse, "description": "request body beyond the upload limit"},
    415: {"model": ErrorResponse, "description": "a file that is not of its field's type"},
    422: {
        "model": ErrorResponse,
        "description": "no scan, an unusable file (truncated, wrong channels or shape, "
        "intensity of another size), too few valid points (after dropping non-finite points, "
        "points at z <= 0 and outside the working range: the message counts them), or a bad "
        "query parameter",
    },
    503: {
        "model": ErrorResponse,
        "description": "the model is not ready, or the server is busy (queue full)",
        "headers": _RETRY_AFTER,
    },
    500: {"model": ErrorResponse, "description": "a bug (logged)"},
}

SizeQuery = Annotated[
    str | None,
    Query(
        pattern=r"^[1-9][0-9]*x[1-9][0-9]*$",
        description="WxH of an unorganised PCD/PLY sent as 'scan' (one point per pixel, "
        "row-major) when the file does not say it",
    ),
]

RefineQuery = Annotated[
    RefineMode | None,
    Query(description="refinement: icp (point-to-plane ICP) or none; default: the server's"),
]


def _collect(form: FormData) -> list[tuple[str, UploadFile]]:
    """The uploaded files by field, checked: known fields, files only, one per field."""
    seen: dict[str, UploadFile] = {}
    for key, value in form.multi_items():
        if key not in SCAN_FIELDS:
            raise ServiceError(
                422,
                f"unknown form field {key!r}; POST /predict takes {', '.join(SCAN_FIELDS)}",
                key,
            )
        if not isinstance(value, UploadFile):
            raise ServiceError(
                422, f"{key}: must be a file upload (multipart file part), got a text value", key
            )
        if key in seen:
            raise ServiceError(422, f"{key}: send one file, got several", key)
        seen[key] = value
    check_fields(set(seen))
    return list(seen.items())


BinQuery = Annotated[
    str | None,
    Query(
        max_length=64,
        description="the catalogue bin to align and verify (GET /bins), or auto (try every "
        "catalogue bin, keep the best-verified); default: the server's (--bin), else the "
        "grey box",
    ),
]

RoiQuery = Annotated[
    str | None,
    Query(
        max_length=200,
        description="region of interest: x0,y0,x1,y1 (an image rectangle, pixels) or "
        "x0,y0,z0,x1,y1,z1 (a box in the output frame); points outside it are ignored",
    ),
]


def _bin_entries(name: str | None) -> list[CatalogueBin] | None:
    """The catalogue bins ``?bin=`` names (names and auto only: no paths); reads only the
    index, so an unknown name is refused before the body is read. Their meshes load in
    the worker (:func:`_bin_models`)."""

    if name is None:
        return None
    key = name.strip().lower()
    catalogue = BinCatalogue()
    return catalogue.bins() if key == AUTO else [catalogue.get(key)]


def _bin_models(entries: list[CatalogueBin] | None, auto: bool) -> BinChoice:
    """The BinModel (or, for auto, the list) of :func:`_bin_entries`' bins."""
    if entries is None:
        return None
    models = [e.model() for e in entries]
    return models if auto else models[0]


def _run_job(
    state: ServiceState,
    predictor: Predictor,
    files: list[tuple[str, UploadFile]],
    mode: RefineMode,
    size: tuple[int, int] | None = None,
    bins: tuple[list[CatalogueBin] | None, bool] = (None, False),
    roi: Roi | None = None,
) -> tuple[Scan, Pose, float]:
    """In a worker thread: read the spooled uploads, decode, predict, hand to the logger."""
    t0 = time.perf_counter()
    uploads = {}
    for field, f in files:
        f.file.seek(0)
        uploads[field] = Upload(field, f.filename, f.file.read())
    scan = uploads_to_scan(
        uploads, state.settings.max_image_pixels, state.settings.z_range_mm, size
    )
    del uploads
    decode_ms = (time.perf_counter() - t0) * 1e3
    source = "scan" if any(field == "scan" for field, _ in files) else "positions"
    try:
        bin_model = _bin_models(*bins)
    except BinposeError as exc:  # a catalogue mesh that cannot be read
        raise ServiceError(422, f"bin: {exc}", "bin") from None
    if bin_model is None and predictor.default_bin is None:
        bin_model = predictor.fallback_bin()  # chosen here: an upload has no bin.stl beside it
    try:
        pose = predictor.predict(scan, refine=mode, bin_model=bin_model, roi=roi)
    except ScanFormatError as exc:  # too few valid points, no intensity for an xyzi model
        raise ServiceError(422, f"{source}: {exc.message}", source) from None
    except BinposeError as exc:
        raise ServiceError(422, f"{source}: {exc}", source) from None
    if state.logger is not None:
        name = next((f.filename for field, f in files if field == source), None)
        state.logger.log(scan, pose, name=name or source)
    return scan, pose, decode_ms


def _response(
    predictor: Predictor,
    scan: Scan,
    pose: Pose,
    mode: RefineMode,
    times: dict[str, float],
    frame: OutputFrame | None = None,
) -> JsonDict:
    """The :class:`~service.schemas.PredictResponse` fields of one final pose: the pose's
    own (:meth:`binpose.pose.Pose.to_dict`, as ``binpose predict --json`` writes them) and
    what the service adds (the model, the input size, the service's timings)."""
    predictor = predictor.answering(scan)  # the positions-only companion for XYZ-only scans
    ckpt = predictor.checkpoint
    d = finite_json(pose.to_dict(frame))
    for key in ("path", "config"):  # the upload has no path; the config is in "model"
        d.pop(key)
    tm = pose.timing_ms
    d.setdefault("output", None)
    d["confidence"] = math.nan if pose.confidence is None else float(pose.confidence)
    d["verified"], d["refined"] = bool(pose.verified), bool(pose.refined)
    d["calibration"] = d["calibration"] or {}
    if d["dropped_pixels"] is None and scan.dropped is not None:
        d["dropped_pixels"] = scan.dropped.to_dict()
    if d["valid_pixel_fraction"] is None:
        d["valid_pixel_fraction"] = float(scan.valid_fraction)
    d.update(
        representation=predictor.representation.name,
        refine=mode,
        input_size={"width": scan.width, "height": scan.height},
        model={
            "fingerprint": ckpt.fingerprint,
            "config": predictor.config.name,
            "metrics": finite_json(ckpt.metrics),
        },
        timing_ms={
            "receive": times["receive"],
            "queue": times["queue"],
            "decode": times["decode"],
            "preprocess": float(tm["preprocess"]),
            "inference": float(tm["inference"]),
            "refine": float(tm["refine"]),
            "verify": float(tm["verify"]) if "verify" in tm else None,
            "total": times["total"],
        },
    )
    return d


@router.post(
    "/predict",
    response_model=PredictResponse,
    summary="Estimate the bin's pose in one scan",
    responses=RESPONSES,
    openapi_extra={"requestBody": REQUEST_BODY},
)
async def predict(
    request: Request,
    state: Annotated[ServiceState, Depends(get_state)],
    refine: RefineQuery = None,
    size: SizeQuery = None,
    bin: BinQuery = None,
    roi: RoiQuery = None,
) -> JsonDict:
    """Upload a scan, get the bin's 6D pose in the camera frame (mm)."""

    predictor = ready_predictor(state)
    try:
        wh = None if size is None else parse_size(size)
    except ValueError as exc:
        raise ServiceError(422, f"size: {exc}", "size") from None
    bin_name = bin if bin is not None else state.settings.bin
    try:
        bins = (_bin_entries(bin_name), (bin_name or "").strip().lower() == "auto")
    except BinposeError as exc:
        raise ServiceError(422, f"bin: {exc}", "bin") from None
    try:
        region = None if roi is None else parse_roi(roi, state.output_frame)
    except BinposeError as exc:
        raise ServiceError(422, f"roi: {exc}".replace("--roi ", ""), "roi") from None
    runner = state.runner
    assert runner is not None  # ready_predictor checked it
    try:
        runner.check_admission()  # before reading the body: refuse an overload cheaply
    except QueueFull as exc:
        raise ServiceError(503, str(exc), headers={"Retry-After": str(exc.retry_after_s)}) from None
    mode = refine or state.settings.refine
    t_receive = time.perf_counter()
    async with request.form(**FORM_LIMITS) as form:
        t0 = time.perf_counter()
        files = _collect(form)
        try:
            (scan, pose, decode_ms), queue_ms = await runner.run(
                lambda: _run_job(state, predictor, files, mode, wh, bins, region)
            )
        except QueueFull as exc:
            raise ServiceError(
                503, str(exc), headers={"Retry-After": str(exc.retry_after_s)}
            ) from None
    tm = pose.timing_ms
    stages = {"decode": decode_ms, "preprocess": tm["preprocess"], "inference": tm["inference"]}
    if mode == "icp" and "verify" in tm:  # refine holds the verification: the two apart
        stages |= {"icp": tm["refine"] - tm["verify"], "verify": tm["verify"]}
    METRICS.observe_pose(bool(pose.verified), pose.confidence, stages)
    request.scope.setdefault("state", {}).setdefault("log", {}).update(
        {
            "verified": bool(pose.verified),
            "confidence": None if pose.confidence is None else round(float(pose.confidence), 4),
            "bin": (pose.bin or {}).get("name"),
            "refine": mode,
            "timing_ms": {k: round(float(v), 2) for k, v in pose.timing_ms.items()},
        }
    )
    times = {
        "receive": (t0 - t_receive) * 1e3,
        "queue": queue_ms,
        "decode": decode_ms,
        "total": (time.perf_counter() - t0) * 1e3,
    }
    return _response(predictor, scan, pose, mode, times, state.output_frame)
