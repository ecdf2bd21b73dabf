"""Fixtures for the training tests: a real rotation config and input spec, tiny sizes."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).parent))  # tinybins


@pytest.fixture
def gs6d_config():
    from binpose.rotations import get_config

    return get_config(18)


@pytest.fixture
def tiny_spec():
    from binpose.data import InputSpec

    return InputSpec(
        width=32,
        height=24,
        channels="xyzi",
        mean=(0.0, 0.0, 1200.0, 0.5),
        std=(200.0, 150.0, 300.0, 0.25),
    )


@pytest.fixture(scope="session")
def tiny_root(tmp_path_factory):
    """12 hand-made scans in 2 scenes (one synthetic): 9 train + 3 validation."""
    from tinybins import make_dataset

    return make_dataset(tmp_path_factory.mktemp("tinybins"), scenes=2, scans=6, synthetic_scenes=1)


@pytest.fixture(scope="session")
def tiny_data(tiny_root):
    """The training data of ``tiny_root`` at 32 x 24 px, XYZ + intensity."""
    from binpose.training.data_setup import prepare_training_data

    return prepare_training_data([tiny_root], width=32, height=24, channels="xyzi", progress=False)
