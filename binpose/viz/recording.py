"""Rerun recordings of scans, annotated bins and predicted bins.

Layout of a recording (entity paths are constants of this module, the tests read them):

- ``world``: the **camera frame** (x right, y down, z forward: ``ViewCoordinates.RDF``),
  mm throughout; ``world/axes`` its axes, logged once (static).
- ``world/scan``: the valid points of the scan, thinned to a budget, gray by intensity
  (depth-coloured without an intensity image);
- ``world/camera``: the scanner as a ``Pinhole`` (intrinsics fitted to the organised scan,
  :func:`binpose.scans.pinhole.fit_pinhole`; at the world's origin, RDF), with the
  intensity image ``world/camera/intensity`` (``world/camera/depth`` when a scan has no
  intensity) in its image plane, so the annotated and predicted boxes project onto it.
- ``world/annotation``: the annotated bin frame (``Transform3D`` bin -> camera +
  ``TransformAxes3D``) with its box ``.../box`` (bin frame) and, when the scene has a
  ``bin.stl``, the mesh ``.../mesh``; ``world/annotation_corners`` the corners as written
  in the file (camera frame); ``world/annotation_raw`` the file's left-handed axes when
  the det fix changed them; ``world/annotation_symmetric`` the symmetric equivalent.
- ``world/predictions/<source>``: each prediction source's frame and box in its colour.
- ``errors/rotation_deg/<source>``, ``errors/translation_mm/<source>``: scalars on the
  ``scan`` timeline; ``checks/corner_disagreement_mm`` and ``checks/valid_percent`` too.
- ``info``: the per-scan text entry (Markdown).

Every recording has its own ``rerun.RecordingStream`` (never the global one), so several
recordings (or the service's logger thread) do not collide. rerun is imported lazily.
"""

from __future__ import annotations

import contextlib
import re
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from binpose._deps import require
from binpose.jsontypes import JsonDict
from binpose.scans.pinhole import fit_pinhole
from binpose.symmetry import BIN_SYMMETRY, SymmetryGroup
from binpose.viz.geometry import BinBox, downsample_valid, intensity_to_uint8
from binpose.viz.review import ReviewThresholds, ScanReview, scan_markdown

if TYPE_CHECKING:
    import rerun as rr

    from binpose.scans.types import Scan

__all__ = [
    "ANNOTATION",
    "ANNOTATION_BOX",
    "ANNOTATION_CORNERS",
    "ANNOTATION_MESH",
    "ANNOTATION_RAW",
    "ANNOTATION_SYMMETRIC",
    "CAMERA",
    "CORNER_CHECK",
    "DEPTH_IMAGE",
    "INFO",
    "INTENSITY_IMAGE",
    "POINTS",
    "PREDICTIONS",
    "ROTATION_ERRORS",
    "TIMELINE",
    "TRANSLATION_ERRORS",
    "VALID_CHECK",
    "WORLD",
    "WORLD_AXES",
    "ReviewRecording",
    "entity_key",
    "grpc_url",
    "open_stream",
]

TIMELINE = "scan"
WORLD = "world"
WORLD_AXES = "world/axes"
POINTS = "world/scan"
CAMERA = "world/camera"
INTENSITY_IMAGE = "world/camera/intensity"
DEPTH_IMAGE = "world/camera/depth"
ANNOTATION = "world/annotation"
ANNOTATION_BOX = "world/annotation/box"
ANNOTATION_MESH = "world/annotation/mesh"
ANNOTATION_CORNERS = "world/annotation_corners"
ANNOTATION_RAW = "world/annotation_raw"
ANNOTATION_SYMMETRIC = "world/annotation_symmetric"
PREDICTIONS = "world/predictions"
ROTATION_ERRORS = "errors/rotation_deg"
TRANSLATION_ERRORS = "errors/translation_mm"
CORNER_CHECK = "checks/corner_disagreement_mm"
VALID_CHECK = "checks/valid_percent"
INFO = "info"

ANNOTATION_COLOR = (46, 204, 64)
SYMMETRIC_COLOR = (160, 230, 160)
RAW_COLOR = (230, 40, 40)
CORNER_COLOR = (255, 220, 0)
SOURCE_PALETTE = (
    (255, 133, 27),
    (0, 116, 217),
    (240, 18, 190),
    (57, 204, 204),
    (177, 13, 201),
    (255, 65, 54),
    (133, 20, 75),
    (1, 255, 112),
)
AXIS_COLORS = ((230, 40, 40), (40, 200, 40), (40, 90, 255))

