"""The five datasets: hole rules, ζ, determinism and the shared rotations."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from synthetic.datasets import (
    DATASETS,
    check_holes,
    distance_to_holes_deg,
    sample_dataset,
    split_sizes,
    zeta_deg,
)
from synthetic.sampling import fibonacci_sphere

SMALL = {"train": 400, "val": 100, "test": 60}


def _scipy_angle_deg(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """All-pairs geodesic angles (len(A), len(B)) with scipy, the oracle."""
    a, b = Rotation.from_matrix(A), Rotation.from_matrix(B)
    return np.degrees(np.stack([(b.inv() * a[i]).magnitude() for i in range(len(a))]))


def test_split_sizes():
    assert split_sizes() == {"train": 8000, "val": 2000, "test": 1000}
    assert split_sizes(0.1) == {"train": 800, "val": 200, "test": 100}
    assert split_sizes(1e-6) == {"train": 1, "val": 1, "test": 1}
    with pytest.raises(ValueError):
        split_sizes(0)


def test_hole_centres_are_the_reference_ones():
    big = DATASETS["big-hole"]
    assert big.phi_deg == 50 and big.centres.shape == (1, 3, 3)
    np.testing.assert_allclose(big.centres[0] @ [1, 0, 0], [0, -1, 0], atol=1e-15)
    many = DATASETS["many-holes"]
    assert many.phi_deg == 15 and many.centres.shape == (20, 3, 3)
    np.testing.assert_allclose(many.centres[:, :, 0], fibonacci_sphere(20), atol=1e-14)


@pytest.mark.parametrize("name", ["big-hole", "many-holes"])
def test_hole_datasets_keep_train_and_val_outside_and_test_inside(name):
    spec = DATASETS[name]
    rot = sample_dataset(name, SMALL, seed=4)
    assert {k: len(v) for k, v in rot.items()} == SMALL
    # Brute force with scipy: distance of every sample to every centre.
    for split in ("train", "val"):
        assert _scipy_angle_deg(rot[split], spec.centres).min() >= spec.phi_deg
    assert (_scipy_angle_deg(rot["test"], spec.centres).min(1) < spec.phi_deg).all()
    summary = check_holes(rot, name)
    assert summary["min_train_distance_deg"] >= spec.phi_deg > summary["max_test_distance_deg"]


def test_check_holes_rejects_a_training_rotation_in_a_hole():
    rot = sample_dataset("big-hole", SMALL, seed=0)
    rot["train"] = np.concatenate([rot["train"], DATASETS["big-hole"].centres])
    with pytest.raises(ValueError, match=r"train rotation lies 0\.000° from a hole centre"):
        check_holes(rot, "big-hole")
    far = Rotation.from_euler("z", 90, degrees=True).as_matrix()[None]  # 180° from R0
    rot = {"train": far, "val": far, "test": sample_dataset("random", SMALL, seed=0)["test"]}
    with pytest.raises(ValueError, match=r"a test rotation lies .* outside φ = 50\.0°"):
        check_holes(rot, "big-hole")


def test_zeta_matches_brute_force():
    for name in ("random", "big-hole"):
        rot = sample_dataset(name, SMALL, seed=1)
        expected = np.median(_scipy_angle_deg(rot["test"], rot["train"]).min(1))
        assert zeta_deg(rot) == pytest.approx(expected, abs=1e-9)


def test_zeta_at_full_size_is_near_the_paper():
    # The paper: 6.3° (random) and 17.5° (big hole). Measured with seed 0: 6.23°, 16.26°.
    assert zeta_deg(sample_dataset("random", seed=0)) == pytest.approx(6.3, abs=0.3)
    big = zeta_deg(sample_dataset("big-hole", seed=0))
    assert 15.0 < big < 18.5
    assert big > 2 * zeta_deg(sample_dataset("random", seed=0))


def test_sampling_is_deterministic_and_seed_dependent():
    for name in ("random", "many-holes"):
        a, b = sample_dataset(name, SMALL, seed=7), sample_dataset(name, SMALL, seed=7)
        c = sample_dataset(name, SMALL, seed=8)
        for split in a:
            np.testing.assert_array_equal(a[split], b[split])
            assert not np.allclose(a[split], c[split])


def test_textured_and_monochrome_reuse_the_random_rotations():
    ref = sample_dataset("random", SMALL, seed=3)
    for name in ("textured", "monochrome"):
        got = sample_dataset(name, SMALL, seed=3)
        for split in ref:
            np.testing.assert_array_equal(got[split], ref[split])
    assert DATASETS["textured"].texture == "strong"
    assert DATASETS["monochrome"].texture == "monochrome"
    # A scaled random set is a prefix of the bigger one (one generator per split).
    big = sample_dataset("random", {k: 2 * v for k, v in SMALL.items()}, seed=3)
    for split in ref:
        np.testing.assert_array_equal(big[split][: SMALL[split]], ref[split])


def test_haar_sampler_option_and_bad_arguments():
    rot = sample_dataset("random", SMALL, seed=0, sampler="haar")
    assert not np.allclose(rot["train"], sample_dataset("random", SMALL, seed=0)["train"])
    with pytest.raises(ValueError, match="unknown sampler"):
        sample_dataset("random", SMALL, sampler="sobol")
    with pytest.raises(ValueError, match="unknown dataset"):
        sample_dataset("tiny", SMALL)
    with pytest.raises(ValueError, match="positive size"):
        sample_dataset("random", {"train": 3})
    with pytest.raises(ValueError, match="filled only"):
        sample_dataset("big-hole", {"train": 10, "val": 10, "test": 1000}, max_draws=4096)


def test_distance_to_holes():
    c = DATASETS["many-holes"].centres
    np.testing.assert_allclose(distance_to_holes_deg(c, c), 0.0, atol=1e-6)
