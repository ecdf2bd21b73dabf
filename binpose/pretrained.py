"""The pretrained bin model shipped inside the package, and the name that selects it.

Wherever binpose takes a checkpoint (``binpose predict``, ``evaluate``, ``view
--checkpoint``, ``serve --checkpoint``, ``train --init``), the word ``pretrained`` names
the model in ``binpose/models/pretrained.pt``: trained on simulated scans with the measured
recipe (``docs/benchmarks.md``, "Training recipe"), described by its model card
``binpose/models/pretrained.md`` beside it.
"""

from __future__ import annotations

from pathlib import Path

from binpose.errors import CheckpointError

__all__ = [
    "PRETRAINED",
    "PRETRAINED_XYZN",
    "companion_path",
    "is_pretrained",
    "is_shipped_model",
    "pretrained_card",
    "pretrained_path",
    "resolve_checkpoint",
]

PRETRAINED = "pretrained"
"""The checkpoint name that selects the shipped model."""

_MODELS = Path(__file__).resolve().parent / "models"


def pretrained_path() -> Path:
    """Where the shipped model lies (``binpose/models/pretrained.pt``), present or not."""
    return _MODELS / "pretrained.pt"


PRETRAINED_XYZN = "pretrained-xyzn"
"""The name of the shipped positions-only companion (XYZ + normals, no intensity): the
model ``pretrained`` hands a scan without an intensity image to (PCD, PLY, ``.npy`` of XYZ,
as depth cameras write)."""


def companion_path() -> Path:
    """Where the positions-only companion lies (``binpose/models/pretrained-xyzn.pt``)."""
    return _MODELS / "pretrained-xyzn.pt"


def pretrained_card() -> Path:
    """The shipped model's card (``binpose/models/pretrained.md``)."""
    return _MODELS / "pretrained.md"


def is_shipped_model(path: str | Path) -> bool:
    """Whether the checkpoint file ``path`` is the shipped pretrained model."""
    try:
        return Path(path).resolve() == pretrained_path().resolve()
    except OSError:
        return False


def is_pretrained(ref: str | Path | None) -> bool:
    """Whether ``ref`` is the word ``pretrained`` (not a file of that name)."""
    return ref is not None and str(ref) == PRETRAINED


def resolve_checkpoint(ref: str | Path) -> Path:
    """The checkpoint file that ``ref`` names: the shipped model for ``pretrained``.

    The bare word always means the shipped model (``Path("./pretrained")`` normalises to
    it too): a file of that name is reached through its folder, e.g. ``$PWD/pretrained``.

    Raises:
        CheckpointError: ``pretrained`` and the shipped file is missing (naming the path).
    """
    if ref is not None and str(ref) == PRETRAINED_XYZN:
        path = companion_path()
        if not path.is_file():
            raise CheckpointError(f"{path}: the shipped positions-only model is missing")
        return path
    if is_pretrained(ref):
        path = pretrained_path()
        if not path.is_file():
            raise CheckpointError(
                f"{path}: the shipped pretrained model is missing (a broken install? "
                "reinstall binpose, or pass a checkpoint file)"
            )
        return path
    return Path(ref)
