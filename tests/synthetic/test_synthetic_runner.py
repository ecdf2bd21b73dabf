"""The benchmark runner end to end on a tiny dataset: training, resuming, tables, figures."""

from __future__ import annotations

import csv
import json
import re

import numpy as np
import pytest
import torch

from synthetic.cli import main
from synthetic.generate import GenerateSettings, generate_dataset
from synthetic.report import markdown_table, spearman
from synthetic.runner import parse_configs
from synthetic.training import BenchProtocol, load_bench_data, read_history, train_config

TINY = BenchProtocol(
    "tiny", image_size=16, batch_size=8, epochs=2, max_train=24, max_val=8, max_test=6
)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("cube") / "random"
    # 32 / 8 / 4 images at 24 px, downscaled to the protocol's 16 px when loaded.
    generate_dataset(root, GenerateSettings("big-hole", scale=0.004, size=24), workers=1,
                     progress=False, plot=False)  # fmt: skip
    return root


def test_parse_configs():
    assert parse_configs("1-20") == list(range(1, 21))
    assert parse_configs("18, 4,gs6d-l2l2") == [4, 18, 19]
    assert parse_configs("11", beyond=True) == [11, 21, 22, 23]
    for bad in ("0", "5-2", "nope", ""):
        with pytest.raises(ValueError):
            parse_configs(bad)
    with pytest.raises(ValueError, match=r"24 \(binsym9d-l2\).*no symmetry"):
        parse_configs("20-24")  # the bin's pose-class head means nothing for the cube


