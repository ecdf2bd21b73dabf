"""Shared fixtures for the simulator tests: one small simulated root, written once."""

from __future__ import annotations

from pathlib import Path

import pytest

from data_tools.simulator import SimulationSummary, simulate_dataset

# 3 scenes x 4 scans, 1 synthetic-like scene; of the 8 real-like scans 2 are _bad and
# 3 left-handed (exact counts: round(share * 8)).
SIM_ARGS = dict(
    scenes=3,
    scans_per_scene=4,
    width=160,
    height=120,
    seed=11,
    synthetic_share=1 / 3,
    left_handed_share=0.4,
    bad_share=0.25,
    progress=False,
)


@pytest.fixture(scope="session")
def sim_args() -> dict:
    """The arguments the shared root was simulated with (a copy to vary)."""
    return dict(SIM_ARGS)


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, SimulationSummary]:
    root = tmp_path_factory.mktemp("sim") / "root"
    return root, simulate_dataset(root, **SIM_ARGS)
