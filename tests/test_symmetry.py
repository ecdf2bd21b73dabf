"""binpose.symmetry: groups acting on the right, the det fix and the bin canonicalisation."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from binpose.symmetry import (
    BIN_SYMMETRY,
    NO_SYMMETRY,
    SymmetryGroup,
    canonicalize_bin_rotation,
    cyclic_z,
    det_fix,
)

RZ180 = np.diag([-1.0, -1.0, 1.0])


def test_bin_group_is_identity_and_rz180_exactly():
    assert BIN_SYMMETRY.name == "c2z" and len(BIN_SYMMETRY) == 2
    assert np.array_equal(BIN_SYMMETRY.elements, np.stack([np.eye(3), RZ180]))
    assert len(NO_SYMMETRY) == 1 and NO_SYMMETRY.name == "none"


@pytest.mark.parametrize("n", [1, 2, 3, 4, 6, 8, 12])
def test_cyclic_groups_are_groups_of_z_turns(n):
    G = cyclic_z(n)
    assert len(G) == n and G.name == ("none" if n == 1 else f"c{n}z")
    for k, S in enumerate(G.elements):
        expected = Rotation.from_euler("z", 360.0 * k / n, degrees=True).as_matrix()
        np.testing.assert_allclose(S, expected, atol=1e-12)
        assert S[2, 2] == 1.0  # z axis is fixed


def test_square_bin_quarter_turns_are_exact():
    G = cyclic_z(4)
    assert np.array_equal(G.elements[1], np.array([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]]))
    assert np.array_equal(G.elements[2], RZ180)


def test_group_validation():
    with pytest.raises(ValueError, match="identity"):
        SymmetryGroup("x", np.stack([RZ180, np.eye(3)]))
    with pytest.raises(ValueError, match="proper rotation"):
        SymmetryGroup("x", np.stack([np.eye(3), np.diag([1.0, 1, -1])]))
    with pytest.raises(ValueError, match="not a group"):
        SymmetryGroup("x", cyclic_z(4).elements[:3])  # {0, 90, 180}: 90 + 180 missing
    with pytest.raises(ValueError, match=r"\(K, 3, 3\)"):
        SymmetryGroup("x", np.eye(3))
    with pytest.raises(ValueError, match="integer"):
        cyclic_z(0)


def test_elements_are_read_only_and_not_aliased():
    els = np.stack([np.eye(3), RZ180])
    G = SymmetryGroup("c2z", els)
    els[1] = np.eye(3)
    assert np.array_equal(G.elements[1], RZ180)
    with pytest.raises(ValueError):
        G.elements[0, 0, 0] = 2.0


def test_equality_hash_and_dataclass_default():
    assert cyclic_z(2) == BIN_SYMMETRY and cyclic_z(4) != BIN_SYMMETRY
    assert BIN_SYMMETRY != "c2z"
    assert len({BIN_SYMMETRY, cyclic_z(2), NO_SYMMETRY}) == 2

    @dataclasses.dataclass
    class Uses:
        symmetry: SymmetryGroup = BIN_SYMMETRY

    assert Uses().symmetry is BIN_SYMMETRY


def test_dict_round_trip_through_json():
    for G in (BIN_SYMMETRY, cyclic_z(4), NO_SYMMETRY, cyclic_z(8)):
        back = SymmetryGroup.from_dict(json.loads(json.dumps(G.to_dict())))
        assert back == G
    with pytest.raises(ValueError, match="'name' and 'elements'"):
        SymmetryGroup.from_dict({"name": "c2z"})
    with pytest.raises(ValueError, match="not numeric"):
        SymmetryGroup.from_dict({"name": "c2z", "elements": [["a"]]})


def test_equivalents_act_on_the_right():
    R = Rotation.random(5, random_state=1).as_matrix()
    eq = BIN_SYMMETRY.equivalents(R)
    assert eq.shape == (5, 2, 3, 3)
    np.testing.assert_allclose(eq[:, 0], R)
    np.testing.assert_allclose(eq[:, 1], R @ RZ180)
    np.testing.assert_allclose(eq[:, 1, :, :2], -R[:, :, :2])  # columns 0 and 1 negated
    assert BIN_SYMMETRY.equivalents(np.eye(3, dtype=np.float32)).dtype == np.float32
    assert BIN_SYMMETRY.equivalents(np.eye(3, dtype=int)).dtype == np.float64


def test_det_fix_negates_the_y_column_of_left_handed_annotations():
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=2).as_matrix() @ np.diag([1.0, -1.0, 1.0])
    T[:3, 3] = [10.0, -20.0, 1500.0]
    fixed, did = det_fix(T)
    assert did and np.linalg.det(fixed[:3, :3]) == pytest.approx(1.0)
    np.testing.assert_allclose(fixed[:3, 1], -T[:3, 1])
    np.testing.assert_allclose(fixed[:, [0, 2, 3]], T[:, [0, 2, 3]])
    again, did2 = det_fix(fixed)
    assert not did2 and np.array_equal(again, fixed)
    with pytest.raises(ValueError, match=r"\(4, 4\)"):
        det_fix(np.eye(3))


def test_canonicalisation_maps_both_equivalents_to_one():
    R = Rotation.random(500, random_state=3).as_matrix()
    a = canonicalize_bin_rotation(R)
    b = canonicalize_bin_rotation(R @ RZ180)
    np.testing.assert_allclose(a, b, atol=0)
    assert (a[:, 0, 1] >= 0).all()
    np.testing.assert_allclose(canonicalize_bin_rotation(a), a)  # idempotent
    # each result is R or R @ Rz(180), never anything else
    same = np.isclose(a, R).all(axis=(1, 2)) | np.isclose(a, R @ RZ180).all(axis=(1, 2))
    assert same.all()
    # the paper's rule: flip exactly when R[0, 1] < 0
    flipped = ~np.isclose(a, R).all(axis=(1, 2))
    assert np.array_equal(flipped, R[:, 0, 1] < 0)


def test_canonicalisation_single_matrix_and_ties():
    R = Rotation.from_euler("z", 30, degrees=True).as_matrix()  # R[0, 1] = -0.5 -> flip
    np.testing.assert_allclose(canonicalize_bin_rotation(R), R @ RZ180)
    assert canonicalize_bin_rotation(R).shape == (3, 3)
    # R[0, 1] == 0 exactly: the tie-break still maps I and Rz(180) to one representative
    assert np.array_equal(canonicalize_bin_rotation(RZ180), np.eye(3))
    assert np.array_equal(canonicalize_bin_rotation(np.eye(3)), np.eye(3))
    Rx90 = np.array([[1.0, 0, 0], [0, 0, -1], [0, 1, 0]])
    assert np.array_equal(canonicalize_bin_rotation(Rx90 @ RZ180), Rx90)
    with pytest.raises(ValueError, match=r"\(\.\.\., 3, 3\)"):
        canonicalize_bin_rotation(np.eye(4))
