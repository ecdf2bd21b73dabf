"""The service's response models (pydantic), documented in the OpenAPI schema.

Conventions (as everywhere in binpose): matrices act on column vectors and are given as
row-major nested lists; ``R_cam_bin`` maps bin-model coordinates to camera coordinates;
translations in **mm** in the camera frame; quaternions **(x, y, z, w)**.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field

from binpose.jsontypes import JsonDict
from binpose.pose import RefineMode

__all__ = [
    "BinInfo",
    "BinList",
    "DroppedPixels",
    "ErrorResponse",
    "FillInfo",
    "HealthResponse",
    "InputSize",
    "ModelInfo",
    "ModelSummary",
    "NetworkPose",
    "OutputPose",
    "PredictResponse",
    "ReadyResponse",
    "Timing",
    "Verification",
    "finite_json",
]

Row3 = Annotated[list[float], Field(min_length=3, max_length=3)]
Row4 = Annotated[list[float], Field(min_length=4, max_length=4)]
Matrix3 = Annotated[list[Row3], Field(min_length=3, max_length=3)]
Matrix4 = Annotated[list[Row4], Field(min_length=4, max_length=4)]
ModelStatus = Literal["loading", "ready", "failed"]


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid")


class ErrorResponse(_Model):
    """Every error answer (4xx, 503, 500) has this shape."""

    detail: str = Field(description="what was wrong, naming the field and the problem")
    field: str | None = Field(
        default=None, description="the form field or query parameter at fault, when there is one"
    )
    errors: list[JsonDict] | None = Field(
        default=None, description="request validation errors (FastAPI's list), when there are any"
    )


class HealthResponse(_Model):
    status: Literal["ok", "failed"] = Field(
        description="ok: the process serves; failed: the model could not be loaded"
    )
    model: ModelStatus = Field(description="state of the model")


class ReadyResponse(_Model):
    status: ModelStatus | Literal["draining"] = Field(
        description="ready: the model is loaded and warmed up; draining: the server is "
        "shutting down (it finishes the requests in flight)"
    )
    detail: str | None = Field(default=None, description="why it is not ready")
    fingerprint: str | None = Field(default=None, description="the loaded checkpoint's fingerprint")


class Timing(_Model):
    """Milliseconds spent on one request, measured by the service."""

    receive: float = Field(
        description="receiving and parsing the multipart body (after the headers; not in total)"
    )
    queue: float = Field(description="waiting for an inference slot")
    decode: float = Field(description="uploaded bytes -> scan (EXR/PNG/NPY decoding)")
    preprocess: float = Field(description="scan -> network input (resize, normalise)")
    inference: float = Field(description="network forward + rotation decoding")
    refine: float = Field(description="refinement (ICP of the hypotheses) and verification")
    verify: float | None = Field(
        default=None, description="the verification's part of refine (every pose checked)"
    )
    total: float = Field(description="from the body being received to the answer ready")


class InputSize(_Model):
    width: int = Field(description="uploaded scan width in pixels")
    height: int = Field(description="uploaded scan height in pixels")


class ModelSummary(_Model):
    fingerprint: str = Field(description="short sha256 of the checkpoint's weights")
    config: str = Field(description="rotation config name, e.g. gs6d-ere")
    metrics: JsonDict = Field(description="the checkpoint's training/validation metrics")


class NetworkPose(_Model):
    rotation_matrix: Matrix3 = Field(description="the network's R_cam_bin before refinement")
    translation_mm: Row3 = Field(description="the network's translation before refinement, mm")


class Verification(_Model):
    """The final pose rendered into the scan's pixel grid and compared per pixel."""

    score: float = Field(description="inlier_share - violation_share - missing_share, in [-1, 1]")
    model_pixels: int = Field(
        description="sampled pixels of the posed model that can give evidence (not hidden by "
        "the bin's contents, not unseeable)"
    )
    inlier_share: float = Field(description="share of them measured on the model's surface")
    violation_share: float = Field(
        description="share where the scanner saw through where the model says material is"
    )
    occluded_share: float = Field(
        description="share with clutter in front, outside the bin's footprint (neutral)"
    )
    missing_share: float = Field(
        description="share without a measurement where the scanner could have measured the "
        "model (evidence against the pose)"
    )
    inlier_rmse_mm: float = Field(description="RMS distance of the inliers along the ray, mm")
    symmetry_index: int = Field(description="the symmetric equivalent that scored best")
    stride: int = Field(description="pixel stride of the sampled rays")
    turn_margin: float | None = Field(
        description="score minus the score of the pose turned by 90 deg about the bin's z axis"
    )
    pinhole: bool = Field(
        description="the scan's pixel grid is explained by a pinhole at the camera's origin; "
        "when false the verification is unreliable and the pose is never verified"
    )
    slide_margins: list[float] | None = Field(
        default=None,
        description="score minus the best score of the pose slid 25 mm either way along the "
        "bin's x, y and z axes",
    )
    free: list[str] | None = Field(
        default=None,
        description="directions the scan does not pin down (x, y, z slides, yaw90)",
    )
    ambiguous: bool = Field(
        default=False, description="some direction is free: the pose is never verified"
    )
    contents_share: float = Field(
        default=0.0, description="share of the model's pixels hidden by the bin's contents"
    )
    unseeable_share: float = Field(
        default=0.0,
        description="share of the model's pixels the scanner could not have measured "
        "(grazing incidence, projector shadow, weak returns of a dark bin)",
    )
    visible_inlier_share: float = Field(
        default=0.0,
        description="share of inliers among the model's pixels not hidden by the contents",
    )


