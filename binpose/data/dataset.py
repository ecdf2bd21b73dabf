"""The torch Dataset of annotated scans, with resized arrays cached in memory.

Reading a 2064 x 1544 positions EXR and resizing it takes far longer than a training step
on the resized input, so every scan is read and resized **once**, at construction, into
one contiguous array per field (:class:`ResizedScans`); an epoch then only augments and
normalises small arrays. Memory: ``N * H * W * (12 + 1 [+ 4])`` bytes, e.g. about 1.8 GB
for 672 scans at 516 x 386 with XYZ (the 4-times downscale), 0.45 GB at 258 x 193.
Contiguous numpy arrays (not a list of Python objects) also stay shared, page for page,
with forked DataLoader workers.

Per-sample randomness: sample ``i`` of epoch ``e`` draws from
``numpy.random.default_rng([seed, e, i])``, so a run is reproducible whatever the number
of DataLoader workers and whichever worker gets the sample. :meth:`BinScanDataset.set_epoch`
writes the epoch into a shared-memory tensor, so it reaches running workers too
(``persistent_workers=True`` included).
"""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, TypeAlias

import numpy as np
import torch
from torch.utils.data import Dataset

from binpose.data.augment import AugmentConfig, augment_sample
from binpose.data.labels import make_label
from binpose.data.normalise import ChannelStats
from binpose.data.prepare import points_to_input, resize_scan
from binpose.data.resize import DEFAULT_RULE, ResizedPoints, ResizeRule
from binpose.data.spec import CHANNEL_SETS, InputSpec
from binpose.errors import ScanFormatError
from binpose.scans import read_scan
from binpose.scans.types import Scan

if TYPE_CHECKING:
    from binpose.scans.discovery import ScanEntry

    ScanItem: TypeAlias = Scan | str | os.PathLike[str] | ScanEntry
    """What :func:`load_item` reads: a scan, an annotation/EXR path or a scan entry."""

__all__ = ["BinScanDataset", "ResizedScans", "compute_spec", "load_item"]

AUTO_PROGRESS_MIN = 16
"""With ``progress=None`` a bar is shown when at least this many scans are cached."""


def load_item(item: ScanItem) -> Scan:
    """A :class:`~binpose.scans.Scan` from a Scan, an annotation/EXR path, or a scan entry.

    Args:
        item: a ``Scan`` (returned as is); a ``str``/``os.PathLike`` to ``scan_NNN.txt`` or
            ``scan_NNN_positions.exr``; or an object with a ``txt_path`` attribute (a
            :class:`binpose.scans.discovery.ScanEntry`).

    Raises:
        ScanFormatError: the file cannot be read (from :func:`binpose.scans.read_scan`).
        ValueError: an item of another type.
    """
    if isinstance(item, Scan):
        return item
    if isinstance(item, str | os.PathLike):
        path = Path(item)
    elif hasattr(item, "txt_path"):
        path = Path(item.txt_path)
    else:
        raise ValueError(
            "dataset items must be Scans, annotation paths or scan entries, "
            f"got {type(item).__name__}"
        )

    return read_scan(path)


