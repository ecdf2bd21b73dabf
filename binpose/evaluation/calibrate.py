"""Collect verification features on annotated scans and fit the confidence calibration.

For every scan the checkpoint's network pose is refined as in prediction
(:func:`binpose.refine.refine_and_select`), and **every candidate** it considered (the
unrefined network pose, each ICP result from the network's pose, its twin and the
90-degree turns) gives one sample: its verification features and whether it is correct
(rotation < 5 degrees symmetry-aware and translation < 10 mm, against the annotation). The
candidates are the poses the pipeline can end with, right ones and the wrong ones that ICP
converges to (the turned rim fits), so the logistic regression and the verified threshold
(:func:`binpose.refine.confidence.fit_calibration`) learn to tell them apart; the precision
is chosen on this harder population than the final poses alone.

The box hypotheses from the scan (:mod:`binpose.refine.detect`) are left out: a prediction
tries them only where the network's candidates are not verified by this very calibration,
and a box hypothesis found on every scan would add hundreds of confident wrong poses (the
bin fitted to a second bin or a box of clutter in view) that prediction never weighs
where the network's pose is verified; on the shipped model's calibration root they raised
the threshold from 0.850 to 0.923 and cut the final poses verified from 70 % to 64 %.

Use scans the model was not trained on, and not the ones you report figures on.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from binpose.errors import ScanFormatError
from binpose.evaluation.evaluate import entry_path
from binpose.pose import Pose
from binpose.refine.confidence import CORRECT_ROT_DEG, CORRECT_T_MM
from binpose.refine.verify import FEATURE_NAMES
from binpose.scans import read_scan

if TYPE_CHECKING:
    from binpose.evaluation.evaluate import Entry
    from binpose.predictor import Predictor

__all__ = ["CalibrationSamples", "collect_calibration_samples"]


@dataclass
class CalibrationSamples:
    """Features and labels of every candidate pose of every scan.

    Attributes:
        features: (N, F) verification features (order of ``FEATURE_NAMES``).
        correct: (N,) bool.
        final: (N,) bool, True for the candidate the selection chose (the final pose).
        ambiguous: (N,) bool, True where the scan leaves a direction of the pose free (such
            a pose is never verified, so the threshold is chosen on the others).
        rot_err_deg: (N,) rotation errors, degrees (symmetry-aware).
        t_err_mm: (N,) translation errors, mm.
        scans: scans used.
        skipped: ``(path, reason)`` of scans left out.
    """

    features: np.ndarray
    correct: np.ndarray
    final: np.ndarray
    ambiguous: np.ndarray
    rot_err_deg: np.ndarray
    t_err_mm: np.ndarray
    scans: int
    skipped: list[tuple[str, str]]


def collect_calibration_samples(
    predictor: Predictor,
    entries: Sequence[Entry],
    progress: bool = True,
    z_range_mm: tuple[float, float] | None = None,
) -> CalibrationSamples:
    """Run the refinement on every scan and keep every candidate as a sample.

    Args:
        predictor: a :class:`binpose.predictor.Predictor` (its refinement settings are used).
        entries: annotated scan entries (or annotation paths).
        progress: show a tqdm progress bar.
        z_range_mm: the scanner's working range on z (mm); None: the PhoXi range.

    Returns:
        The :class:`CalibrationSamples`; unreadable scans or scans with too few points are
        skipped and listed.
    """
    from tqdm import tqdm

    feats, correct, final, rot, trans = [], [], [], [], []
    ambiguous: list[bool] = []
    skipped: list[tuple[str, str]] = []
    n_scans = 0
    for entry in tqdm(entries, desc="calibrate", unit="scan", disable=not progress):
        path = entry_path(entry)
        try:
            scan = read_scan(path, z_range_mm=z_range_mm)
            if scan.T_cam_bin is None:
                raise ScanFormatError(path, "no annotation")
            pose = predictor.predict(scan, refine="none")
        except ScanFormatError as exc:
            skipped.append((str(path), exc.message))
            continue
        truth = Pose.from_transform(scan.T_cam_bin, "annotation", symmetry=predictor.symmetry)
        sel = (
            predictor.context_for(scan)
            .without_box_search()
            .refine(pose.T_network, all_margins=True)
        )
        n_scans += 1
        for c in sel.candidates:
            candidate = Pose.from_transform(c.T_cam_bin, c.source, symmetry=predictor.symmetry)
            e = candidate.errors_to(truth)
            feats.append(c.verification.features())
            correct.append(e.rotation_deg < CORRECT_ROT_DEG and e.translation_mm < CORRECT_T_MM)
            final.append(c.source == sel.chosen.source)
            ambiguous.append(c.verification.ambiguous)
            rot.append(e.rotation_deg)
            trans.append(e.translation_mm)

    width = len(FEATURE_NAMES)
    return CalibrationSamples(
        features=np.asarray(feats, dtype=np.float64).reshape(-1, width),
        correct=np.asarray(correct, dtype=bool),
        final=np.asarray(final, dtype=bool),
        ambiguous=np.asarray(ambiguous, dtype=bool),
        rot_err_deg=np.asarray(rot, dtype=np.float64),
        t_err_mm=np.asarray(trans, dtype=np.float64),
        scans=n_scans,
        skipped=skipped,
    )
