"""`binpose view --checkpoint`: predictions through the real Predictor, errors as evaluated.

The checkpoint is a real (untrained, tiny-input) ResNet18 saved with binpose's own
``save_checkpoint``; its poses are arbitrary, which is fine: the test is that what the
recording plots is exactly what ``binpose evaluate`` computes for the same scans.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
from vizdata import ReviewData, Rrd

from binpose.cli import main


@pytest.fixture
def checkpoint(tmp_path: Path) -> Path:
    from binpose.checkpoint import save_checkpoint
    from binpose.data import InputSpec
    from binpose.model import build_model
    from binpose.rotations import get_config
    from binpose.symmetry import BIN_SYMMETRY

    torch.manual_seed(0)
    cfg = get_config(18)
    model = build_model(cfg, in_channels=4, t_mean=[0.0, 0.0, 1200.0], t_std=[100.0, 100.0, 100.0])
    spec = InputSpec(32, 24, "xyzi", mean=(0.0, 0.0, 1200.0, 0.5), std=(200.0, 150.0, 300.0, 0.25))
    path = tmp_path / "runs" / "gs6d-ere" / "best.pt"
    save_checkpoint(
        path, model, config=cfg, input_spec=spec, symmetry=BIN_SYMMETRY, metrics={}, meta={}
    )
    return path


def test_checkpoint_errors_equal_evaluation(
    review_data: ReviewData, checkpoint: Path, tmp_path: Path, capsys
):
    from binpose.evaluation.evaluate import evaluate_checkpoints

    out = tmp_path / "ckpt.rrd"
    code = main(
        ["view", str(review_data.root), "--checkpoint", str(checkpoint), "--refine", "icp",
         "--out", str(out), "--no-progress"]
    )  # fmt: skip
    assert code == 0, capsys.readouterr().err
    rrd = Rrd(out)
    assert {"/world/predictions/gs6d-ere", "/world/predictions/gs6d-ere_icp"} <= rrd.entities
    usable = [p for p in review_data.paths if p != review_data.all_invalid]
    (ev,) = evaluate_checkpoints([checkpoint], usable, refine="icp", progress=False)
    step_of = {p: i for i, p in enumerate(review_data.paths)}  # view logs in name order
    for key, attr in (
        ("rotation_deg/gs6d-ere", "rot_err_deg"),
        ("translation_mm/gs6d-ere", "t_err_mm"),
        ("rotation_deg/gs6d-ere_icp", "icp_rot_err_deg"),
        ("translation_mm/gs6d-ere_icp", "icp_t_err_mm"),
    ):
        got = rrd.steps(f"/errors/{key}", "Scalars:scalars")
        assert step_of[review_data.all_invalid] not in got  # no prediction: a gap
        for res in ev.results:
            step = step_of[Path(res.path)]
            assert got[step][0] == pytest.approx(getattr(res, attr), rel=1e-4, abs=1e-3), key
    # the all-invalid scan is reported as a failed prediction
    csv_text = (tmp_path / "ckpt.csv").read_text()
    assert "prediction-failed gs6d-ere" in csv_text
    # the predicted frame is the network's pose (decoded by the Predictor), a rotation
    mats = rrd.steps("/world/predictions/gs6d-ere", "Transform3D:mat3x3")
    R = np.array(mats[0][0]).reshape(3, 3).T
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-5)