def test_two_configurations_end_to_end_via_the_cli(dataset, tmp_path, capsys):
    out = tmp_path / "results"
    args = ["benchmark", "--data", str(dataset), "--configs", "4,18", "--out", str(out),
            "--profile", "cpu-small", "--epochs", "2", "--image-size", "16", "--batch-size", "8",
            "--device", "cpu", "--no-progress"]  # fmt: skip
    assert main([*args, "--jobs", "2"]) == 0  # two processes, one configuration each
    printed = capsys.readouterr().out
    assert re.search(r"\[[12]/2\]  4 euler_bin-ce\s+seed 0: mean", printed)
    assert re.search(r"\[[12]/2\] 18 gs6d-ere\s+seed 0: mean", printed)

    # The paper's table: header, separator, one row per configuration, numbers that parse.
    lines = (out / "table.md").read_text().splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("| Id"))
    assert lines[header] == (
        "| Id | Representation | Loss function | Mean | Median | mAA(5°) | mAA(10°) | mAA(20°) |"
    )
    end = lines.index("", header)  # the paper's table ends at the first blank line
    rows = [line.split("|")[1:-1] for line in lines[header + 2 : end]]
    assert [r[:3] for r in rows] == [[" 4 ", " Euler bin ", " CE "], [" 18 ", " GS 6D ", " e_RE "]]
    values = np.array([[float(c.strip(" *")) for c in r[3:]] for r in rows])
    assert values.shape == (2, 5)
    assert (values[:, :2] >= 0).all() and (values[:, :2] <= 180).all()
    assert (values[:, 2:] >= 0).all() and (values[:, 2:] <= 1).all()
    assert "**" in (out / "table.md").read_text()  # the best of a column is marked

    with open(out / "table.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert [t["name"] for t in table] == ["euler_bin-ce", "gs6d-ere"]
    result = json.loads((out / "runs/18-gs6d-ere/seed0/result.json").read_text())
    assert result["complete"] and result["sizes"] == {"train": 32, "val": 8, "test": 4}
    assert float(table[1]["mean"]) == pytest.approx(result["metrics"]["mean"], abs=1e-6)
    assert result["protocol"]["epochs"] == 2 and result["protocol"]["image_size"] == 16
    history = read_history(out / "runs/18-gs6d-ere/seed0")
    assert len(history) == 2
    # the late-epoch table: last, min and max validation mean of the (2) last epochs
    val = [h["val_mean_deg"] for h in history]
    late = f"| 18 | GS 6D | e_RE | {val[-1]:.2f} | {min(val):.2f} | {max(val):.2f} |"
    assert late in "\n".join(lines[end:])
    assert not (out / "runs/18-gs6d-ere/seed0/last.pt").exists()
    for png in ("accuracy_curves.png", "training_curves.png", "error_vs_distance.png",
                "vs_paper.png"):  # fmt: skip
        assert (out / png).stat().st_size > 5000
    assert "Mean (paper)" in (out / "table_vs_paper.md").read_text()

    # Re-running (in one process now) skips the finished runs; another protocol is refused.
    stamp = (out / "runs/04-euler_bin-ce/seed0/result.json").stat().st_mtime_ns
    assert main(args) == 0
    assert "[1/2]  4 euler_bin-ce" in capsys.readouterr().out
    assert (out / "runs/04-euler_bin-ce/seed0/result.json").stat().st_mtime_ns == stamp
    assert main([*args[:-1], "--epochs", "3", "--no-progress"]) == 2
    assert "another protocol" in capsys.readouterr().err


def test_interrupted_run_resumes_to_the_same_result(dataset, tmp_path):
    from binpose.rotations import get_config

    data = load_bench_data(dataset, TINY, progress=False)
    assert (
        data.images["train"].shape == (24, 3, 16, 16) and data.images["train"].dtype == torch.uint8
    )
    cfg = get_config(19)
    straight = train_config(cfg, data, TINY, tmp_path / "a", seed=3, progress=False)
    assert (
        train_config(cfg, data, TINY, tmp_path / "b", seed=3, progress=False, epoch_budget=1)
        is None
    )
    assert (tmp_path / "b" / "last.pt").is_file() and not (tmp_path / "b" / "result.json").exists()
    resumed = train_config(cfg, data, TINY, tmp_path / "b", seed=3, progress=False)
    assert resumed["metrics"] == straight["metrics"]

    def losses(d):
        return [{k: v for k, v in h.items() if k != "seconds"} for h in read_history(d)]

    assert losses(tmp_path / "b") == losses(tmp_path / "a")
    other_seed = train_config(cfg, data, TINY, tmp_path / "c", seed=4, progress=False)
    assert other_seed["metrics"] != straight["metrics"]


def test_table_marks_best_and_reports_seed_spread():
    from synthetic.report import TableRow

    def row(i, mean, maa, std=0.0, seeds=1):
        m = {"mean": mean, "median": mean, "maa5": maa, "maa10": maa, "maa20": maa}
        return TableRow(i, f"c{i}", "GS 6D", "e_RE", m, dict.fromkeys(m, std), seeds, 1.0, [])

    text = markdown_table([row(1, 2.5, 0.5), row(2, 1.5, 0.7)])
    assert "| 2 | GS 6D | e_RE | **1.50** | **1.50** | **0.70** |" in text
    assert "| 1 | GS 6D | e_RE | 2.50 | 2.50 | 0.50 |" in text
    text = markdown_table([row(1, 2.5, 0.5, 0.25, 3), row(2, 1.5, 0.7, 0.1, 3)])
    assert "**1.50 ± 0.10**" in text and "2.50 ± 0.25" in text and "Seeds" not in text
    # a run in progress: a Seeds column, and no ± 0.00 for the row of one seed
    text = markdown_table([row(1, 2.5, 0.5, 0.25, 2), row(2, 1.5, 0.7)])
    assert "| Id | Representation | Loss function | Seeds | Mean |" in text
    assert "| 1 | GS 6D | e_RE | 2 | 2.50 ± 0.25 |" in text
    assert "| 2 | GS 6D | e_RE | 1 | **1.50** | **1.50** | **0.70** |" in text
    assert spearman(np.array([1, 2, 3.0]), np.array([10, 30, 20.0])) == pytest.approx(0.5)


def test_paper_comparison_puts_every_metric_beside_the_papers():
    from synthetic.paper_results import PAPER_RESULTS
    from synthetic.report import TableRow, paper_comparison_markdown

    def row(i, mean):
        m = {"mean": mean, "median": mean / 2, "maa5": 0.1, "maa10": 0.2, "maa20": 0.3}
        return TableRow(i, f"c{i}", "R", "L", m, dict.fromkeys(m, 0.0), 1, 1.0, [])

    # ours ranks 19 ahead of 3 (as the paper does) and adds a configuration it lacks (21)
    text = paper_comparison_markdown([row(3, 40.0), row(19, 2.0), row(21, 1.0)], "random")
    p3, p19 = PAPER_RESULTS["random"][3], PAPER_RESULTS["random"][19]
    ours3 = (40, 20, 0.1, 0.2, 0.3)
    cells3 = " | ".join(f"{a:.2f} | {b:.2f}" for a, b in zip(ours3, p3, strict=True))
    assert f"| 3 | R | L | {cells3} | 2 | 2 |" in text
    assert f"| 19 | R | L | 2.00 | {p19[0]:.2f} |" in text
    assert "Spearman rank correlation of the mean errors over 2 configurations: 1.00" in text
    assert "beyond the paper" in text
    assert "| 21 | R | L | 1.00 | 0.50 | 0.10 | 0.20 | 0.30 |" in text
    assert "no paper results" in paper_comparison_markdown([row(21, 1.0)], "random")
    assert "mean over" not in text and "seeds yet" not in text
    # three seeds of 19, one of 3 so far: said above the table
    three = TableRow(19, "c19", "R", "L", row(19, 2.0).mean, row(19, 2.0).std, 3, 1.0, [])
    text = paper_comparison_markdown([row(3, 40.0), three], "random")
    assert "ours beside the paper's (ours: the mean over 1–3 seeds)" in text
    assert "Not every row has all its seeds yet (1–3" in text


def _seed_row(i: int, seeds: list[float], representation: str = "R"):
    """A ``TableRow`` for configuration ``i`` whose every metric is ``seeds[s]`` on seed s."""
    from synthetic.report import METRICS, TableRow

    by_seed = {s: dict.fromkeys(METRICS, v) for s, v in enumerate(seeds)}
    mean = dict.fromkeys(METRICS, float(np.mean(seeds)))
    return TableRow(i, f"c{i}", representation, "L", mean, dict.fromkeys(METRICS, 0.0),
                    len(seeds), 1.0, [], by_seed)  # fmt: skip


def test_paper_comparison_says_how_much_of_the_correlation_is_seed_noise():
    from synthetic.paper_results import PAPER_RESULTS
    from synthetic.report import TableRow, paper_comparison_markdown

    paper = PAPER_RESULTS["random"]
    ids = [3, 19, 11]  # the paper's order by mean: 19, 11, 3

    def rows(per_seed: dict[int, list[float]]) -> list[TableRow]:
        return [_seed_row(i, [v[k] for v in per_seed.values()]) for k, i in enumerate(ids)]

    # seed 0 ranks as the paper (19, 11, 3); seed 1 reverses 19 and 11
    text = paper_comparison_markdown(rows({0: [30.0, 2.0, 5.0], 1: [30.0, 6.0, 4.0]}), "random")
    alone = [spearman(np.array(v), np.array([paper[i][0] for i in ids]))
             for v in ([30, 2, 5.0], [30, 6, 4.0])]  # fmt: skip
    assert alone == [pytest.approx(1.0), pytest.approx(0.5)]
    assert "Each seed alone against the paper: 1.00 (seed 0), 0.50 (seed 1)." in text
    assert "Our seeds against each other: 0.50 (seeds 0 and 1)" in text
    # one seed: nothing to say
    assert "Each seed alone" not in paper_comparison_markdown(rows({0: [30, 2, 5.0]}), "random")


def _children(pid: int) -> list[int]:
    """Pids whose parent is ``pid`` (Linux /proc)."""
    from pathlib import Path

    kids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            kids.append(int(stat.parent.name))
    return kids


def _alive(pid: int) -> bool:
    import os

    try:
        os.kill(pid, 0)
        with open(f"/proc/{pid}/stat") as fh:
            state = fh.read().rsplit(")", 1)[1].split()[0]
    except (ProcessLookupError, FileNotFoundError):
        return False
    return state != "Z"  # a zombie has stopped running


@pytest.mark.skipif(not __import__("sys").platform.startswith("linux"), reason="reads /proc")
def test_workers_stop_when_the_benchmark_process_is_killed(dataset, tmp_path):
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "results"
    cmd = [sys.executable, "-m", "synthetic", "benchmark", "--data", str(dataset),
           "--configs", "4,18", "--out", str(out), "--profile", "cpu-small",
           "--epochs", "100000", "--image-size", "16", "--batch-size", "8", "--device", "cpu",
           "--jobs", "2", "--no-progress"]  # fmt: skip
    parent = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    workers: list[int] = []
    try:
        deadline = time.monotonic() + 240
        while len(list(out.glob("runs/*/seed0/last.pt"))) < 2:  # both workers are training
            assert parent.poll() is None, parent.stderr.read().decode()
            assert time.monotonic() < deadline, "the workers never saved an epoch"
            time.sleep(0.2)
        workers = _children(parent.pid)
        assert workers
        parent.send_signal(signal.SIGKILL)  # no chance to shut its pool down
        parent.wait()
        deadline = time.monotonic() + 60
        while any(_alive(w) for w in workers) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert not any(_alive(w) for w in workers), "orphaned workers kept training"
    finally:
        for w in workers or _children(parent.pid):
            if _alive(w):
                os.kill(w, signal.SIGKILL)
        if parent.poll() is None:
            parent.kill()
            parent.wait()


def test_precise_bn_changes_the_evaluation_not_the_training(dataset, tmp_path):
    from dataclasses import replace

    from binpose.rotations import get_config

    data = load_bench_data(dataset, TINY, progress=False)
    cfg = get_config(18)
    plain = train_config(cfg, data, TINY, tmp_path / "a", seed=1, progress=False)
    precise = replace(TINY, precise_bn=16)
    pbn = train_config(cfg, data, precise, tmp_path / "b", seed=1, progress=False)
    h_plain, h_pbn = read_history(tmp_path / "a"), read_history(tmp_path / "b")
    # train-mode batch norm normalises by batch statistics: the same steps, the same losses
    assert [h["train_loss"] for h in h_pbn] == [h["train_loss"] for h in h_plain]
    assert [h["val_mean_deg"] for h in h_pbn] != [h["val_mean_deg"] for h in h_plain]
    assert pbn["metrics"] != plain["metrics"] and pbn["protocol"]["precise_bn"] == 16


def test_bin_decode_argmax_changes_the_test_decoding_of_a_ce_head_not_its_training(
    dataset, tmp_path
):
    from dataclasses import replace

    from binpose.rotations import get_config

    data = load_bench_data(dataset, TINY, progress=False)
    cfg = get_config(4)  # Euler bin, CE: the loss does not decode
    soft = train_config(cfg, data, TINY, tmp_path / "a", seed=2, progress=False)
    argmax = replace(TINY, bin_decode="argmax")
    arg = train_config(cfg, data, argmax, tmp_path / "b", seed=2, progress=False)
    h_soft, h_arg = read_history(tmp_path / "a"), read_history(tmp_path / "b")
    assert [h["train_loss"] for h in h_arg] == [h["train_loss"] for h in h_soft]
    assert arg["metrics"]["mean"] != soft["metrics"]["mean"]
    assert arg["protocol"]["bin_decode"] == "argmax" and soft["protocol"]["bin_decode"] == "soft"
    with pytest.raises(ValueError, match="bin decode"):
        train_config(cfg, data, replace(TINY, bin_decode="x"), tmp_path / "c", progress=False)


def test_recompute_batchnorm_stats_averages_over_the_images():
    from binpose.model import build_model
    from binpose.rotations import get_config
    from synthetic.training import recompute_batchnorm_stats

    torch.manual_seed(0)
    model = build_model(get_config(18), 3, translation=False)
    images = torch.randint(0, 256, (12, 3, 16, 16), dtype=torch.uint8)
    bn = next(m for m in model.modules() if isinstance(m, torch.nn.BatchNorm2d))
    seen = []
    hook = bn.register_forward_hook(lambda m, inp, out: seen.append(inp[0].detach()))
    recompute_batchnorm_stats(model, images, 12, torch.device("cpu"), bf16=False)  # one batch
    hook.remove()
    x = seen[0].float()
    torch.testing.assert_close(bn.running_mean, x.mean((0, 2, 3)))
    torch.testing.assert_close(bn.running_var, x.var((0, 2, 3), unbiased=True))
    assert bn.momentum == 0.1 and not model.training


def test_results_folders_from_before_precise_bn_still_resume(tmp_path):
    from dataclasses import asdict

    from binpose.errors import BinposeError
    from synthetic.runner import _check_plan

    old = asdict(TINY)
    del old["precise_bn"]  # written before the field existed
    (tmp_path / "benchmark.json").write_text(json.dumps({"protocol": old, "data": "d"}))
    # written before palettes existed too: its runs saw the random-hue colours
    now = {"protocol": asdict(TINY), "data": "d", "palette": "random-hue"}
    _check_plan(tmp_path, now)
    with pytest.raises(BinposeError, match="another protocol"):
        from dataclasses import replace

        _check_plan(tmp_path, {**now, "protocol": asdict(replace(TINY, precise_bn=8))})
    with pytest.raises(BinposeError, match="another palette"):
        _check_plan(tmp_path, {**now, "palette": "reference"})


def test_a_results_folder_refuses_a_dataset_of_another_palette(dataset, tmp_path):
    from binpose.errors import BinposeError
    from synthetic.runner import dataset_palette, run_benchmark

    assert dataset_palette(dataset) == "reference"  # the fixture's: the default
    other = tmp_path / "old"
    generate_dataset(other, GenerateSettings("big-hole", scale=0.004, size=24,
                     palette="random-hue"), workers=1, progress=False, plot=False)  # fmt: skip
    out = tmp_path / "results"
    run_benchmark(dataset, out, [18], TINY, device="cpu", progress=False, plots=False)
    plan = json.loads((out / "benchmark.json").read_text())
    assert plan["palette"] == "reference"
    # the same path re-rendered with the other palette: refused, naming the palette
    plan["data"] = str(other.resolve())
    (out / "benchmark.json").write_text(json.dumps(plan))
    with pytest.raises(BinposeError, match="another palette"):
        run_benchmark(other, out, [18], TINY, device="cpu", progress=False, plots=False)


def test_a_results_folder_continues_from_the_same_dataset_anywhere(dataset, tmp_path):
    import shutil

    from binpose.errors import BinposeError
    from synthetic.runner import run_benchmark

    out = tmp_path / "results"
    run_benchmark(dataset, out, [18], TINY, device="cpu", progress=False, plots=False)
    result = out / "runs" / "18-gs6d-ere" / "seed0" / "result.json"
    before = result.read_bytes()
    # a checkout elsewhere: the same dataset under another path continues the folder
    moved = shutil.copytree(dataset, tmp_path / "elsewhere" / "random")
    rows = run_benchmark(moved, out, [18], TINY, device="cpu", progress=False, plots=False)
    assert [r.id for r in rows] == [18] and result.read_bytes() == before
    assert json.loads((out / "benchmark.json").read_text())["data"] == str(moved.resolve())
    # the same kind and size drawn with another seed is another dataset: refused, naming it
    other = tmp_path / "seed1"
    generate_dataset(other, GenerateSettings("big-hole", scale=0.004, size=24, seed=1),
                     workers=1, progress=False, plot=False)  # fmt: skip
    with pytest.raises(BinposeError, match=r"another dataset .*'seed': 0\}, now \{'seed': 1"):
        run_benchmark(other, out, [18], TINY, device="cpu", progress=False, plots=False)


def test_a_folder_from_before_data_settings_is_checked_by_its_path(tmp_path):
    from dataclasses import asdict

    from binpose.errors import BinposeError
    from synthetic.runner import _check_plan

    now = {"protocol": asdict(TINY), "data": "/a", "palette": "reference",
           "data_settings": {"seed": 0}}  # fmt: skip
    old = {k: v for k, v in now.items() if k != "data_settings"}
    (tmp_path / "benchmark.json").write_text(json.dumps(old))
    _check_plan(tmp_path, now)
    with pytest.raises(BinposeError, match="another data \\('/a', now '/b'\\)"):
        _check_plan(tmp_path, {**now, "data": "/b"})


def test_emulated_bf16_is_reported_only_where_the_cpu_lacks_it(capsys):
    from dataclasses import replace

    from binpose.training.runs import bf16_supported
    from synthetic.runner import _warn_emulated_bf16

    _warn_emulated_bf16(replace(TINY, bf16=True), "cpu")
    warned = "emulated" in capsys.readouterr().err
    assert warned == (not bf16_supported("cpu"))
    for protocol, device in ((TINY, "cpu"), (replace(TINY, bf16=True), "cuda")):
        _warn_emulated_bf16(protocol, device)
        assert capsys.readouterr().err == ""


def test_plot_against_the_paper_draws_every_seed_and_skips_datasets_it_lacks(tmp_path):
    from PIL import Image

    from synthetic.plots import plot_vs_paper

    rows = [_seed_row(3, [20.0, 30.0, 25.0], "R3"), _seed_row(19, [5.0, 7.0, 6.0], "R19"),
            _seed_row(23, [4.0, 4.0, 4.0], "R23")]  # fmt: skip
    one = plot_vs_paper(rows[:2], "random", tmp_path / "vs.png")
    assert one == tmp_path / "vs.png"
    with Image.open(one) as image:
        assert image.size[0] > 400 and image.size[1] > 300
        drawn = np.asarray(image.convert("L"))
    assert drawn.min() < 100  # points, text and axes, not a blank canvas
    # the paper has no row 23 and no dataset "elsewhere": nothing to draw there
    assert plot_vs_paper(rows[2:], "random", tmp_path / "none.png") is None
    assert plot_vs_paper(rows, "elsewhere", tmp_path / "none.png") is None
    assert not (tmp_path / "none.png").exists()


def test_precision_is_said_as_binpose_train_says_it():
    """--precision {auto,fp32,bf16} (binpose train's vocabulary); --bf16 kept, not both."""
    import argparse

    from binpose.training.runs import bf16_supported
    from synthetic.runner import _bf16_from_args

    def ns(precision=None, bf16=None, device="cpu"):
        return argparse.Namespace(precision=precision, bf16=bf16, device=device)

    assert _bf16_from_args(ns()) is None  # the profile's
    assert _bf16_from_args(ns("bf16")) is True and _bf16_from_args(ns("fp32")) is False
    assert _bf16_from_args(ns("auto")) == bf16_supported("cpu")
    assert _bf16_from_args(ns(bf16=False)) is False
    with pytest.raises(ValueError, match="not both"):
        _bf16_from_args(ns("bf16", bf16=True))