class DroppedPixels(_Model):
    """Pixels of the upload that cannot be measurements (they were made invalid)."""

    total: int = Field(description="all dropped pixels")
    non_finite: int = Field(description="a NaN or infinite coordinate")
    z_not_positive: int = Field(description="z <= 0: at or behind the camera")
    out_of_range: int = Field(description="z outside the scanner's working range")
    working_range_mm: Annotated[list[float], Field(min_length=2, max_length=2)] = Field(
        description="the working range applied on z, mm"
    )


class OutputPose(_Model):
    """The pose in the output frame the service was configured with (``--extrinsic``)."""

    frame: str = Field(description="the frame's name (from the extrinsic file)")
    units: Literal["mm", "m"] = Field(description="unit of the translation")
    T: Matrix4 = Field(description="4x4 bin -> output frame")
    rotation_matrix: Matrix3 = Field(description="R bin -> output frame")
    quaternion_xyzw: Row4 = Field(description="unit quaternion (x, y, z, w) of rotation_matrix")
    translation: Row3 = Field(description="bin origin in the output frame, in units")


class BinInfo(_Model):
    """The bin the pose aligns."""

    name: str = Field(
        description="its catalogue name (GET /bins), or default (the grey box's dimensions)"
    )
    source: str = Field(description="built-in, catalogue, or the box's description")
    size_mm: Row3 = Field(description="outer length, width, height of its mesh, mm")
    auto: list[JsonDict] | None = Field(
        default=None,
        description="with bin=auto: each catalogue bin tried, the candidate its refinement "
        "chose (source), its confidence and verified flag",
    )


class FillInfo(_Model):
    """How full the bin is under the refined pose (binpose.bins.fill)."""

    level: float | None = Field(
        description="the median, over the 20 mm cells of the bin's floor region seen from "
        "above, of each cell's top above the inner floor (cells hidden by the contents count "
        "at the floor), as a share of the inner depth (0 empty, 1 at the rim); null when "
        "too little of the floor region is in view"
    )
    mean_level: float | None = Field(
        default=None,
        description="the mean of the floor region's tops as a share of the inner depth (the "
        "share of the cavity's volume under the contents' top surface)",
    )
    empty: bool | None = Field(description="(almost) no point stands above the floor")
    overfilled: bool | None = Field(description="contents stand above the rim plane")
    grid: list[list[float | None]] = Field(
        description="rows (along the bin's y) x columns (along its x) of levels"
    )
    points: int = Field(description="measured points over the floor region")
    depth_mm: float = Field(description="inner depth: rim plane minus inner floor, mm")
    region_mm: JsonDict = Field(
        description="the floor region the grid covers, bin frame, mm: x, y ranges, floor_z, rim_z"
    )


class BinList(_Model):
    """The bin catalogue (GET /bins)."""

    folder: str = Field(description="where the user's bins live (BINPOSE_BINS)")
    default: str | None = Field(description="the bin POST /predict uses without ?bin=")
    bins: list[JsonDict] = Field(description="name, source, size_mm (and file, params)")


