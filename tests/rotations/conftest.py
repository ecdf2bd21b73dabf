"""Fixtures of the rotation tests: the dtype under test and a batch of rotations."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from rotation_samples import DTYPES, random_rotations, special_rotations


@pytest.fixture(params=DTYPES, ids=["f32", "f64"])
def dtype(request):
    return request.param


@pytest.fixture
def rotations(dtype):
    """(N, 3, 3) random + special rotations as a tensor of the parametrised dtype."""
    R = np.concatenate((random_rotations(256, seed=0), special_rotations()))
    return torch.as_tensor(R, dtype=dtype)
