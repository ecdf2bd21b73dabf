"""Where the predicted bins of a review come from: checkpoints or prediction files.

- :class:`CheckpointSource`: a trained checkpoint, run through
  :class:`binpose.predictor.Predictor` (the one path from checkpoint to pose: the same
  preprocessing, decoding and refinement as ``binpose predict`` and the service); with
  ``refine="icp"`` it yields two series, the network's pose and the ICP-refined one.
- :class:`PredictionFileSource`: ``prediction_scan_NNN.txt`` files beside the scans
  (same 16-number format as the annotations), e.g. written by ``binpose predict`` or by
  another method.

Each source turns a :class:`~binpose.scans.types.Scan` into a list of
:class:`~binpose.pose.Pose` whose ``source`` is the series label; a scan it cannot handle
raises :class:`~binpose.errors.BinposeError`, which the review records as a failed
prediction.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Protocol

from binpose.errors import ScanFormatError
from binpose.pose import Pose, RefineMode, check_refine_mode
from binpose.predictor import Predictor
from binpose.scans.annotation import read_annotation
from binpose.scans.paths import scan_files
from binpose.symmetry import BIN_SYMMETRY, SymmetryGroup

if TYPE_CHECKING:
    from binpose.scans.types import Scan

__all__ = [
    "CheckpointSource",
    "PoseSource",
    "PredictionFileSource",
    "checkpoint_labels",
    "source_labels",
]

_GENERIC_STEMS = {"best", "last", "model", "checkpoint", "final"}


class PoseSource(Protocol):
    """Anything that predicts bin poses for scans."""

    @property
    def labels(self) -> tuple[str, ...]:
        """The series it produces, in order."""
        ...

    def estimate(self, scan: Scan) -> list[Pose]:
        """The poses for one scan (one per label, as ``source``); raises BinposeError when
        it cannot."""
        ...


def checkpoint_labels(paths: Sequence[str | Path]) -> list[str]:
    """Short, unique labels for checkpoint files.

    ``runs/exp1/gs6d-ere/best.pt`` -> ``gs6d-ere`` (a generic file name such as
    ``best``/``last`` takes its folder's name), ``other.pt`` -> ``other``. Labels that
    collide become ``folder/stem``, then ``grandfolder/folder/stem``, then get ``#k``.
    """
    resolved = [Path(p).resolve() for p in paths]

    def label(p: Path, level: int) -> str:
        if level == 0:
            return p.parent.name if p.stem in _GENERIC_STEMS and p.parent.name else p.stem
        return "/".join([*p.parent.parts[-level:], p.stem])

    labels = [label(p, 0) for p in resolved]
    for level in (1, 2):
        dup = {x for x in labels if labels.count(x) > 1}
        labels = [label(p, level) if x in dup else x for p, x in zip(resolved, labels, strict=True)]
    seen: dict[str, int] = {}
    out = []
    for x in labels:
        seen[x] = seen.get(x, 0) + 1
        out.append(x if labels.count(x) == 1 else f"{x}#{seen[x]}")
    return out


class CheckpointSource:
    """Predictions of one checkpoint, through :class:`binpose.predictor.Predictor`.

    With ``refine="icp"`` one :meth:`~binpose.predictor.Predictor.predict` call gives both
    series: the network's pose (:attr:`Pose.network <binpose.pose.Pose.network>`) as
    ``label`` and the final (refined, verified) pose as ``label + "+icp"``, which carries
    the confidence and the verified flag. Both are measured under the checkpoint's
    symmetry group (what ``binpose evaluate`` measures under).

    Args:
        predictor: a loaded Predictor (see :meth:`from_checkpoint`).
        label: the series label (see :func:`source_labels`).
        refine: ``"none"`` or ``"icp"``.
    """

    def __init__(self, predictor: Predictor, label: str, *, refine: RefineMode = "none") -> None:
        self.refine: RefineMode = check_refine_mode(refine)
        self.predictor = predictor
        self.label = label
        self.symmetry = predictor.symmetry

    @classmethod
    def from_checkpoint(
        cls, path: str | Path, label: str, *, refine: RefineMode = "none", device: str = "cpu"
    ) -> CheckpointSource:
        """Load ``path`` with :meth:`binpose.predictor.Predictor.from_checkpoint`."""

        return cls(Predictor.from_checkpoint(path, device=device), label, refine=refine)

    @property
    def labels(self) -> tuple[str, ...]:
        return (self.label, f"{self.label}+icp") if self.refine == "icp" else (self.label,)

    def estimate(self, scan: Scan) -> list[Pose]:
        pose = self.predictor.predict(scan, refine=self.refine)
        if self.refine == "none":
            return [pose.relabel(self.label)]
        return [pose.network_pose.relabel(self.label), pose.relabel(f"{self.label}+icp")]


def source_labels(paths: Sequence[str | Path], config_names: Sequence[str]) -> list[str]:
    """Labels of checkpoints: their rotation config names (``gs6d-ere``) when those are
    unique, else :func:`checkpoint_labels` of their paths."""
    if len(set(config_names)) == len(config_names) and all(config_names):
        return [str(n) for n in config_names]
    return checkpoint_labels(paths)


class PredictionFileSource:
    """``prediction_scan_NNN.txt`` beside each scan (the annotation's 16-number format).

    Args:
        label: the series label.
        symmetry: the group the errors are measured under (the bin's by default).
    """

    def __init__(self, label: str = "prediction file", symmetry: SymmetryGroup = BIN_SYMMETRY):
        self.label = label
        self.symmetry = symmetry

    @property
    def labels(self) -> tuple[str, ...]:
        return (self.label,)

    @staticmethod
    def path_for(scan: Scan) -> Path:
        """The prediction file of ``scan``: ``<scene>/prediction_scan_NNN.txt``."""

        return scan_files(scan.path).prediction

    def estimate(self, scan: Scan) -> list[Pose]:
        path = self.path_for(scan)
        if not path.is_file():
            raise ScanFormatError(path, "prediction file not found")
        return [read_annotation(path).pose(self.label, self.symmetry)]
