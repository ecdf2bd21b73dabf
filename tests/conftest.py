"""Fixtures for every test folder (helpers to import live in ``tests/testkit.py``)."""

from __future__ import annotations

from collections.abc import Iterator

import pytest
from testkit import one_torch_thread


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    """Tiny networks and tensors run faster, and reproducibly, on one torch thread; the
    tests also leave the other core to the rest of the machine."""
    with one_torch_thread():
        yield
