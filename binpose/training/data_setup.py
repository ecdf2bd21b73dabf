"""From training roots to datasets: the paper's split, the cache, the input spec, labels.

One :class:`TrainingData` is built per ``binpose train`` call and shared by every head and
seed it trains: the scans are read and resized once (``binpose.data.ResizedScans``).
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from binpose.errors import DataRootError
from binpose.jsontypes import JsonDict
from binpose.scans.splits import make_splits

if TYPE_CHECKING:
    from binpose.data.augment import AugmentConfig
    from binpose.data.dataset import BinScanDataset, ResizedScans
    from binpose.data.spec import InputSpec
    from binpose.scans.discovery import ScanEntry

__all__ = ["MIN_T_STD_MM", "TrainingData", "data_fingerprint", "prepare_training_data"]

MIN_T_STD_MM = 1.0
"""Floor of the translation normalisation std (mm) so a constant axis cannot divide by 0."""


@dataclass
class TrainingData:
    """Everything the runs of one call share.

    Attributes:
        spec: the ``InputSpec`` (size, channels, training-split statistics).
        train_cache: ``ResizedScans`` of the training split.
        val_cache: ``ResizedScans`` of the validation split.
        t_mean: (3,) float64 mm, training-split mean translation.
        t_std: (3,) float64 mm, training-split std (floored at ``MIN_T_STD_MM``).
        fingerprint: short sha256 of the training and validation file list.
        summary: JSON-able description (roots, counts, real_only, skipped files).
    """

    spec: InputSpec
    train_cache: ResizedScans
    val_cache: ResizedScans
    t_mean: np.ndarray
    t_std: np.ndarray
    fingerprint: str
    summary: JsonDict

    def datasets(
        self, augment: AugmentConfig | None, seed: int
    ) -> tuple[BinScanDataset, BinScanDataset]:
        """``(train_ds, val_ds)`` over the shared caches; augmentation seeded by ``seed``."""
        from binpose.data import BinScanDataset

        train = BinScanDataset(self.train_cache, self.spec, augment=augment, seed=seed)
        val = BinScanDataset(self.val_cache, self.spec, augment=None, seed=seed)
        return train, val


def _file_record(path: Path | None, root: Path) -> str:
    if path is None:
        return "-"
    path = Path(path)
    try:
        rel = path.resolve().relative_to(root.resolve())
    except ValueError:
        rel = path
    try:
        st = path.stat()
        return f"{rel.as_posix()}:{st.st_size}:{st.st_mtime_ns}"
    except OSError:
        return f"{rel.as_posix()}:missing"


def data_fingerprint(entries: Sequence[ScanEntry]) -> str:
    """Short sha256 over the sorted (split, root name, relative path, size, mtime) records.

    Covers each entry's annotation, positions EXR and intensity PNG: a changed, added or
    removed file changes the fingerprint, moving the dataset folder does not.
    """
    records = []
    for e in entries:
        root = Path(e.root)
        files = (e.txt_path, e.positions_path, e.intensity_path)
        parts = "|".join(_file_record(f, root) for f in files)
        records.append(f"{e.split}|{root.name}|{parts}")
    h = hashlib.sha256("\n".join(sorted(records)).encode())
    return h.hexdigest()[:16]


def resolve_channels(channels: str, entries: Sequence[ScanEntry]) -> str:
    """``auto`` -> ``xyzin`` (XYZ, intensity, surface normals) when every scan has an
    intensity image, else ``xyzn``: the normals were worth up to 12 % of the error in the
    training-recipe benchmark (docs/benchmarks.md, "Training recipe")."""
    if channels != "auto":
        return channels
    return "xyzin" if all(e.intensity_path is not None for e in entries) else "xyzn"


def prepare_training_data(
    train_roots: Sequence[str | Path],
    *,
    width: int,
    height: int,
    channels: str = "auto",
    real_only: bool = False,
    progress: bool = True,
    spec: InputSpec | None = None,
) -> TrainingData:
    """Discover, split (``i % 5 == 0`` -> validation), cache and describe the training data.

    Args:
        train_roots: one or more dataset roots in the bin dataset's layout.
        width: network input width (px).
        height: network input height (px).
        channels: a key of ``CHANNEL_SETS`` or ``"auto"`` (xyzin when every scan has
            intensity, else xyzn).
        real_only: drop synthetic scenes (the paper's real-only experiment).
        progress: tqdm bars while reading the scans.
        spec: an ``InputSpec`` to keep (``--init``: the initial checkpoint's) instead of
            computing one: the caches are made with its size, channels and resize rule, and
            its normalisation statistics are used as they are.

    Raises:
        DataRootError: a missing root, no scans, or too few for a train/val split.
    """
    from binpose.data import ResizedScans, compute_spec

    if not train_roots:
        raise DataRootError("no training root given")
    splits = make_splits([Path(r) for r in train_roots], real_only=real_only)
    roots_txt = ", ".join(str(r) for r in train_roots)
    n_found = len(splits.train) + len(splits.val)
    if n_found == 0:
        what = "real (non-synthetic) annotated scans" if real_only else "annotated scans"
        hint = ""
        if splits.skipped:
            hint = f" ({len(splits.skipped)} files skipped, e.g. {splits.skipped[0].path}: "
            hint += f"{splits.skipped[0].reason})"
        raise DataRootError(
            f"{roots_txt}: no {what} found (expected <root>/<scene>/scan_NNN.txt with "
            f"scan_NNN_positions.exr){hint}"
        )
    if not splits.train or not splits.val:
        raise DataRootError(
            f"{roots_txt}: {n_found} scan(s) give {len(splits.train)} training and "
            f"{len(splits.val)} validation scans; training needs at least 2 scans "
            "(every 5th, from the first, validates)"
        )
    if spec is not None:
        train_cache = ResizedScans.for_spec(splits.train, spec, progress=progress)
        val_cache = ResizedScans.for_spec(splits.val, spec, progress=progress)
        channels = spec.channels
    else:
        channels = resolve_channels(channels, splits.train + splits.val)
        with_i = "i" in channels
        train_cache = ResizedScans.from_items(
            splits.train, width, height, with_intensity=with_i, progress=progress
        )
        val_cache = ResizedScans.from_items(
            splits.val, width, height, with_intensity=with_i, progress=progress
        )
        spec = compute_spec(train_cache, width, height, channels)
    t_mean = train_cache.t.mean(axis=0)
    t_std = np.maximum(train_cache.t.std(axis=0), MIN_T_STD_MM)
    entries = splits.train + splits.val
    summary = {
        "train_roots": [str(r) for r in train_roots],
        "real_only": bool(real_only),
        "n_train": len(splits.train),
        "n_val": len(splits.val),
        "n_synthetic_train": int(sum(e.synthetic for e in splits.train)),
        "n_skipped": len(splits.skipped),
        "channels": channels,
    }
    return TrainingData(
        spec=spec,
        train_cache=train_cache,
        val_cache=val_cache,
        t_mean=t_mean,
        t_std=t_std,
        fingerprint=data_fingerprint(entries),
        summary=summary,
    )
