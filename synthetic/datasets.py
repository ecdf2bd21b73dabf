"""The five datasets of the benchmark: their rotations, hole rules and difficulty ζ.

=========== ============ ================================================================
name        texture      rotations
=========== ============ ================================================================
random      voronoi      every split from the sampler (the paper's Euler sampler)
big-hole    voronoi      test = samples within φ = 50° of R0, the shortest-arc rotation
                         taking (1, 0, 0) to (0, -1, 0); train/val = all others
many-holes  voronoi      test = samples within φ = 15° of any of 20 centres, the
                         shortest-arc rotations taking (1, 0, 0) to the 20 Fibonacci points
textured    strong       exactly the ``random`` set's rotations (same seed and sizes)
monochrome  monochrome   exactly the ``random`` set's rotations (same seed and sizes)
=========== ============ ================================================================

Sampling is deterministic for a seed. ``random`` draws each split from its own generator
(``default_rng([seed, split])``), so a scaled set is a prefix of the full one. The hole
sets follow the reference's rule with one generator: samples are drawn one after another;
one within φ of a centre goes to test while test is not full (else it is dropped), any
other to train, then validation, until every split is full.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from synthetic.sampling import (
    fibonacci_sphere,
    geodesic_deg,
    nearest_rotation_deg,
    sample_euler_xyz,
    sample_haar,
    shortest_arc_rotmat,
)

__all__ = [
    "DATASETS",
    "DEFAULT_SIZES",
    "PAPER_ZETA_DEG",
    "SAMPLERS",
    "SPLITS",
    "DatasetSpec",
    "check_holes",
    "distance_to_holes_deg",
    "get_dataset",
    "sample_dataset",
    "split_sizes",
    "zeta_deg",
]

SPLITS = ("train", "val", "test")
DEFAULT_SIZES = {"train": 8000, "val": 2000, "test": 1000}
SAMPLERS = ("euler", "haar")
#: The paper's median distance to the training set per dataset, degrees.
PAPER_ZETA_DEG = {
    "random": 6.3,
    "big-hole": 17.5,
    "many-holes": 17.5,
    "textured": 6.3,
    "monochrome": 6.3,
}

_X = np.array([1.0, 0.0, 0.0])


@dataclass(frozen=True)
class DatasetSpec:
    """One dataset's definition.

    Attributes:
        name: the CLI name (``random``, ``big-hole``, ...).
        texture: texture style of its images.
        centres: (K, 3, 3) float64 hole centres, or None for no hole.
        phi_deg: hole radius φ in degrees (geodesic), or None.
        rotations_of: the dataset whose rotations it uses (itself, or ``random``).
    """

    name: str
    texture: str
    centres: np.ndarray | None = None
    phi_deg: float | None = None
    rotations_of: str | None = None

    @property
    def rotation_source(self) -> str:
        """Name of the dataset whose sampling rule gives this one's rotations."""
        return self.rotations_of or self.name


def _big_hole_centres() -> np.ndarray:
    return shortest_arc_rotmat(_X, np.array([0.0, -1.0, 0.0]))[None]


def _many_holes_centres() -> np.ndarray:
    return shortest_arc_rotmat(_X[None], fibonacci_sphere(20))


DATASETS: dict[str, DatasetSpec] = {
    "random": DatasetSpec("random", "voronoi"),
    "big-hole": DatasetSpec("big-hole", "voronoi", _big_hole_centres(), 50.0),
    "many-holes": DatasetSpec("many-holes", "voronoi", _many_holes_centres(), 15.0),
    "textured": DatasetSpec("textured", "strong", rotations_of="random"),
    "monochrome": DatasetSpec("monochrome", "monochrome", rotations_of="random"),
}


def get_dataset(name: str) -> DatasetSpec:
    """The :class:`DatasetSpec` called ``name``; ValueError naming the choices otherwise."""
    try:
        return DATASETS[name]
    except KeyError:
        raise ValueError(f"unknown dataset {name!r}; choose one of {sorted(DATASETS)}") from None


def split_sizes(scale: float = 1.0) -> dict[str, int]:
    """Split sizes: 8000 / 2000 / 1000 times ``scale`` (rounded, at least 1 each)."""
    if not scale > 0:
        raise ValueError(f"scale must be positive, got {scale}")
    return {k: max(1, round(v * scale)) for k, v in DEFAULT_SIZES.items()}


def _sampler(name: str):
    if name == "euler":
        return sample_euler_xyz
    if name == "haar":
        return sample_haar
    raise ValueError(f"unknown sampler {name!r}; choose one of {SAMPLERS}")


def distance_to_holes_deg(R: np.ndarray, centres: np.ndarray) -> np.ndarray:
    """Geodesic angle from each rotation to its nearest hole centre.

    Args:
        R: (N, 3, 3) rotations.
        centres: (K, 3, 3) hole centres.

    Returns:
        (N,) float64 degrees.
    """
    R = np.asarray(R, dtype=np.float64).reshape(-1, 3, 3)
    return geodesic_deg(R[:, None], np.asarray(centres)[None]).min(axis=1)