# viridis at 5 stops, for depth colouring without a matplotlib import
_VIRIDIS = np.array(
    [[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]], dtype=np.float32
)


def entity_key(label: str) -> str:
    """An entity-path-safe name for a source label (``"gs6d-ere+icp"`` -> ``"gs6d-ere_icp"``)."""
    key = re.sub(r"[^A-Za-z0-9_\-]+", "_", label).strip("_")
    return key or "source"


def grpc_url(address: str) -> str:
    """A rerun gRPC URL from ``host:port`` or a full ``rerun+http://host:port/proxy`` URL."""
    if "://" in address:
        return address
    if re.fullmatch(r"[A-Za-z0-9_.\-\[\]:]+:\d+", address) is None:
        raise ValueError(f"expected ADDR as host:port or a rerun+http:// URL, got {address!r}")
    return f"rerun+http://{address}/proxy"


def open_stream(
    application_id: str,
    *,
    path: str | Path | None = None,
    spawn: bool = False,
    connect: str | None = None,
    blueprint: Any = None,
    stack: contextlib.ExitStack,
) -> rr.RecordingStream:
    """A dedicated recording stream writing to a file and/or streaming to a viewer.

    The file is written under a temporary name and renamed onto ``path`` when ``stack``
    closes without an exception (a half-written recording never takes the name).

    Args:
        application_id: rerun's application id (the viewer keys blueprints on it).
        path: the ``.rrd`` to write, or None.
        spawn: start a local viewer and stream to it.
        connect: stream to a running viewer at ``host:port`` or a ``rerun+http`` URL.
        blueprint: the default blueprint sent with the sinks.
        stack: owns the stream: closing it flushes, disconnects and renames the file.
    """

    require("rerun", "a rerun recording")
    import rerun as rr

    rec = rr.RecordingStream(application_id)
    sinks: list[Any] = []
    if path is not None:
        from binpose.io_utils import atomic_path

        tmp = stack.enter_context(atomic_path(path))
        sinks.append(rr.FileSink(str(tmp)))
    if spawn:
        port = 9876
        rec.spawn(port=port, connect=False)
        sinks.append(rr.GrpcSink(f"rerun+http://127.0.0.1:{port}/proxy"))
    if connect is not None:
        sinks.append(rr.GrpcSink(grpc_url(connect)))
    if not sinks:
        raise ValueError("a recording needs a file, --spawn or --connect")

    def _close() -> None:
        rec.flush()
        rec.disconnect()

    stack.callback(_close)  # runs before atomic_path's rename (LIFO)
    rec.set_sinks(*sinks)
    if blueprint is not None:  # active and default: the viewer opens on it
        rec.send_blueprint(blueprint, make_active=True, make_default=True)
    return rec


def gray_colors(gray: np.ndarray) -> np.ndarray:
    """(N,) gray in [0, 1] -> (N, 3) uint8 RGB."""
    g = intensity_to_uint8(gray)
    return np.repeat(g[:, None], 3, axis=1)


def depth_colors(z_mm: np.ndarray) -> np.ndarray:
    """(N,) depths (mm) -> (N, 3) uint8 viridis colours over their 2-98 % range."""
    if len(z_mm) == 0:
        return np.zeros((0, 3), dtype=np.uint8)
    lo, hi = np.percentile(z_mm, [2.0, 98.0])
    u = np.clip((z_mm - lo) / max(float(hi - lo), 1e-6), 0.0, 1.0) * (len(_VIRIDIS) - 1)
    stops = np.arange(len(_VIRIDIS))
    rgb = np.stack([np.interp(u, stops, _VIRIDIS[:, c]) for c in range(3)], axis=1)
    return rgb.round().astype(np.uint8)


