"""ResizeRule: the resize settings as one validated object, held by InputSpec.

The checkpoint format does not change: an InputSpec still writes and reads the flat keys
``resize``, ``min_valid_fraction`` and ``max_depth_spread_mm`` (the shipped model stores
them), and every resizing function gives the same arrays through the rule as through the
flat keyword arguments.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from binpose.data import (
    InputSpec,
    ResizedScans,
    ResizeRule,
    compute_normalisation,
    resize_points,
    resize_scan,
    scan_to_points,
)
from binpose.scans import scan_from_arrays

SPEC_KEYS = [
    "version",
    "width",
    "height",
    "channels",
    "mean",
    "std",
    "resize",
    "min_valid_fraction",
    "max_depth_spread_mm",
]


def ramp_cloud(h: int = 24, w: int = 32, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A sloped surface with a depth step and holes: every branch of the area resize."""
    rng = np.random.default_rng(seed)
    v, u = np.mgrid[0:h, 0:w].astype(np.float32)
    z = 1000.0 + 3.0 * u + np.where(u > w // 2, 120.0, 0.0) + rng.normal(0, 1, (h, w))
    xyz = np.stack([(u - w / 2) * z / 500.0, (v - h / 2) * z / 500.0, z], -1).astype(np.float32)
    valid = rng.random((h, w)) > 0.3
    xyz[~valid] = 0.0
    return xyz, valid


def test_defaults_are_the_documented_ones():
    rule = ResizeRule()
    assert (rule.method, rule.min_valid_fraction, rule.max_depth_spread_mm) == (
        "area",
        0.5,
        10.0,
    )
    spec = InputSpec(8, 6, "xyz", (0.0, 0.0, 1.0), (1.0, 1.0, 1.0))
    assert spec.resize_rule == rule


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"method": "bilinear"}, "method"),
        ({"min_valid_fraction": 0.0}, "min_valid_fraction"),
        ({"min_valid_fraction": 1.5}, "min_valid_fraction"),
        ({"min_valid_fraction": float("nan")}, "min_valid_fraction"),
        ({"max_depth_spread_mm": 0.0}, "max_depth_spread_mm"),
        ({"max_depth_spread_mm": -1.0}, "max_depth_spread_mm"),
        ({"max_depth_spread_mm": float("nan")}, "max_depth_spread_mm"),
    ],
)
def test_the_rule_is_checked_where_it_is_built(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ResizeRule(**kwargs)


def test_the_rule_normalises_numbers_and_is_frozen():
    rule = ResizeRule("nearest", 1, 7)
    assert isinstance(rule.min_valid_fraction, float) and rule.min_valid_fraction == 1.0
    assert isinstance(rule.max_depth_spread_mm, float) and rule.max_depth_spread_mm == 7.0
    assert ResizeRule(max_depth_spread_mm=None).max_depth_spread_mm is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        rule.method = "area"  # type: ignore[misc]
    assert ResizeRule("nearest", 1, 7) == rule and hash(ResizeRule("nearest", 1, 7)) == hash(rule)


def test_the_spec_holds_its_rule_and_keeps_the_checkpoint_keys():
    spec = InputSpec(
        16,
        12,
        "xyz",
        (0.0, 0.0, 1200.0),
        (200.0, 150.0, 300.0),
        resize="nearest",
        min_valid_fraction=0.25,
        max_depth_spread_mm=None,
    )
    assert spec.resize_rule == ResizeRule("nearest", 0.25, None)
    d = spec.to_dict()
    assert list(d) == SPEC_KEYS  # the flat keys of every checkpoint, in their order
    assert (d["resize"], d["min_valid_fraction"], d["max_depth_spread_mm"]) == (
        "nearest",
        0.25,
        None,
    )
    assert InputSpec.from_dict(d) == spec
    other = spec.with_resize_rule(ResizeRule())
    assert other.resize_rule == ResizeRule() and other.mean == spec.mean
    assert (other.resize, other.min_valid_fraction, other.max_depth_spread_mm) == (
        "area",
        0.5,
        10.0,
    )


def test_the_shipped_checkpoint_spec_reads_and_writes_unchanged():
    pytest.importorskip("torch")
    from binpose.checkpoint import load_checkpoint
    from binpose.pretrained import resolve_checkpoint

    ckpt = load_checkpoint(resolve_checkpoint("pretrained"))
    stored = ckpt.data["input_spec"]
    assert list(stored) == SPEC_KEYS
    spec = InputSpec.from_dict(stored)
    assert spec.to_dict() == stored
    assert spec.resize_rule == ResizeRule(
        stored["resize"], stored["min_valid_fraction"], stored["max_depth_spread_mm"]
    )


def test_the_spec_names_its_field_and_stores_only_finite_spreads():
    base = InputSpec(8, 6, "xyz", (0.0, 0.0, 1.0), (1.0, 1.0, 1.0)).to_dict()
    with pytest.raises(ValueError, match=r"InputSpec: resize method must be one of"):
        InputSpec.from_dict(base | {"resize": "cubic"})
    # a rule may have no finite bound (inf: the guard never fires, as resize_points
    # always accepted), a checkpoint's spec may not
    assert ResizeRule(max_depth_spread_mm=math.inf).max_depth_spread_mm == math.inf
    with pytest.raises(ValueError, match="max_depth_spread_mm must be a finite"):
        InputSpec.from_dict(base | {"max_depth_spread_mm": math.inf})


@pytest.mark.parametrize(
    "rule",
    [
        ResizeRule(),
        ResizeRule("nearest"),
        ResizeRule(min_valid_fraction=0.9, max_depth_spread_mm=None),
        ResizeRule(max_depth_spread_mm=2.0),
    ],
)
def test_rule_and_keywords_give_identical_arrays(rule):
    xyz, valid = ramp_cloud()
    intensity = np.linspace(0, 1, xyz.shape[0] * xyz.shape[1], dtype=np.float32).reshape(
        xyz.shape[:2]
    )
    a = rule.apply(xyz, valid, 10, 7, intensity)
    b = resize_points(
        xyz,
        valid,
        10,
        7,
        intensity,
        method=rule.method,
        min_valid_fraction=rule.min_valid_fraction,
        max_depth_spread_mm=rule.max_depth_spread_mm,
    )
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x, y)
    scan = scan_from_arrays(xyz, intensity, path="ramp.exr")
    c = resize_scan(scan, 10, 7, with_intensity=True, rule=rule)
    spec = InputSpec(10, 7, "xyzi", (0, 0, 1000, 0.5), (1, 1, 1, 1)).with_resize_rule(rule)
    d = scan_to_points(scan, spec)
    np.testing.assert_array_equal(c.xyz, d.xyz)
    np.testing.assert_array_equal(c.valid, d.valid)
    expected = rule.apply(scan.xyz, scan.valid, 10, 7, scan.intensity)
    np.testing.assert_array_equal(c.xyz, expected.xyz)


