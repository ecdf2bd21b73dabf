"""Named generator settings: the training recipes' data and their held-out tests.

``recipe-train`` is what the first shipped model was trained on and ``held-out`` the root
its figures are measured on (legacy scanner poses: 800..1800 mm, tilt <= 40 deg, the whole
bin in view), kept so that old roots reproduce:

- a bin size class held out (``golden_bin``: 470 x 364 x 170 mm, between the training
  classes in size, with a rim; never in a training scene as the scene's bin);
- a noisier scanner (random errors x 1.5);
- and, not new but different: a narrower distance range (the draw around 1200 mm +-20 %
  kept inside 900..1700 mm instead of 800..1800 mm) and another seed.

``real-train`` and ``real-train-dr`` are the data of the model trained for real cells:
scanner poses resampled from the real dataset's train/val scans (75 %) or the wide prior
(25 %: 590..2000 mm, tilt <= 60 deg), bins partly out of view down to half the bin, all six
classes and sizes drawn beyond them (lengths 300..760 mm), drafted walls, flanges, full
bins, pads, walls beside the bin, dark bins; ``-dr`` adds other scanners (focal length
0.6..1.7 x the PhoXi's) and randomised noise. Generalisation to unseen sizes is measured
on lengths 780..900 mm (``cond-sizes``), never drawn in training.

The ``cond-*`` presets are the held-out roots of one condition each (``bench/
bench_conditions.py``); never train or tune on them. Every one but ``cond-partial`` keeps
the whole bin in view.

All write real-like scans only (intensity maps, as a PhoXi writes them); the format's
left-handed and failed (``_bad``) annotations stay, so the loader is exercised as on real data.
"""

from __future__ import annotations

from typing import Any

from .prior import CameraPrior
from .scene import SceneVariety

__all__ = ["CONDITIONS", "HELD_OUT_CLASS", "PRESETS", "UNSEEN_LENGTH_MM"]

HELD_OUT_CLASS = "golden_bin"

TRAIN_CLASSES = (
    "grey_box",
    "small_white_basket",
    "large_wooden_box",
    "small_grey_basket",
    "carton",
)

ALL_CLASSES = (*TRAIN_CLASSES, HELD_OUT_CLASS)
SMALL_CLASSES = ("small_grey_basket", "small_white_basket", "golden_bin", "carton")

TRAIN_LENGTH_MM = (300.0, 760.0)
UNSEEN_LENGTH_MM = (780.0, 900.0)
"""Outer lengths of bins never drawn in the ``real-train`` presets (the unseen sizes)."""

_REAL_VARIETY = SceneVariety(full_prob=0.3, pad_prob=0.15, wall_prob=0.15, dark_bin_prob=0.12)

_REAL_TRAIN: dict[str, Any] = {
    "synthetic_share": 0.0,
    "bin_classes": ALL_CLASSES,
    "noise_scale": 1.0,
    "pose_prior": CameraPrior(kind="real", wide_share=0.25),
    "variety": _REAL_VARIETY,
    "random_size_share": 0.3,
    "random_length_mm": TRAIN_LENGTH_MM,
    "draft_share": 0.25,
    "draft_deg": (0.0, 8.0),
    "flange_share": 0.2,
}

_WHOLE = 1.0  # min_visible: the whole box in the image
_COND_BASE: dict[str, Any] = {
    "synthetic_share": 0.0,
    "bin_classes": ALL_CLASSES,
    "noise_scale": 1.0,
    "pose_prior": CameraPrior(kind="real", min_visible=_WHOLE),
}

PRESETS: dict[str, dict[str, Any]] = {
    "recipe-train": {
        "synthetic_share": 0.0,
        "bin_classes": TRAIN_CLASSES,
        "noise_scale": 1.0,
        "distance_mm": (800.0, 1800.0),
    },
    "held-out": {
        "synthetic_share": 0.0,
        "bin_classes": (HELD_OUT_CLASS,),
        "noise_scale": 1.5,
        "distance_mm": (900.0, 1700.0),
    },
    "real-train": dict(_REAL_TRAIN),
    "real-train-dr": {
        **_REAL_TRAIN,
        "noise_scale_range": (0.5, 2.0),
        "focal_scale_range": (0.6, 1.7),
    },
    "cond-partial": {
        **_COND_BASE,
        "pose_prior": CameraPrior(kind="real", wide_share=0.25, visible=(0.5, 0.95)),
    },
    "cond-near": {
        **_COND_BASE,
        "bin_classes": SMALL_CLASSES,
        "pose_prior": CameraPrior(kind="wide", min_visible=_WHOLE, distance_mm=(600.0, 900.0)),
    },
    "cond-far": {
        **_COND_BASE,
        "pose_prior": CameraPrior(kind="wide", min_visible=_WHOLE, distance_mm=(1750.0, 2000.0)),
    },
    "cond-steep": {
        **_COND_BASE,
        "pose_prior": CameraPrior(kind="wide", min_visible=_WHOLE, tilt_deg=(40.0, 60.0)),
    },
    "cond-full": {**_COND_BASE, "variety": SceneVariety(full_prob=1.0)},
    "cond-tapered": {**_COND_BASE, "draft_share": 1.0, "draft_deg": (2.0, 8.0)},
    "cond-flanged": {**_COND_BASE, "flange_share": 1.0},
    "cond-dark": {**_COND_BASE, "variety": SceneVariety(dark_bin_prob=1.0)},
    "cond-scanner": {**_COND_BASE, "focal_scale_range": (0.6, 1.7)},
    "cond-sizes": {
        **_COND_BASE,
        "random_size_share": 1.0,
        "random_length_mm": UNSEEN_LENGTH_MM,
    },
    # the exact catalogue bins (no size jitter): bins named with --bin, fill levels
    "bins-exact": {**_COND_BASE, "size_jitter": 0.0},
    "fill-levels": {
        **_COND_BASE,
        "size_jitter": 0.0,
        "variety": SceneVariety(full_prob=0.6, fill_range=(0.15, 1.2)),
    },
}
"""Preset name -> :func:`simulate_dataset` settings (``noise_scale`` goes through
:meth:`ScannerModel.with_noise_scale`)."""

CONDITIONS: tuple[str, ...] = tuple(k for k in PRESETS if k.startswith("cond-"))
"""The held-out condition presets, in the order of the conditions table."""
