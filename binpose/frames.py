"""Poses in the frame and unit a robot cell wants: camera or robot base, mm or metres.

binpose estimates ``T_cam_bin`` in the scanner's camera frame (OpenCV's optical frame: x
right, y down, z forward), in mm. A cell usually wants the pose in its robot's base frame:
with the hand-eye calibration ``T_base_cam`` (camera -> robot base),
``T_base_bin = T_base_cam @ T_cam_bin``. ROS (REP 103) wants SI units: ``--units m`` gives
translations in metres (the camera frame is then ROS's ``*_optical_frame`` convention,
which is binpose's).

The extrinsic file (``--extrinsic FILE``): a JSON object ``{"T_base_cam": [[4x4]],
"units": "mm" | "m", "frame": "base_link"}`` (units default mm, frame default
``robot_base``), or a plain text / ``.npy`` 4x4 matrix in mm. The matrix must be a rigid
transform (its rotation proper and orthonormal to 1e-4).

Every output names its frame and unit (:meth:`OutputFrame.describe`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from binpose.errors import BinposeError
from binpose.transforms import rotmat_to_quat_xyzw

__all__ = ["UNITS", "OutputFrame", "load_extrinsic"]

UNITS = {"mm": 1.0, "m": 1e-3}
"""Output unit -> factor applied to millimetres."""


@dataclass(frozen=True)
class OutputFrame:
    """Where and in which unit poses are reported.

    Attributes:
        name: the frame's name (``camera`` without an extrinsic).
        T_out_cam: (4, 4) float64 camera -> output frame, translation in mm.
        units: ``"mm"`` or ``"m"`` for the translations reported.
        source: the extrinsic file, or "" for the camera frame.
    """

    name: str = "camera"
    T_out_cam: np.ndarray = field(default_factory=lambda: np.eye(4))
    units: str = "mm"
    source: str = ""

    def __post_init__(self) -> None:
        if self.units not in UNITS:
            raise ValueError(f"units must be one of {sorted(UNITS)}, got {self.units!r}")
        T = np.asarray(self.T_out_cam, dtype=np.float64)
        if T.shape != (4, 4):
            raise ValueError(f"T_out_cam must be (4, 4), got {T.shape}")
        object.__setattr__(self, "T_out_cam", T)

    @property
    def is_camera(self) -> bool:
        """True when poses stay in the camera frame in mm (nothing to convert)."""
        return not self.source and self.units == "mm"

    def transform(self, T_cam_bin: np.ndarray) -> np.ndarray:
        """(4, 4) the pose ``T_out_bin`` in this frame, translation in :attr:`units`.

        Args:
            T_cam_bin: (4, 4) bin -> camera, translation mm.
        """
        T = self.T_out_cam @ np.asarray(T_cam_bin, dtype=np.float64)
        T[:3, 3] *= UNITS[self.units]
        return T

    def describe(self) -> dict[str, Any]:
        """``{"frame", "units", "extrinsic"}`` for an output's header."""
        return {"frame": self.name, "units": self.units, "extrinsic": self.source or None}

    def pose_dict(self, T_cam_bin: np.ndarray) -> dict[str, Any]:
        """The pose in this frame as JSON-able lists, its frame and unit named.

        Returns:
            ``{"frame", "units", "T", "rotation_matrix", "quaternion_xyzw", "translation"}``.
        """

        T = self.transform(T_cam_bin)
        return {
            "frame": self.name,
            "units": self.units,
            "T": T.tolist(),
            "rotation_matrix": T[:3, :3].tolist(),
            "quaternion_xyzw": rotmat_to_quat_xyzw(T[:3, :3]).tolist(),
            "translation": T[:3, 3].tolist(),
        }

    def csv_cell(self, T_cam_bin: np.ndarray) -> str:
        """``"<frame> <units> T00 T01 ... T33"``: the pose for one CSV cell."""
        T = self.transform(T_cam_bin)
        return " ".join([self.name, self.units, *(f"{v:.9g}" for v in T.reshape(-1))])


def _matrix(raw: Any, path: Path) -> np.ndarray:
    try:
        T = np.asarray(raw, dtype=np.float64).reshape(4, 4)
    except (TypeError, ValueError):
        raise BinposeError(f"{path}: the extrinsic must be 16 numbers (a 4x4 matrix)") from None
    if not np.all(np.isfinite(T)) or not np.allclose(T[3], [0, 0, 0, 1]):
        raise BinposeError(f"{path}: the extrinsic's last row must be 0 0 0 1 (finite numbers)")
    R = T[:3, :3]
    if not np.allclose(R @ R.T, np.eye(3), atol=1e-4) or np.linalg.det(R) < 0:
        raise BinposeError(f"{path}: the extrinsic's rotation is not a proper rotation")
    return T


def load_extrinsic(path: str | Path | None, units: str = "mm") -> OutputFrame:
    """The output frame of an extrinsic file (None: the camera frame), in ``units``.

    Raises:
        BinposeError: a missing or malformed file (one line naming it), or a bad unit.
    """
    if units not in UNITS:
        raise BinposeError(f"units must be one of {', '.join(UNITS)}, got {units!r}")
    if path is None:
        return OutputFrame(units=units)
    path = Path(path)
    if not path.is_file():
        raise BinposeError(f"{path}: extrinsic file not found")
    name, file_units = "robot_base", "mm"
    try:
        if path.suffix == ".npy":
            raw: Any = np.load(path, allow_pickle=False)
        elif path.suffix == ".json":
            d = json.loads(path.read_text())
            if not isinstance(d, dict) or "T_base_cam" not in d:
                raise BinposeError(f'{path}: expected a JSON object with "T_base_cam" (4x4)')
            raw, name = d["T_base_cam"], str(d.get("frame", name))
            file_units = str(d.get("units", "mm"))
            if file_units not in UNITS:
                raise BinposeError(f"{path}: units must be mm or m, got {file_units!r}")
        else:
            raw = np.array(path.read_text().replace(",", " ").split(), dtype=np.float64)
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise BinposeError(f"{path}: unreadable extrinsic ({exc})") from None
    T = _matrix(raw, path)
    T[:3, 3] /= UNITS[file_units]  # to mm
    return OutputFrame(name=name, T_out_cam=T, units=units, source=str(path))
