"""SimulationOptions: simulate_dataset's settings, checked and normalised where built."""

from __future__ import annotations

import dataclasses
import inspect

import pytest
from testkit import simulate_root

from binpose.errors import BinposeError
from data_tools.simulator import (
    DEFAULT_BIN_CLASSES,
    REFERENCE_CAMERA,
    ScannerModel,
    SimulationOptions,
    simulate_dataset,
)


def test_simulate_dataset_defaults_are_the_options_defaults():
    params = inspect.signature(simulate_dataset).parameters
    defaults = SimulationOptions()
    for f in dataclasses.fields(SimulationOptions):
        given = params[f.name].default
        if f.name == "bin_classes":
            assert given is None and defaults.bin_classes == DEFAULT_BIN_CLASSES
        elif f.name == "scanner":
            assert given is None and defaults.scanner == ScannerModel()
        elif f.name in ("pose_prior", "variety"):  # None: the default (legacy, none)
            value = getattr(defaults, f.name)
            assert given is None and value == type(value)()
        else:
            assert given == getattr(defaults, f.name), f.name
    assert set(params) == {f.name for f in dataclasses.fields(SimulationOptions)} | {
        "out",
        "overwrite",
        "progress",
    }


def test_values_are_normalised():
    opts = SimulationOptions(
        scenes=2.0,  # type: ignore[arg-type]
        width=64,
        height=48,
        distance_mm=[900, 1500],  # type: ignore[arg-type]
        noise_scale_range=[1, 2],  # type: ignore[arg-type]
        bin_classes=(),
        synthetic_share=0,
    )
    assert opts.scenes == 2 and isinstance(opts.scenes, int)
    assert opts.distance_mm == (900.0, 1500.0) and isinstance(opts.distance_mm, tuple)
    assert opts.noise_scale_range == (1.0, 2.0)
    assert opts.bin_classes == DEFAULT_BIN_CLASSES
    assert isinstance(opts.synthetic_share, float)
    assert opts.camera == REFERENCE_CAMERA.scaled(64, 48)
    with pytest.raises(dataclasses.FrozenInstanceError):
        opts.scenes = 3  # type: ignore[misc]


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"scenes": True}, "scenes"),
        ({"scenes": 0}, "scenes"),
        ({"width": 4}, "image size"),
        ({"height": 9000}, "image size"),
        ({"synthetic_share": -0.1}, "synthetic_share"),
        ({"left_handed_share": 0.7, "bad_share": 0.5}, "left_handed_share \\+ bad_share"),
        ({"size_jitter": 0.5}, "size_jitter"),
        ({"distance_mm": (1500.0, 900.0)}, "distance_mm"),
        ({"distance_mm": (0.0, 900.0)}, "distance_mm"),
        ({"noise_scale_range": (2.0, 1.0)}, "noise_scale_range"),
        ({"noise_scale_range": (-1.0, 1.0)}, "noise_scale_range"),
        ({"bin_classes": ("teapot",)}, "unknown bin class"),
    ],
)
def test_bad_values_are_refused_and_nothing_is_written(tmp_path, kwargs, match):
    with pytest.raises(BinposeError, match=match):
        SimulationOptions(**kwargs)
    out = tmp_path / "new"
    with pytest.raises(BinposeError, match=match):
        simulate_dataset(out, **kwargs, progress=False)
    assert not out.exists()  # checked before the root is touched


def test_the_plan_is_exact_and_disjoint(tmp_path):
    shares = {"left_handed_share": 0.4, "bad_share": 0.3}
    summary = simulate_root(tmp_path / "r", 2, 5, (32, 24), 3, clutter=False, **shares)
    assert len(summary.left_handed) == 4 and len(summary.bad) == 3  # round(share * 10)
    assert not set(summary.left_handed) & set(summary.bad)
    assert all(p.name.endswith("_bad.txt") for p in summary.bad)
    assert [len(s.scans) for s in summary.scenes] == [5, 5]
    assert summary.scans == sum(len(s.poses) for s in summary.scenes)
