"""The papers' splits: every 5th entry of a training root is validation; test roots whole.

Order of operations (the reference's dataset code, 3Drot): ``real_only`` first drops the
synthetic scenes, then the split index ``i`` is the entry's position among the entries
that are left, in the root's sorted order. The reference's 481 real scans therefore give
exactly 481 - ceil(481 / 5) = 384 training and 97 validation scans. Without
``real_only`` the index runs over all scans of the root, real and synthetic.

A consequence: a real scan can validate the real-only experiment and train the all-data
one (and the other way round), since its index differs between the two. Compare the two
experiments' figures as the paper does (each on its own test set), not scan by scan.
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
        real_only: drop synthetic scenes, then split the real scans by their position among
            the real ones (the reference's order; see the module docstring).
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
            # real_only filters first, then the index counts the entries left (the
            # reference's order); otherwise it is the entry's order over the whole root
            kept = [e for e in d.entries if not (real_only and e.synthetic)]
            for k, e in enumerate(kept):
                i = k if real_only else e.order
                split = split_of(i) if role == "train" else "test"
                out.get(split).append(e.with_split(split))
    return out
