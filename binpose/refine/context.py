"""What refinement and verification of one scan work with, chosen once: the scan, the bin
model, the settings.

A :class:`RefineContext` is built once per scan (by the Predictor, or by a caller that
brings its own bin model): the scan is checked once, the bin model is chosen once (the
caller's, a catalogue entry, the scene's ``bin.stl`` or the box fallback: the context does
not look for files), and the one :class:`~binpose.refine.verify.PoseVerifier` of that
(scan, model) pair serves every pose asked about: the candidates of the refinement, the
final pose's margins, a pose given from outside. Refinement (:meth:`RefineContext.refine`)
and verification without refinement (:meth:`RefineContext.verify`) are its two calls.

Frames and units: ``xyz`` in the camera frame, mm; poses ``T_cam_bin`` (4, 4), bin ->
camera, mm; the model in the bin frame, mm.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from binpose.refine.bin_model import BinModel
from binpose.refine.select import RefineConfig, Selection, _check_scan, refine_and_select
from binpose.refine.verify import PoseVerifier, Verification
from binpose.symmetry import BIN_SYMMETRY, SymmetryGroup

__all__ = ["RefineContext"]


@dataclass
class RefineContext:
    """One scan, its bin model and the refinement settings (see the module docstring).

    Attributes:
        xyz: (H, W, 3) the scan's points, camera frame, mm (invalid pixels ignored).
        valid: (H, W) bool, True where a point was measured.
        model: the bin mesh (bin frame, mm) every pose is aligned to and checked against.
        config: hypotheses, ICP and verification parameters.
        symmetry: the bin's symmetry group (bin frame).
        intensity: (H, W) the scan's intensity map (any scale), or None; lets the
            verification explain the missing measurements of a dark bin
            (:func:`binpose.refine.verify.weak_returns`).
        accept: whether a pose's verification (with margins) verifies it (the caller's
            calibrated confidence over its threshold); lets refinement stop once the
            network's pose refined is a clear winner
            (:attr:`~binpose.refine.select.RefineConfig.early_stop_margin`). None tries
            every hypothesis.

    Raises:
        ValueError: ``xyz`` is not (H, W, 3) or ``valid`` not (H, W).
    """

    xyz: np.ndarray
    valid: np.ndarray
    model: BinModel
    config: RefineConfig = field(default_factory=RefineConfig)
    symmetry: SymmetryGroup = BIN_SYMMETRY
    intensity: np.ndarray | None = None
    accept: Callable[[Verification], bool] | None = None
    _verifier: PoseVerifier | None = field(default=None, init=False, repr=False)

    def __post_init__(self) -> None:
        self.xyz, self.valid = _check_scan(self.xyz, self.valid)

    @property
    def verifier(self) -> PoseVerifier:
        """The verifier of this (scan, model) pair, built on first use and then shared."""
        if self._verifier is None:
            self._verifier = PoseVerifier(
                self.xyz,
                self.valid,
                self.model,
                self.config.verify,
                self.symmetry,
                intensity=self.intensity,
            )
        return self._verifier

    def verify(self, T_cam_bin: np.ndarray) -> Verification:
        """One pose (4, 4) checked against the scan, with its margins and free directions
        (no refinement)."""
        return self.verifier.verify(T_cam_bin, margins=True)

    def without_box_search(self) -> RefineContext:
        """This context with the box hypotheses from the scan left out
        (:attr:`RefineConfig.box_search` None), sharing its verifier (built here if it was
        not yet: the box search is no input of it)."""
        other = dataclasses.replace(self, config=dataclasses.replace(self.config, box_search=None))
        other._verifier = self.verifier
        return other

    def refine(self, T_init: np.ndarray, all_margins: bool = False) -> Selection:
        """The hypotheses around ``T_init`` (4, 4) refined and the best-verified kept
        (:func:`binpose.refine.select.refine_and_select`, with this context's verifier)."""
        return refine_and_select(
            self.xyz,
            self.valid,
            T_init,
            self.model,
            self.config,
            self.symmetry,
            all_margins=all_margins,
            verifier=self.verifier,
            accept=self.accept,
        )