@dataclass
class ResizedScans:
    """Annotated scans resized to one size, with their canonical labels, in memory.

    Attributes:
        xyz: (N, H, W, 3) float32 camera-frame points, mm; 0 where invalid.
        valid: (N, H, W) bool.
        intensity: (N, H, W) float32 in [0, 1], or None when not cached.
        R: (N, 3, 3) float64 canonical ``R_cam_bin``.
        t: (N, 3) float64 ``t_cam_bin`` in mm.
        paths: the N scans' annotation paths.
        synthetic: (N,) bool.
        rule: the :class:`~binpose.data.ResizeRule` the scans were resized by.
    """

    xyz: np.ndarray
    valid: np.ndarray
    intensity: np.ndarray | None
    R: np.ndarray
    t: np.ndarray
    paths: list[Path]
    synthetic: np.ndarray
    rule: ResizeRule

    def __len__(self) -> int:
        return int(self.xyz.shape[0])

    @property
    def width(self) -> int:
        return int(self.xyz.shape[2])

    @property
    def height(self) -> int:
        return int(self.xyz.shape[1])

    def points(self, i: int) -> ResizedPoints:
        """Sample ``i`` as :class:`ResizedPoints` (views into the cache: do not modify)."""
        return ResizedPoints(
            self.xyz[i], self.valid[i], None if self.intensity is None else self.intensity[i]
        )

    @classmethod
    def from_items(
        cls,
        items: Sequence[ScanItem],
        width: int,
        height: int,
        *,
        with_intensity: bool = False,
        rule: ResizeRule | None = None,
        progress: bool | None = None,
        workers: int | None = None,
    ) -> ResizedScans:
        """Read (when needed), resize and label every item once.

        Args:
            items: Scans, annotation paths or scan entries (see :func:`load_item`); each
                must be annotated.
            width: target width in pixels.
            height: target height in pixels.
            with_intensity: cache the intensity too (needed for ``"xyzi"`` inputs).
            rule: the :class:`~binpose.data.ResizeRule`; None: the default one.
            progress: tqdm bar; None shows it from AUTO_PROGRESS_MIN scans on.
            workers: reader threads (OpenCV decodes and resizes without the GIL);
                None = min(4, CPU count), 0 or 1 = in this thread.

        Raises:
            ScanFormatError: a file cannot be read, a scan has no annotation, or lacks the
                intensity asked for (the message names the file).
            ValueError: no items.
        """
        items = list(items)
        n = len(items)
        if n == 0:
            raise ValueError("ResizedScans.from_items needs at least one item, got none")
        rule = DEFAULT_RULE if rule is None else rule
        xyz = np.zeros((n, height, width, 3), np.float32)
        valid = np.zeros((n, height, width), bool)
        intensity = np.zeros((n, height, width), np.float32) if with_intensity else None
        R = np.zeros((n, 3, 3), np.float64)
        t = np.zeros((n, 3), np.float64)
        synthetic = np.zeros(n, bool)
        paths: list[Path] = [Path()] * n

        def work(i: int) -> int:
            scan = load_item(items[i])
            R[i], t[i] = make_label(scan)
            pts = resize_scan(scan, width, height, with_intensity=with_intensity, rule=rule)
            xyz[i], valid[i] = pts.xyz, pts.valid
            if intensity is not None:
                intensity[i] = pts.intensity
            synthetic[i] = scan.synthetic
            paths[i] = Path(scan.path)
            return i

        if workers is None:
            workers = min(4, os.cpu_count() or 1)
        show = progress if progress is not None else n >= AUTO_PROGRESS_MIN
        from tqdm.auto import tqdm

        with tqdm(total=n, desc="caching scans", unit="scan", disable=not show) as bar:
            if workers <= 1 or n == 1:
                for i in range(n):
                    work(i)
                    bar.update()
            else:
                with ThreadPoolExecutor(max_workers=workers) as pool:
                    for _ in pool.map(work, range(n)):
                        bar.update()
        return cls(xyz, valid, intensity, R, t, paths, synthetic, rule)

    @classmethod
    def for_spec(
        cls,
        items: Sequence[ScanItem],
        spec: InputSpec,
        *,
        progress: bool | None = None,
        workers: int | None = None,
    ) -> ResizedScans:
        """:meth:`from_items` with the size, channels and resize rule of ``spec``."""
        return cls.from_items(
            items,
            spec.width,
            spec.height,
            with_intensity=spec.uses_intensity,
            rule=spec.resize_rule,
            progress=progress,
            workers=workers,
        )

    def check_matches(self, spec: InputSpec) -> None:
        """Raise ValueError unless this cache was made the way ``spec`` prescribes."""
        if (self.width, self.height) != (spec.width, spec.height):
            raise ValueError(
                f"cached scans are {self.width}x{self.height} but the spec is "
                f"{spec.width}x{spec.height}"
            )
        if self.rule != spec.resize_rule:
            raise ValueError(
                f"cached scans were resized with {self.rule}, the spec asks for {spec.resize_rule}"
            )
        if spec.uses_intensity and self.intensity is None:
            raise ValueError(
                f"the spec's channels {spec.channels!r} need intensity but the cache holds none"
            )

    def channel_stats(self, channels: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Per-channel (mean, std) over the valid pixels of every cached scan."""
        stats = ChannelStats(channels)
        for i in range(len(self)):
            stats.update(self.points(i))
        return stats.result()


def compute_spec(
    train_items: Sequence[ScanItem] | ResizedScans,
    width: int,
    height: int,
    channels: str = "xyz",
    *,
    rule: ResizeRule | None = None,
    progress: bool | None = None,
    workers: int | None = None,
) -> InputSpec:
    """An :class:`InputSpec` with normalisation statistics of the training split.

    Args:
        train_items: the training scans (Scans, annotation paths or scan entries), or a
            :class:`ResizedScans` already cached at this size (no file is read again; pass
            the same cache to :class:`BinScanDataset`).
        width: network input width in pixels.
        height: network input height in pixels.
        channels: a key of ``CHANNEL_SETS`` (``"xyz"``, ``"xyzi"``, ``"xyzn"``, ``"xyzin"``).
        rule: the :class:`~binpose.data.ResizeRule`; None: the default one.
        progress: tqdm bar while caching (None: automatic).
        workers: reader threads (see :meth:`ResizedScans.from_items`).

    Returns:
        The spec, mean/std over the valid pixels of the resized training scans.
    """
    # Validate the parameters first (cheap), with placeholder statistics.
    if not isinstance(channels, str) or channels not in CHANNEL_SETS:
        raise ValueError(f"channels must be one of {sorted(CHANNEL_SETS)}, got {channels!r}")
    n = len(CHANNEL_SETS[channels])
    probe = InputSpec(width, height, channels, (0.0,) * n, (1.0,) * n)
    if rule is not None:
        probe = probe.with_resize_rule(rule)
    if isinstance(train_items, ResizedScans):
        cache = train_items
        cache.check_matches(probe)
    else:
        cache = ResizedScans.for_spec(train_items, probe, progress=progress, workers=workers)
    mean, std = cache.channel_stats(channels)
    return dataclasses.replace(probe, mean=mean, std=std)


class BinScanDataset(Dataset):
    """Annotated scans as network inputs and canonical labels, for training and evaluation.

    Without augmentation ``ds[i]["input"]`` equals ``prepare_input(scan_i, spec)`` exactly:
    both run :func:`binpose.data.scan_to_points` then :func:`binpose.data.points_to_input`.

    Args:
        items: Scans, annotation paths, scan entries (see :func:`load_item`), or a
            :class:`ResizedScans` cache made for this spec's size and resize rule.
        spec: the :class:`InputSpec` (size, channels, statistics).
        augment: an :class:`AugmentConfig` for training, or None (evaluation).
        seed: base seed of the augmentation.
        progress: tqdm bar while caching (None: automatic).
        workers: reader threads while caching.

    Items:
        ``{"input": (C, H, W) float32 tensor, "R": (3, 3) float32 canonical R_cam_bin,
        "t": (3,) float32 t_cam_bin in mm, "index": int}``.
    """

    def __init__(
        self,
        items: Sequence[ScanItem] | ResizedScans,
        spec: InputSpec,
        augment: AugmentConfig | None = None,
        seed: int = 0,
        *,
        progress: bool | None = None,
        workers: int | None = None,
    ) -> None:
        if not isinstance(spec, InputSpec):
            raise ValueError(f"spec must be an InputSpec, got {type(spec).__name__}")
        if augment is not None and not isinstance(augment, AugmentConfig):
            raise ValueError(f"augment must be an AugmentConfig or None, got {augment!r}")
        if isinstance(items, ResizedScans):
            items.check_matches(spec)
            self.cache = items
        else:
            self.cache = ResizedScans.for_spec(items, spec, progress=progress, workers=workers)
        self.spec = spec
        self.augment = augment if augment is not None and augment.enabled else None
        self.seed = int(seed)
        self._epoch = torch.zeros(1, dtype=torch.int64).share_memory_()

    def __len__(self) -> int:
        return len(self.cache)

    @property
    def epoch(self) -> int:
        return int(self._epoch[0])

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation draws of ``epoch`` (call before each epoch)."""
        self._epoch[0] = int(epoch)

    @property
    def paths(self) -> list[Path]:
        """Annotation path of each sample, in order."""
        return self.cache.paths

    def label(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """The un-augmented canonical label ``(R (3, 3) float64, t (3,) float64 mm)``."""
        return self.cache.R[index].copy(), self.cache.t[index].copy()

    def rng(self, index: int, epoch: int | None = None) -> np.random.Generator:
        """The generator sample ``index`` draws from in ``epoch`` (default: the current)."""
        e = self.epoch if epoch is None else int(epoch)
        return np.random.default_rng([self.seed, e, int(index)])

    def __getitem__(self, index: int) -> dict[str, torch.Tensor | int]:
        n = len(self)
        i = int(index)
        if i < 0:
            i += n
        if not 0 <= i < n:
            raise IndexError(f"index {index} out of range for a dataset of {n} scans")
        xyz, valid, intensity = self.cache.points(i)
        R, t = self.cache.R[i], self.cache.t[i]
        if self.augment is not None:
            sample = augment_sample(xyz, valid, intensity, R, t, self.rng(i), self.augment)
            xyz, valid, intensity, R, t = sample
        try:
            x = points_to_input(xyz, valid, intensity, self.spec)
        except ValueError as exc:  # pragma: no cover - the cache was checked against spec
            raise ScanFormatError(self.cache.paths[i], str(exc)) from exc
        return {
            "input": torch.from_numpy(x),
            "R": torch.from_numpy(np.asarray(R, np.float32)),
            "t": torch.from_numpy(np.asarray(t, np.float32)),
            "index": i,
        }