def test_normalisation_uses_the_rule_it_is_given():
    xyz, valid = ramp_cloud(seed=3)
    items = [(xyz, valid)]
    default = compute_normalisation(items, "xyz", 10, 7)
    assert default == compute_normalisation(items, "xyz", 10, 7, rule=ResizeRule())
    nearest = compute_normalisation(items, "xyz", 10, 7, rule=ResizeRule("nearest"))
    pts = resize_points(xyz, valid, 10, 7, method="nearest")
    np.testing.assert_allclose(nearest[0], pts.xyz[pts.valid].astype(np.float64).mean(0))
    assert nearest != default


def test_a_cache_remembers_its_rule_and_rejects_another_spec():
    xyz, _ = ramp_cloud(seed=5)
    T = np.eye(4)
    T[2, 3] = 1100.0
    scan = dataclasses.replace(scan_from_arrays(xyz, None, path="a.exr"), T_cam_bin=T)
    rule = ResizeRule("nearest", 0.75, None)
    cache = ResizedScans.from_items([scan], 10, 7, rule=rule, workers=0)
    assert cache.rule == rule
    spec = InputSpec(10, 7, "xyz", (0, 0, 1000), (1, 1, 1)).with_resize_rule(rule)
    cache.check_matches(spec)
    with pytest.raises(ValueError, match="resized with"):
        cache.check_matches(spec.with_resize_rule(ResizeRule()))
