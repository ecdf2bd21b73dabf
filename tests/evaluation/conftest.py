"""Fixtures for the evaluation tests: a tiny simulated root and tiny real checkpoints."""

from __future__ import annotations

import pytest
from testkit import save_tiny_checkpoint, simulate_root


def make_checkpoint(path, config_id: int, seed: int = 0):
    """An untrained (randomly initialised, seeded) network saved with the checkpoint API."""
    return save_tiny_checkpoint(
        path,
        config_id,
        seed=seed,
        metrics={"best_epoch": 0},
        meta={"args": {"note": "untrained test checkpoint"}},
    )


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory):
    """2 scenes x 3 scans at 129 x 97 (one scene synthetic-like), seed 21."""
    root = tmp_path_factory.mktemp("eval") / "sim"
    return simulate_root(
        root, 2, 3, (129, 97), 21, synthetic_share=0.5, left_handed_share=0.34
    ).root


@pytest.fixture(scope="session")
def tiny_ckpts(tmp_path_factory):
    """Two checkpoints: 18 (GS 6D, e_RE) and 15 (Stereo 5D, e_RE)."""
    d = tmp_path_factory.mktemp("ckpts")
    return [
        make_checkpoint(d / "gs6d-ere" / "best.pt", 18, seed=0),
        make_checkpoint(d / "stereo5d-ere" / "best.pt", 15, seed=1),
    ]
