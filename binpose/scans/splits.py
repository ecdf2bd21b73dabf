"""The papers' splits: every 5th entry of a training root is validation; test roots whole.

Order of operations (matching the reference training code): the split index ``i`` is the
entry's position in its root's sorted order over **all** scans of the root, real and
synthetic; ``real_only`` then drops synthetic scenes. A real scan therefore lands in the
same split whether or not ``real_only`` is set, so the real-only validation set is a
subset of the all-data one and no scan validates one experiment while it trains the
other. This is the reference training code's order of operations: it split
the full index by ``i % 5`` and then picked real entries by the synthetic flag. (The
paper's figures do not decide between the two orders: filtering first would give
481 - ceil(481 / 5) = 384 real training scans too, and splitting first gives about 384
with the exact count depending on where the real scans sit in the listing.)
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from binpose.errors import DataRootError
from binpose.scans.discovery import Discovery, ScanEntry, SkippedFile, discover

__all__ = ["SPLITS", "VAL_EVERY", "Splits", "make_splits", "split_of"]

VAL_EVERY = 5
SPLITS = ("train", "val", "test")


def split_of(i: int) -> str:
    """The split of entry ``i`` of a training root: ``"val"`` when ``i % 5 == 0``."""
    return "val" if i % VAL_EVERY == 0 else "train"


@dataclass
class Splits:
    """Entries per split (each entry's ``split`` is set) and what discovery skipped."""

    train: list[ScanEntry]
    val: list[ScanEntry]
    test: list[ScanEntry]
    real_only: bool = False
    skipped: list[SkippedFile] = field(default_factory=list)
    discoveries: list[Discovery] = field(default_factory=list)

    def sizes(self) -> dict[str, int]:
        return {"train": len(self.train), "val": len(self.val), "test": len(self.test)}

    def entries(self) -> list[ScanEntry]:
        """All entries: train and val in root order, then test."""
        train_val = sorted(self.train + self.val, key=lambda e: (self._root_rank(e.root), e.order))
        return train_val + list(self.test)

    def get(self, split: str) -> list[ScanEntry]:
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        return getattr(self, split)

    def _root_rank(self, root: Path) -> int:
        for i, d in enumerate(self.discoveries):
            if d.root == root:
                return i
        return len(self.discoveries)


def _as_roots(roots: str | Path | Iterable[str | Path]) -> list[Path]:
    if isinstance(roots, (str, Path)):
        return [Path(roots)]
    return [Path(r) for r in roots]


def make_splits(
    train_roots: str | Path | Sequence[str | Path],
    test_roots: str | Path | Sequence[str | Path] = (),
    real_only: bool = False,
    *,
    discoveries: dict[Path, Discovery] | None = None,
) -> Splits:
    """Split training roots by index (``i % 5 == 0`` -> val) and take test roots whole.

    Args:
        train_roots: one or more dataset roots (each split on its own, index restarting).
        test_roots: roots used whole as the test split.
        real_only: drop synthetic scenes after the split index is computed (see module doc).
        discoveries: already computed :func:`discover` results to reuse, by root.

    Raises:
        DataRootError: a missing root, or a root given both for training and testing.
    """
    train = _as_roots(train_roots)
    test = _as_roots(test_roots)
    both = {r.resolve() for r in train} & {r.resolve() for r in test}
    if both:
        raise DataRootError(f"{sorted(both)[0]}: given both as a training and a test root")
    cache = dict(discoveries or {})
    out = Splits(train=[], val=[], test=[], real_only=real_only)
    for role, roots in (("train", train), ("test", test)):
        for root in roots:
            d = cache.get(root) or discover(root)
            out.discoveries.append(d)
            out.skipped.extend(d.skipped)
            for e in d.entries:
                split = split_of(e.order) if role == "train" else "test"
                if real_only and e.synthetic:
                    continue
                out.get(split).append(e.with_split(split))
    return out