class PredictResponse(_Model):
    """The bin's pose in one scan."""

    frame: Literal["camera"] = Field(
        description="the frame of rotation_matrix, translation_mm, T_cam_bin: the scanner's "
        "camera (optical: x right, y down, z forward)"
    )
    units: Literal["mm"] = Field(description="unit of translation_mm and T_cam_bin")
    output: OutputPose | None = Field(
        default=None, description="the pose in the robot's frame, when an extrinsic is set"
    )

    rotation_matrix: Matrix3 = Field(
        description="R_cam_bin, 3x3 row-major: bin-model axes -> camera frame (proper rotation)"
    )
    quaternion_xyzw: Row4 = Field(description="unit quaternion (x, y, z, w) of rotation_matrix")
    translation_mm: Row3 = Field(description="bin origin in the camera frame, mm")
    T_cam_bin: Matrix4 = Field(description="4x4 homogeneous transform bin -> camera (mm)")
    symmetric_equivalent: Matrix3 = Field(
        description="the other rotation of the bin's symmetry class (R @ diag(-1, -1, 1) for a "
        "rectangular bin): the same physical pose"
    )
    representation: str = Field(description="rotation representation of the network (e.g. gs6d)")
    confidence: float = Field(
        ge=0.0,
        le=1.0,
        description="calibrated probability that this pose is correct (rotation < 5 deg, "
        "translation < 10 mm), from its verification against the scan",
    )
    verified: bool = Field(
        description="confidence reached the calibration's threshold (chosen for 99.5 % "
        "precision on held-out scans) and the scan pins the pose down (not ambiguous): act "
        "on this pose; false: have it looked at"
    )
    ambiguous: bool | None = Field(
        default=None,
        description="the scan does not pin the pose down: it fits as well slid along a "
        "bin axis or turned by 90 deg (free_directions say which); never verified. null "
        "without verification",
    )
    free_directions: list[str] = Field(
        default_factory=list,
        description="the free directions: x, y, z (slides along the bin's axes), yaw90",
    )
    unverified_reason: str | None = Field(
        default=None,
        description="why the pose is not verified (ambiguous and its free directions, a "
        "confidence below the threshold, ...); null when verified",
    )
    verification: Verification = Field(description="the final pose checked against the scan")
    calibration: JsonDict = Field(
        description="source: the calibration file of the confidence; fitted_for_this_model: "
        "false when it is binpose's default for another model (fit one: binpose calibrate)"
    )
    head_confidence: float | None = Field(
        default=None, description="the rotation head's own score (Sym 10D only), else null"
    )
    dropped_pixels: DroppedPixels = Field(
        description="pixels dropped as physically impossible before estimation, by reason"
    )
    refined: bool = Field(description="whether an ICP result replaced the network's pose")
    refine: RefineMode = Field(description="the refinement that was asked for")
    refinement: JsonDict | None = Field(
        default=None, description="ICP diagnostics when refinement was asked for"
    )
    network: NetworkPose = Field(description="the network's pose before refinement")
    bin: BinInfo | None = Field(default=None, description="the bin the pose aligns")
    fill: FillInfo | None = Field(
        default=None, description="the bin's fill level (with refine=icp; null otherwise)"
    )
    translation_source: str = Field(description="network, or scan_median without a head")
    valid_pixel_fraction: float = Field(description="share of the scan's pixels with a point")
    input_size: InputSize
    model: ModelSummary
    timing_ms: Timing


class ModelInfo(_Model):
    """What the service has loaded (GET /model)."""

    status: ModelStatus
    checkpoint: str = Field(description="the checkpoint file")
    pretrained: bool = Field(
        description="true when it is the pretrained model shipped with binpose "
        "(binpose/models/pretrained.pt, served when no checkpoint is configured)"
    )
    fingerprint: str
    config: JsonDict = Field(description="rotation config: id, name, representation, ...")
    representation: JsonDict = Field(description="name, label, output dim, confidence")
    input_spec: JsonDict = Field(description="network input: size, channels, statistics")
    symmetry: JsonDict = Field(description="the symmetry group used for labels/metrics")
    model_kwargs: JsonDict = Field(description="build_model arguments")
    metrics: JsonDict
    meta: JsonDict = Field(description="training arguments, data fingerprint, versions")
    device: str
    refine_default: RefineMode
    load_ms: float = Field(description="time to load the checkpoint and build the network")
    warmup_ms: float = Field(description="time of the warm-up inference")
    limits: JsonDict = Field(description="upload limit, concurrency, queue")


def finite_json(obj: object) -> Any:
    """A copy of a JSON-able value with NaN / inf floats replaced by None (JSON has none)."""
    if isinstance(obj, float):
        return obj if obj == obj and obj not in (float("inf"), float("-inf")) else None
    if isinstance(obj, dict):
        return {str(k): finite_json(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite_json(v) for v in obj]
    return obj
