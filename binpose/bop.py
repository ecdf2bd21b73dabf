"""Pose results in the BOP toolkit's format, and the bin's ``models_info.json`` entry.

The BOP results CSV (https://github.com/thodan/bop_toolkit, ``docs/bop_challenge``):
one header line ``scene_id,im_id,obj_id,score,R,t,time`` and one row per estimate, with
``R`` the 9 numbers of the rotation matrix (model -> camera) row-major and ``t`` the 3 of
the translation in mm, each space-separated, and ``time`` the seconds spent on the image
(the same for every estimate of an image; -1 when unknown). binpose writes one row per
scan: ``obj_id`` the bin's object id, ``score`` the pose's calibrated confidence. Each
distinct bin mesh is one BOP object: ids 1, 2, ... in the order the meshes first appear
(a mesh is told by its vertices and triangles, so scenes with the same ``bin.stl`` or the
same catalogue bin share an id), each with its entry in ``models_info.json``.

``scene_id`` is the index of the scan's scene folder in the sorted list of the folders
seen, ``im_id`` the scan's number (``scan_NNN`` -> NNN; files without a number get the
ids after the scene's largest, in order; two scans of one scene with the same number are
refused); the mapping (``{"scenes": {scene_id: folder}, "images": {scene_id: {im_id:
file}}, "objects": {obj_id: {"name", "source", "size_mm"}}}``) is written beside the CSV
(``<csv stem>_scenes.json``) so the folders can be converted to a BOP dataset with the
same ids. ``models_info.json`` (BOP's per-object
diameter, bounding box and ``symmetries_discrete``: the bin's 180-degree turn about its z
axis as a row-major 4x4 with translation in mm) is written beside the CSV.
"""

from __future__ import annotations

import json
import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from binpose.errors import BinposeError
from binpose.io_utils import atomic_write_text
from binpose.jsontypes import JsonDict
from binpose.metrics import model_diameter_mm

if TYPE_CHECKING:
    from binpose.refine.bin_model import BinModel
    from binpose.symmetry import SymmetryGroup

__all__ = ["BOP_HEADER", "BinBopWriter", "models_info"]

BOP_HEADER = "scene_id,im_id,obj_id,score,R,t,time"
BIN_OBJ_ID = 1
_SCAN_NUMBER = re.compile(r"scan_(\d+)")


def models_info(
    model: BinModel, symmetry: SymmetryGroup, obj_id: int = BIN_OBJ_ID
) -> dict[str, JsonDict]:
    """BOP's ``models_info.json`` entry of one bin.

    Args:
        model: the bin mesh (:class:`binpose.refine.BinModel`, bin frame, mm).
        symmetry: the bin's symmetry group (:class:`binpose.symmetry.SymmetryGroup`).
        obj_id: its BOP object id.

    Returns:
        ``{"<obj_id>": {"diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z",
        "symmetries_discrete"}}`` (mm; each symmetry a flat row-major 4x4, identity left out,
        with zero translation: the bin frame's origin lies on the symmetry axis, as the
        dataset's and binpose's symmetry group assume).
    """

    lo, hi = model.bounds
    sym = []
    for S in symmetry.elements:
        if np.allclose(S, np.eye(3)):
            continue
        T = np.eye(4)
        T[:3, :3] = S
        sym.append([float(v) for v in T.reshape(-1)])
    entry = {
        "diameter": model_diameter_mm(model.vertices),
        "min_x": float(lo[0]),
        "min_y": float(lo[1]),
        "min_z": float(lo[2]),
        "size_x": float(hi[0] - lo[0]),
        "size_y": float(hi[1] - lo[1]),
        "size_z": float(hi[2] - lo[2]),
        "symmetries_discrete": sym,
    }
    return {str(obj_id): entry}


def _mesh_key(model: BinModel) -> str:
    """A mesh's identity: the hash of its vertices and triangles."""
    import hashlib

    h = hashlib.sha1(np.ascontiguousarray(model.vertices, dtype=np.float64).tobytes())
    h.update(np.ascontiguousarray(model.triangles, dtype=np.int64).tobytes())
    return h.hexdigest()


@dataclass
class _Row:
    scene: str
    file: str
    im_id: int | None
    order: int
    score: float
    R: np.ndarray
    t_mm: np.ndarray
    time_s: float
    obj_id: int = BIN_OBJ_ID


