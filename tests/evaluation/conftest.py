"""Fixtures for the evaluation tests: a tiny simulated root and tiny real checkpoints."""

from __future__ import annotations

import pytest
import torch


@pytest.fixture(autouse=True)
def _one_thread():
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def make_checkpoint(path, config_id: int, seed: int = 0):
    """An untrained (randomly initialised, seeded) network saved with F1's checkpoint API."""
    from binpose.data import InputSpec
    from binpose.model import build_model
    from binpose.rotations import get_config
    from binpose.symmetry import BIN_SYMMETRY
    from binpose.training.checkpoint import save_checkpoint

    cfg = get_config(config_id)
    spec = InputSpec(
        width=32,
        height=24,
        channels="xyzi",
        mean=(0.0, 0.0, 1200.0, 0.4),
        std=(250.0, 200.0, 300.0, 0.25),
    )
    torch.manual_seed(seed)
    model = build_model(cfg, spec.num_channels, t_mean=[0, 0, 1200], t_std=[100, 100, 200])
    return save_checkpoint(
        path,
        model.eval(),
        config=cfg,
        input_spec=spec,
        symmetry=BIN_SYMMETRY,
        metrics={"best_epoch": 0},
        meta={"args": {"note": "untrained test checkpoint"}},
    )


@pytest.fixture(scope="session")
def sim_root(tmp_path_factory):
    """2 scenes x 3 scans at 129 x 97 (one scene synthetic-like), seed 21."""
    from data_tools.simulator import simulate_dataset

    root = tmp_path_factory.mktemp("eval") / "sim"
    simulate_dataset(
        root,
        scenes=2,
        scans_per_scene=3,
        width=129,
        height=97,
        seed=21,
        synthetic_share=0.5,
        left_handed_share=0.34,
        bad_share=0.0,
        progress=False,
    )
    return root


@pytest.fixture(scope="session")
def tiny_ckpts(tmp_path_factory):
    """Two checkpoints: 18 (GS 6D, e_RE) and 15 (Stereo 5D, e_RE)."""
    d = tmp_path_factory.mktemp("ckpts")
    return [
        make_checkpoint(d / "gs6d-ere" / "best.pt", 18, seed=0),
        make_checkpoint(d / "stereo5d-ere" / "best.pt", 15, seed=1),
    ]