def log_scan_data(rec: rr.RecordingStream, scan: Scan, max_points: int) -> list[str]:
    """Log the scan's thinned point cloud and its image; returns the entity paths logged.

    Args:
        rec: the stream (time already set).
        scan: ``xyz`` (H, W, 3) camera frame mm, ``valid`` (H, W), ``intensity`` (H, W) or None.
        max_points: the point budget.
    """
    import rerun as rr

    points, gray = downsample_valid(scan.xyz, scan.valid, max_points, scan.intensity)
    colors = gray_colors(gray) if gray is not None else depth_colors(points[:, 2])
    rec.log(POINTS, rr.Points3D(points, colors=colors, radii=-1.5))
    logged = [POINTS]
    pin = fit_pinhole(scan.xyz, scan.valid)
    if pin is not None:  # the camera at the world's origin: images project boxes
        rec.log(
            CAMERA,
            rr.Pinhole(
                focal_length=[pin.fx, pin.fy],
                principal_point=[pin.cx + 0.5, pin.cy + 0.5],  # rerun: pixel corners at 0
                width=pin.width,
                height=pin.height,
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=300.0,
            ),
        )
        logged.append(CAMERA)
    if scan.intensity is not None:
        rec.log(INTENSITY_IMAGE, rr.Image(intensity_to_uint8(scan.intensity)))
        return [*logged, INTENSITY_IMAGE]
    depth = np.where(scan.valid, scan.xyz[..., 2], 0.0).astype(np.float32)
    rec.log(DEPTH_IMAGE, rr.DepthImage(depth, meter=1000.0))
    return [*logged, DEPTH_IMAGE]


def log_bin(
    rec: rr.RecordingStream,
    entity: str,
    R_cam_bin: np.ndarray,
    t_cam_bin_mm: np.ndarray,
    bounds: np.ndarray,
    color: Sequence[int],
    label: str,
    axis_length_mm: float,
) -> list[str]:
    """Log a bin frame (transform + axes) and its box; returns the entity paths logged.

    Args:
        rec: the stream (time already set).
        entity: the frame's entity path (the box goes to ``entity/box``).
        R_cam_bin: (3, 3) rotation bin -> camera.
        t_cam_bin_mm: (3,) translation, camera frame, mm.
        bounds: (2, 3) box ``[min, max]`` in the bin frame, mm.
        color: RGB of the box.
        label: the box's label in the viewer.
        axis_length_mm: length of the drawn axes, mm.
    """
    import rerun as rr

    b = np.asarray(bounds, dtype=np.float64)
    rec.log(
        entity,
        rr.Transform3D(
            translation=np.asarray(t_cam_bin_mm, dtype=np.float64),
            mat3x3=np.asarray(R_cam_bin, dtype=np.float64),
        ),
        rr.TransformAxes3D(axis_length_mm),
    )
    rec.log(
        f"{entity}/box",
        rr.Boxes3D(
            centers=[(b[0] + b[1]) / 2.0],
            half_sizes=[(b[1] - b[0]) / 2.0],
            colors=[color],
            labels=[label],
            radii=-1.5,
        ),
    )
    return [entity, f"{entity}/box"]


def fill_color(level: float | None) -> tuple[int, int, int]:
    """RGB of a fill level: grey unknown, blue empty, green half, red at/above the rim."""
    if level is None:
        return (128, 128, 128)
    a = float(np.clip(level, 0.0, 1.2)) / 1.2
    stops = np.array([[40, 90, 220], [40, 200, 90], [230, 200, 40], [220, 40, 40]], float)
    x = a * (len(stops) - 1)
    k = min(int(x), len(stops) - 2)
    c = stops[k] + (x - k) * (stops[k + 1] - stops[k])
    return (int(c[0]), int(c[1]), int(c[2]))


def log_fill(rec: rr.RecordingStream, entity: str, fill: JsonDict) -> list[str]:
    """The fill of a posed bin: the grid as a coloured patch of cells on the rim plane
    (each cell's colour its level, :func:`fill_color`) and the level as a label.

    Args:
        rec: the stream (time already set).
        entity: a child of the bin's frame entity, so the cells are in the bin frame (mm).
        fill: :meth:`binpose.bins.fill.FillLevel.to_dict` of the pose.
    """
    import rerun as rr

    region = fill["region_mm"]
    grid = fill["grid"]
    rows, cols = len(grid), len(grid[0])
    (x0, x1), (y0, y1), z = region["x"], region["y"], float(region["rim_z"])
    dx, dy = (x1 - x0) / cols, (y1 - y0) / rows
    centers, colors = [], []
    for r in range(rows):
        for c in range(cols):
            centers.append((x0 + (c + 0.5) * dx, y0 + (r + 0.5) * dy, z))
            colors.append(fill_color(grid[r][c]))
    half = [(0.45 * dx, 0.45 * dy, 1.0)] * len(centers)
    flags = [n for n in ("empty", "overfilled") if fill.get(n)]
    label = f"fill {fill['level']:.2f}" + (f" ({', '.join(flags)})" if flags else "")
    rec.log(entity, rr.Boxes3D(centers=centers, half_sizes=half, colors=colors, fill_mode="solid"))
    rec.log(
        f"{entity}/level",
        rr.Points3D([((x0 + x1) / 2, (y0 + y1) / 2, z + 30.0)], labels=[label], radii=-1.0),
    )
    return [entity, f"{entity}/level"]


