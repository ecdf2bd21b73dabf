"""The fill level in a review recording: the grid as a patch, the level as text."""

from __future__ import annotations

from pathlib import Path

from vizdata import Rrd

from binpose.bins.catalogue import BinCatalogue
from binpose.bins.shapes import BIN_CLASSES
from binpose.viz.pipeline import ViewOptions, run_view
from binpose.viz.sources import CheckpointSource


def test_the_review_draws_the_fill_of_a_refined_pose(tmp_path: Path):
    from binpose.predictor import Predictor
    from data_tools.simulator import simulate_dataset
    from data_tools.simulator.presets import PRESETS
    from data_tools.simulator.scene import SceneVariety

    settings = {**PRESETS["bins-exact"], "variety": SceneVariety(full_prob=1.0)}
    settings.pop("noise_scale", None)
    root = tmp_path / "sim"
    simulate_dataset(root, scenes=1, scans_per_scene=1, width=258, height=193, seed=7400,
                     bin_specs=[BIN_CLASSES["golden_bin"]], left_handed_share=0.0,
                     bad_share=0.0, progress=False, **settings)  # fmt: skip
    predictor = Predictor.from_checkpoint("pretrained")
    predictor.set_defaults(bin_model=BinCatalogue().get("golden_bin").model(), fill_grid=(2, 3))
    out = tmp_path / "review.rrd"
    run_view(
        sorted(root.glob("*/scan_*.txt")),
        [CheckpointSource(predictor, "net", refine="icp")],
        ViewOptions(out=out, progress=False),
    )
    rrd = Rrd(out)
    fill = "/world/predictions/net_icp/fill"
    assert {fill, f"{fill}/level"} <= rrd.entities
    assert "/world/predictions/net/fill" not in rrd.entities  # the network's pose: no fill
    labels = rrd.steps(f"{fill}/level", "Points3D:labels")[0]
    assert "fill " in str(labels), labels  # the level as text beside the bin
    (text,) = rrd.steps("/info", "TextDocument:text").values()
    assert "net+icp: bin golden_bin, fill " in str(text), text
