"""Named generator settings: the training recipe's data and its held-out test of generalisation.

``recipe-train`` is what the shipped pretrained model was trained on; ``held-out`` is the
root its figures are measured on, with settings absent from training, so a figure on it is
about scans binpose has never seen rather than about memory:

- a bin size class held out (``golden_bin``: 470 x 364 x 170 mm, between the training
  classes in size, with a rim; never in a training scene as the scene's bin);
- a noisier scanner (random errors x 1.5);
- and, not new but different: a narrower distance range (the draw around 1200 mm +-20 %
  kept inside 900..1700 mm instead of 800..1800 mm) and another seed.

Both write real-like scans only (intensity maps, as a PhoXi writes them); the format's
left-handed and failed (``_bad``) annotations stay, so the loader is exercised as on real data.
"""

from __future__ import annotations

from typing import Any

__all__ = ["HELD_OUT_CLASS", "PRESETS"]

HELD_OUT_CLASS = "golden_bin"

TRAIN_CLASSES = (
    "grey_box",
    "small_white_basket",
    "large_wooden_box",
    "small_grey_basket",
    "carton",
)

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
}
"""Preset name -> :func:`simulate_dataset` settings (``noise_scale`` goes through
:meth:`ScannerModel.with_noise_scale`)."""
