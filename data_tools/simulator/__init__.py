"""A scanner simulator that writes dataset roots in the bin dataset's exact format.

High level: :func:`simulate_dataset` writes a root (scene folders with ``bin.stl`` and
scans). Low level, for tests and experiments: build a scene (:func:`build_scene`), prepare
it for ray casting once (:class:`RayScene`), pick scanner poses
(:func:`sample_camera_pose`) and call :func:`simulate_scan` for arrays.

Frames and units everywhere: mm; ``T_a_b`` maps frame ``b`` to frame ``a``; the camera
frame is OpenCV's (x right, y down, z forward); the bin frame is the dataset's (x long
side, y short side, z out of the opening, origin on the symmetry axis).

Importing this package is cheap: open3d loads when a scene is first ray cast or an STL is
written.
"""

from __future__ import annotations

from .bins import (
    BIN_CLASSES,
    BinSpec,
    bin_corners,
    make_bin_mesh,
    sample_bin_spec,
    write_bin_stl,
)
from .dataset import (
    DEFAULT_BIN_CLASSES,
    SceneSummary,
    SimulationOptions,
    SimulationSummary,
    perturb_transform,
    simulate_dataset,
)
from .meshes import TriMesh, box_mesh, look_at, make_transform, prism_mesh
from .scanner import (
    REFERENCE_CAMERA,
    PinholeCamera,
    RayScene,
    ScannerModel,
    SceneObject,
    SimulatedScan,
    cast_camera_rays,
    simulate_scan,
)
from .scene import BinScene, build_scene, floor_mesh, pallet_mesh, sample_camera_pose

__all__ = [
    "BIN_CLASSES",
    "DEFAULT_BIN_CLASSES",
    "REFERENCE_CAMERA",
    "BinScene",
    "BinSpec",
    "PinholeCamera",
    "RayScene",
    "ScannerModel",
    "SceneObject",
    "SceneSummary",
    "SimulatedScan",
    "SimulationOptions",
    "SimulationSummary",
    "TriMesh",
    "bin_corners",
    "box_mesh",
    "build_scene",
    "cast_camera_rays",
    "floor_mesh",
    "look_at",
    "make_bin_mesh",
    "make_transform",
    "pallet_mesh",
    "perturb_transform",
    "prism_mesh",
    "sample_bin_spec",
    "sample_camera_pose",
    "simulate_dataset",
    "simulate_scan",
    "write_bin_stl",
]