class BinBopWriter:
    """Collects one estimate per scan and writes the BOP CSV, the scene map and
    ``models_info.json`` (all atomically).

    Args:
        path: the CSV to write.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.rows: list[_Row] = []
        self.info: dict[str, JsonDict] = {}
        self.objects: dict[str, int] = {}  # mesh key -> obj_id
        self.described: dict[str, JsonDict] = {}  # obj_id -> name, source, size

    def add(
        self, scan_path: str | Path, pose: Any, model: BinModel, symmetry: SymmetryGroup
    ) -> None:
        """Record the final pose of one scan.

        Args:
            scan_path: the scan's file (its folder is the scene, ``scan_NNN`` its image id).
            pose: a :class:`binpose.predictor.Pose` (camera frame, mm; its ``confidence``
                is the score, 0 when it has none, its ``timing_ms["total"]`` the time).
            model: the bin model of the scan (its object id; ``models_info.json``).
            symmetry: the bin's symmetry group.
        """
        key = _mesh_key(model)
        if key not in self.objects:
            obj_id = len(self.objects) + 1
            self.objects[key] = obj_id
            self.info.update(models_info(model, symmetry, obj_id))
            self.described[str(obj_id)] = dict(model.info)
        p = Path(scan_path)
        m = _SCAN_NUMBER.search(p.name)
        conf = math.nan if pose.confidence is None else float(pose.confidence)
        self.rows.append(
            _Row(
                scene=str(p.parent),
                file=p.name,
                im_id=int(m.group(1)) if m else None,
                order=len(self.rows),
                score=conf if np.isfinite(conf) else 0.0,
                R=np.asarray(pose.R_cam_bin, dtype=np.float64),
                t_mm=np.asarray(pose.t_cam_bin_mm, dtype=np.float64),
                time_s=float(pose.timing_ms.get("total", -1000.0)) / 1e3,
                obj_id=self.objects[key],
            )
        )

    def _image_ids(self) -> dict[int, int]:
        """Row order -> im_id: a scan's number; unnumbered files after a scene's numbers.

        Raises:
            BinposeError: two scans of one scene with the same number.
        """

        ids: dict[int, int] = {}
        by_scene: dict[str, list[_Row]] = {}
        for r in self.rows:
            by_scene.setdefault(r.scene, []).append(r)
        for scene, rows in by_scene.items():
            taken: dict[int, str] = {}
            for r in rows:
                if r.im_id is None:
                    continue
                if r.im_id in taken:
                    raise BinposeError(
                        f"{self.path}: scans {taken[r.im_id]} and {r.file} in {scene} share the "
                        f"image id {r.im_id}; BOP needs one estimate per image"
                    )
                taken[r.im_id] = r.file
                ids[r.order] = r.im_id
            nxt = max(taken, default=-1) + 1
            for r in rows:
                if r.im_id is None:
                    ids[r.order] = nxt
                    nxt += 1
        return ids

    def write(self) -> list[Path]:
        """Write ``path``, ``<stem>_scenes.json`` and ``models_info.json`` beside it.

        Returns:
            The paths written.
        """
        scenes = sorted({r.scene for r in self.rows})
        scene_id = {s: i for i, s in enumerate(scenes)}
        im_ids = self._image_ids()
        lines = [BOP_HEADER]
        for r in self.rows:
            im_id = im_ids[r.order]
            R = " ".join(f"{v:.9g}" for v in r.R.reshape(-1))
            t = " ".join(f"{v:.6f}" for v in r.t_mm)
            lines.append(
                f"{scene_id[r.scene]},{im_id},{r.obj_id},{r.score:.6f},{R},{t},{r.time_s:.6f}"
            )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(self.path, "\n".join(lines) + "\n")
        scenes_path = self.path.with_name(self.path.stem + "_scenes.json")
        images: dict[str, dict[str, str]] = {str(i): {} for i in scene_id.values()}
        for r in self.rows:
            images[str(scene_id[r.scene])][str(im_ids[r.order])] = r.file
        doc = {
            "scenes": {str(i): s for s, i in scene_id.items()},
            "images": images,
            "objects": self.described,
        }
        atomic_write_text(scenes_path, json.dumps(doc, indent=2) + "\n")
        info_path = self.path.with_name("models_info.json")
        atomic_write_text(info_path, json.dumps(self.info, indent=2) + "\n")
        return [self.path, scenes_path, info_path]
