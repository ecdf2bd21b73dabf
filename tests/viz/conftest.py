"""Fixtures for the viz tests (helpers in ``vizdata``, a name no other test folder uses)."""

from __future__ import annotations

from pathlib import Path

import pytest
from vizdata import ReviewData, make_review_data


@pytest.fixture(autouse=True)
def _strict_rerun():
    """Make rerun raise on bad logging calls instead of only warning."""
    import rerun as rr

    rr.set_strict_mode(True)
    yield
    rr.set_strict_mode(False)


@pytest.fixture
def review_data(tmp_path: Path) -> ReviewData:
    return make_review_data(tmp_path)