def log_world(rec: rr.RecordingStream, axis_length_mm: float) -> None:
    """Static: the camera frame as world (RDF) and its axes."""
    import rerun as rr

    rec.log(WORLD, rr.ViewCoordinates.RDF, static=True)
    rec.log(
        WORLD_AXES,
        rr.Arrows3D(
            vectors=np.eye(3) * axis_length_mm,
            colors=AXIS_COLORS,
            labels=["x (right)", "y (down)", "z (forward)"],
        ),
        static=True,
    )


class ReviewRecording:
    """A review recording: static setup once, then one ``scan`` step per :meth:`log_scan`.

    Args:
        rec: a dedicated stream (see :func:`open_stream`).
        sources: the prediction source labels, in order (their colours follow it).
        thresholds: review thresholds (for the text entries).
        max_points: point budget per scan.
        axis_length_mm: length of the drawn frames' axes (mm).
        show_symmetric: also draw the annotation's symmetric equivalent(s).
        symmetry: the bin's symmetry group (the symmetric equivalents drawn).
    """

    def __init__(
        self,
        rec: rr.RecordingStream,
        sources: Sequence[str] = (),
        *,
        thresholds: ReviewThresholds | None = None,
        max_points: int = 50_000,
        axis_length_mm: float = 150.0,
        show_symmetric: bool = False,
        symmetry: SymmetryGroup = BIN_SYMMETRY,
    ) -> None:
        import rerun as rr

        if max_points < 1:
            raise ValueError(f"max_points must be >= 1, got {max_points}")
        self.rec = rec
        self.thresholds = thresholds or ReviewThresholds()
        self.max_points = max_points
        self.axis_length_mm = axis_length_mm
        self.show_symmetric = show_symmetric
        self.symmetry = symmetry
        self.keys: dict[str, str] = {}
        self.colors: dict[str, tuple[int, int, int]] = {}
        for i, label in enumerate(sources):
            key = entity_key(label)
            while key in self.keys.values():
                key += "_"
            self.keys[label] = key
            self.colors[label] = SOURCE_PALETTE[i % len(SOURCE_PALETTE)]
        self._live: set[str] = set()
        self._mesh_source: str | None = None
        self._steps = 0

        rec.set_log_time_enabled(False)  # deterministic recordings; `scan` is the timeline
        log_world(rec, axis_length_mm)
        for label, key in self.keys.items():
            color = self.colors[label]
            for root in (ROTATION_ERRORS, TRANSLATION_ERRORS):
                rec.log(
                    f"{root}/{key}",
                    rr.SeriesLines(colors=[color], names=[label]),
                    rr.SeriesPoints(colors=[color], names=[label], marker_sizes=[3.0]),
                    static=True,
                )
        rec.log(CORNER_CHECK, rr.SeriesLines(names=["corners vs transform (mm)"]), static=True)
        rec.log(VALID_CHECK, rr.SeriesLines(names=["valid pixels (%)"]), static=True)

    @property
    def steps(self) -> int:
        """How many scans were logged."""
        return self._steps

    def log_scan(
        self,
        step: int,
        scan: Scan,
        review: ScanReview,
        box: BinBox,
    ) -> None:
        """Log one scan as step ``step`` of the ``scan`` timeline.

        Args:
            step: the step index (0, 1, ... in display order).
            scan: the scan (points, image, annotation).
            review: its review (estimates, errors, flags), shown as text and scalars.
            box: the bin's box (bin frame, mm) and, from ``bin.stl``, its mesh.
        """
        import rerun as rr

        rec = self.rec
        bounds = box.bounds
        rec.set_time(TIMELINE, sequence=int(step))
        now: list[str] = log_scan_data(rec, scan, self.max_points)

        if scan.T_cam_bin is not None:
            T = np.asarray(scan.T_cam_bin, dtype=np.float64)
            now += log_bin(
                rec, ANNOTATION, T[:3, :3], T[:3, 3], bounds, ANNOTATION_COLOR,
                "annotation", self.axis_length_mm,
            )  # fmt: skip
            self._log_mesh(box)
            if scan.corners is not None:
                rec.log(
                    ANNOTATION_CORNERS,
                    rr.Points3D(np.asarray(scan.corners), colors=[CORNER_COLOR], radii=-4.0),
                )
                now.append(ANNOTATION_CORNERS)
            if scan.det_fixed and scan.T_cam_bin_original is not None:
                now.append(self._log_raw(np.asarray(scan.T_cam_bin_original, dtype=np.float64)))
            if self.show_symmetric:
                for k, S in enumerate(self.symmetry.elements[1:], start=1):
                    entity = ANNOTATION_SYMMETRIC if k == 1 else f"{ANNOTATION_SYMMETRIC}_{k}"
                    now += log_bin(
                        rec, entity, T[:3, :3] @ S, T[:3, 3], bounds, SYMMETRIC_COLOR,
                        "annotation (symmetric)", self.axis_length_mm * 0.8,
                    )  # fmt: skip
        else:
            self._log_mesh(None)

        for est in review.estimates:
            key = self.keys.get(est.source)
            if key is None:
                raise ValueError(f"unknown prediction source {est.source!r}")
            now += log_bin(
                rec, f"{PREDICTIONS}/{key}", est.R_cam_bin, est.t_cam_bin_mm, bounds,
                self.colors[est.source], est.source, self.axis_length_mm,
            )  # fmt: skip
            if est.fill is not None and est.fill.get("level") is not None:
                now += log_fill(rec, f"{PREDICTIONS}/{key}/fill", est.fill)
            err = review.errors.get(est.source)
            if err is not None:
                rec.log(f"{ROTATION_ERRORS}/{key}", rr.Scalars(err.rotation_deg))
                rec.log(f"{TRANSLATION_ERRORS}/{key}", rr.Scalars(err.translation_mm))
                now += [f"{ROTATION_ERRORS}/{key}", f"{TRANSLATION_ERRORS}/{key}"]

        if review.corner_disagreement_mm is not None:
            rec.log(CORNER_CHECK, rr.Scalars(review.corner_disagreement_mm))
            now.append(CORNER_CHECK)
        rec.log(VALID_CHECK, rr.Scalars(100.0 * review.valid_fraction))
        rec.log(
            INFO,
            rr.TextDocument(scan_markdown(review, self.thresholds), media_type="text/markdown"),
        )
        now += [VALID_CHECK, INFO]
        self._clear_stale(now)
        self._steps += 1

    def _log_raw(self, T_orig: np.ndarray) -> str:
        """The file's left-handed axes as arrows (a reflection is no rigid transform)."""
        import rerun as rr

        R = T_orig[:3, :3]
        self.rec.log(
            ANNOTATION_RAW,
            rr.Arrows3D(
                origins=np.repeat(T_orig[None, :3, 3], 3, axis=0),
                vectors=R.T * self.axis_length_mm,  # rows = the file's x, y, z axes
                colors=[RAW_COLOR] * 3,
                labels=["x (file)", "y (file, left-handed)", "z (file)"],
            ),
        )
        return ANNOTATION_RAW

    def _log_mesh(self, box: BinBox | None) -> None:
        """Log the scene's bin mesh under the annotation when it changes (not every step)."""
        import rerun as rr

        has_mesh = box is not None and box.mesh_vertices is not None
        source = str(box.mesh_path) if box is not None and has_mesh else None
        if source == self._mesh_source:
            return
        if box is None or box.mesh_vertices is None:
            self.rec.log(ANNOTATION_MESH, rr.Clear(recursive=False))
        else:
            # a triangle soup: without indices rerun takes consecutive vertex triples
            self.rec.log(
                ANNOTATION_MESH,
                rr.Mesh3D(
                    vertex_positions=box.mesh_vertices,
                    albedo_factor=(*ANNOTATION_COLOR, 90),
                ),
            )
        self._mesh_source = source

    def _clear_stale(self, now: Iterable[str]) -> None:
        """Clear what the previous step showed and this one does not (e.g. a failed source)."""
        import rerun as rr

        now_set = set(now)
        for entity in sorted(self._live - now_set):
            self.rec.log(entity, rr.Clear(recursive=False))
        self._live = now_set