def sample_dataset(
    spec: DatasetSpec | str,
    sizes: dict[str, int] | None = None,
    seed: int = 0,
    sampler: str = "euler",
    max_draws: int = 50_000_000,
) -> dict[str, np.ndarray]:
    """The rotations of every split of a dataset.

    Args:
        spec: the dataset (or its name).
        sizes: split sizes (default :data:`DEFAULT_SIZES`).
        seed: the seed; the same seed, sizes and sampler give the same rotations.
        sampler: ``"euler"`` (the paper's) or ``"haar"`` (uniform on SO(3)).
        max_draws: stop with a ValueError if the hole rule has not filled the splits
            after this many draws (a hole too small for the requested test size).

    Returns:
        ``{"train": (N_train, 3, 3), "val": ..., "test": ...}`` float64 object -> world
        rotations.
    """
    spec = get_dataset(spec) if isinstance(spec, str) else spec
    sizes = dict(DEFAULT_SIZES if sizes is None else sizes)
    if set(sizes) != set(SPLITS) or any(int(v) < 1 for v in sizes.values()):
        raise ValueError(f"sizes must give a positive size for each of {SPLITS}, got {sizes}")
    draw = _sampler(sampler)
    source = get_dataset(spec.rotation_source)
    if source.centres is None:
        return {
            split: draw(np.random.default_rng([seed, i]), int(sizes[split]))
            for i, split in enumerate(SPLITS)
        }

    assert source.phi_deg is not None
    rng = np.random.default_rng([seed, 100])
    chunks: dict[str, list[np.ndarray]] = {s: [] for s in SPLITS}
    left = {s: int(sizes[s]) for s in SPLITS}
    drawn = 0
    while any(left.values()):
        if drawn >= max_draws:
            raise ValueError(
                f"{spec.name}: the hole rule filled only "
                f"{ {s: sizes[s] - left[s] for s in SPLITS} } of {sizes} in {drawn} draws"
            )
        R = draw(rng, 4096)
        drawn += len(R)
        inside = distance_to_holes_deg(R, source.centres) < source.phi_deg
        # Take the chunk's samples in order: the first `left["test"]` inside ones to test,
        # the first outside ones to train, the next outside ones to validation.
        take_test = np.flatnonzero(inside)[: left["test"]]
        outside = np.flatnonzero(~inside)
        take_train = outside[: left["train"]]
        take_val = outside[left["train"] : left["train"] + left["val"]]
        for split, take in (("test", take_test), ("train", take_train), ("val", take_val)):
            chunks[split].append(R[take])
            left[split] -= len(take)
    return {s: np.concatenate(chunks[s]) for s in SPLITS}


def check_holes(rotations: dict[str, np.ndarray], spec: DatasetSpec | str) -> dict[str, float]:
    """Check the hole property: no train/val rotation within φ, every test one inside.

    Args:
        rotations: split -> (N, 3, 3) rotations.
        spec: the dataset (or its name).

    Returns:
        ``{"min_train_distance_deg", "min_val_distance_deg", "max_test_distance_deg"}``
        (empty for a dataset without holes).

    Raises:
        ValueError: naming the split and the offending distance when the property fails.
    """
    spec = get_dataset(spec) if isinstance(spec, str) else spec
    source = get_dataset(spec.rotation_source)
    if source.centres is None:
        return {}
    assert source.phi_deg is not None
    d = {s: distance_to_holes_deg(rotations[s], source.centres) for s in SPLITS}
    out = {
        "min_train_distance_deg": float(d["train"].min()),
        "min_val_distance_deg": float(d["val"].min()),
        "max_test_distance_deg": float(d["test"].max()),
    }
    for split in ("train", "val"):
        if d[split].min() < source.phi_deg:
            raise ValueError(
                f"{spec.name}: a {split} rotation lies {d[split].min():.3f}° from a hole "
                f"centre, inside φ = {source.phi_deg}°"
            )
    if d["test"].max() >= source.phi_deg:
        raise ValueError(
            f"{spec.name}: a test rotation lies {d['test'].max():.3f}° from every hole "
            f"centre, outside φ = {source.phi_deg}°"
        )
    return out


def zeta_deg(rotations: dict[str, np.ndarray]) -> float:
    """ζ: the median over the test set of the geodesic angle to the nearest training rotation.

    Args:
        rotations: split -> (N, 3, 3) rotations (``train`` and ``test`` are used).

    Returns:
        ζ in degrees (float64 arithmetic, exact nearest neighbours).
    """
    dist, _ = nearest_rotation_deg(rotations["test"], rotations["train"])
    return float(np.median(dist))
