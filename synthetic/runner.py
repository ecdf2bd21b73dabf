"""``python -m synthetic benchmark``: train and compare the configurations on one dataset.

Layout of ``--out`` (one folder per dataset)::

    RESULTS/
      benchmark.json              protocol, data, configurations, seeds (fixed at the start)
      runs/<id>-<name>/seed<k>/   one run: result.json, history.csv, test_predictions.csv
                                  (last.pt while it trains: the resume point)
      table.md table.csv          the paper's table (best values bold; mean ± std if seeds > 1)
      table_vs_paper.md           ours beside the paper's numbers for the same dataset
      accuracy_curves.png training_curves.png error_vs_distance.png

Resumable: a finished run (``result.json``) is skipped, an interrupted one continues from
its last epoch; the protocol is fixed by ``benchmark.json`` so that runs of different
protocols never mix in one table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypedDict

from binpose.cli._outputs import add_precision_arg
from binpose.errors import BinposeError
from binpose.io_utils import atomic_write_text
from binpose.jsontypes import JsonDict
from binpose.rotations import BEYOND, get_config
from binpose.rotations.representations import BIN_DECODES
from binpose.training.runs import bf16_supported
from synthetic.report import write_tables
from synthetic.storage import SETTINGS_BEFORE_THEY_WERE_RECORDED, read_settings
from synthetic.training import (
    PROFILES,
    load_bench_data,
    protocol_dict,
    train_config,
    with_overrides,
)

if TYPE_CHECKING:
    from synthetic.report import TableRow
    from synthetic.training import BenchData, BenchProtocol

    class _TrainKwargs(TypedDict):
        """The :func:`synthetic.training.train_config` arguments every run shares."""

        device: str
        weights_path: str | Path | None


__all__ = ["parse_configs", "register", "run_benchmark", "write_report"]


def parse_configs(spec: str, beyond: bool = False) -> list[int]:
    """Configuration ids from ``"1-20"``, ``"1,5,18-20"`` or names (``"gs6d-ere"``).

    Args:
        spec: comma-separated ids, ranges ``a-b`` of ids, or configuration names.
        beyond: add the beyond-the-paper configurations (21..23).

    Returns:
        Sorted unique ids.

    Raises:
        ValueError: an unknown id or name (the message lists the valid ones).
    """

    ids: set[int] = set()
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        a, sep, b = part.partition("-")
        if sep and a.strip().isdigit() and b.strip().isdigit():
            lo, hi = int(a), int(b)
            if lo > hi:
                raise ValueError(f"--configs: empty range {part!r}")
            ids.update(get_config(i).id for i in range(lo, hi + 1))
        else:
            ids.add(get_config(part).id)
    if beyond:
        ids.update(BEYOND)
    if not ids:
        raise ValueError(f"--configs {spec!r} selects no configuration")
    symmetric = [i for i in sorted(ids) if get_config(i).representation.symmetric]
    if symmetric:
        raise ValueError(
            f"--configs: {', '.join(f'{i} ({get_config(i).name})' for i in symmetric)} "
            "encode a symmetric object's pose class; the cube benchmark's object has no "
            "symmetry (use 1-23)"
        )
    return sorted(ids)


def _check_plan(out: Path, plan: JsonDict) -> None:
    """Refuse to add runs to ``out`` whose protocol or data differ from its first runs'.

    The data are the same when the dataset's generator settings (``dataset.json``: kind,
    size, seeds, sampler, palette, ...) are, wherever the folder lies now: a results folder
    committed in one checkout continues from a regenerated dataset in another. A folder
    from before the settings were recorded (no ``data_settings``) is checked by the
    dataset's path, as it was then.
    """
    path = out / "benchmark.json"
    if not path.is_file():
        return
    old = json.loads(path.read_text(encoding="utf-8"))

    old["protocol"] = protocol_dict(old.get("protocol", {}))
    # a folder from before palettes trained on the colours of then, as its dataset had
    old.setdefault("palette", SETTINGS_BEFORE_THEY_WERE_RECORDED["palette"])
    data_key = "data_settings" if "data_settings" in old else "data"
    for key in ("protocol", "pretrained", "palette", data_key):
        if old.get(key) != plan.get(key):
            raise BinposeError(
                f"{path}: this folder holds a benchmark with another "
                f"{_describe_difference(key, old.get(key), plan.get(key))}; use another --out"
            )


def _describe_difference(key: str, old: object, now: object) -> str:
    """``"palette ('random-hue', now 'reference')"``; for settings only the keys that differ."""
    if isinstance(old, dict) and isinstance(now, dict):
        keys = sorted(k for k in old.keys() | now.keys() if old.get(k) != now.get(k))
        old = {k: old.get(k) for k in keys}
        now = {k: now.get(k) for k in keys}
    name = "dataset (its generator settings)" if key == "data_settings" else key
    return f"{name} ({old!r}, now {now!r})"


def dataset_palette(data: str | Path) -> str:
    """The texture palette a dataset folder was rendered with (its ``dataset.json``; one
    from before palettes existed: ``random-hue``, the colours of then)."""

    return str(read_settings(data)["palette"])


def write_report(out: str | Path, dataset: str | None, plots: bool = True) -> list[TableRow]:
    """Tables (and figures) from the completed runs under ``out``."""

    out = Path(out)
    rows = write_tables(out, dataset)
    if plots and rows:
        from synthetic.plots import (
            plot_accuracy_curves,
            plot_error_vs_distance,
            plot_training_curves,
            plot_vs_paper,
        )

        label = f" ({dataset})" if dataset else ""
        plot_accuracy_curves(rows, out / "accuracy_curves.png", f"accuracy curves{label}")
        plot_training_curves(rows, out / "training_curves.png", f"mean e_RE per epoch{label}")
        plot_error_vs_distance(rows, out / "error_vs_distance.png", top=min(6, len(rows)))
        if dataset:
            plot_vs_paper(rows, dataset, out / "vs_paper.png")
    return rows


def run_benchmark(
    data: str | Path,
    out: str | Path,
    config_ids: Sequence[int],
    protocol: BenchProtocol,
    seeds: int = 1,
    device: str = "auto",
    weights_path: str | Path | None = None,
    progress: bool = True,
    plots: bool = True,
    jobs: int = 1,
    threads: int = 0,
) -> list[TableRow]:
    """Train every configuration for every seed (skipping finished runs), then report.

    Args:
        data: dataset folder from ``python -m synthetic generate``.
        out: results folder.
        config_ids: configuration ids.
        protocol: a :class:`synthetic.training.BenchProtocol`.
        seeds: seeds 0..seeds-1.
        device: ``auto`` (CUDA if available), ``cpu`` or ``cuda[:N]``.
        weights_path: optional ImageNet ``resnet18`` state-dict for the trunk.
        progress: progress bars.
        plots: write the PNG figures.
        jobs: configurations trained at the same time, each in its own process (> 1: the
            data are loaded once per process, progress bars are off).
        threads: torch threads per job process (0: 1 when ``jobs`` > 1).

    Returns:
        The table rows (``synthetic.report.TableRow``).
    """
    import torch

    if seeds < 1:
        raise ValueError(f"--seeds must be at least 1, got {seeds}")
    if device == "auto":
        device = "cuda" if torch.cuda.is_available() else "cpu"
    out = Path(out)
    _warn_emulated_bf16(protocol, device)
    bench = _start_benchmark(data, out, config_ids, protocol, seeds, device, weights_path, progress)
    tasks = _tasks(out, config_ids, seeds)
    kwargs: _TrainKwargs = {"device": device, "weights_path": weights_path}

    def report(k: int, seed: int, cid: int, result: JsonDict) -> None:
        _print_result(k, len(tasks), seed, cid, result)
        write_report(out, bench.name, plots=False)

    if jobs <= 1:
        _train_in_process(tasks, bench, protocol, kwargs, progress, report)
    else:
        _train_in_pool(tasks, data, protocol, kwargs, jobs, threads, report)
    return write_report(out, bench.name, plots=plots)


def _warn_emulated_bf16(protocol: BenchProtocol, device: str) -> None:
    """Say so when the protocol's bf16 autocast would run emulated on this CPU.

    The ``cpu-small`` profile's bf16 was measured on a CPU with AMX (1.3-1.6x faster than
    float32); on one without AVX512-BF16/AMX oneDNN emulates it, and a ResNet18 layer3
    training step at 64 x 64 took 10x as long as in float32 (AMD EPYC, AVX2). The protocol
    is kept (it is part of the results' identity); the user decides.
    """

    if protocol.bf16 and device == "cpu" and not bf16_supported("cpu"):
        print(
            "warning: this CPU has no AVX512-BF16 or AMX, so the protocol's bf16 autocast "
            "is emulated (about 10x slower than float32 measured on an AVX2 CPU); "
            "--no-bf16 trains in float32 (another protocol: use another --out)",
            file=sys.stderr,
            flush=True,
        )


_Task = tuple[int, int, Path]
"""(seed, configuration id, run folder)."""


def _start_benchmark(
    data: str | Path,
    out: Path,
    config_ids: Sequence[int],
    protocol: BenchProtocol,
    seeds: int,
    device: str,
    weights_path: str | Path | None,
    progress: bool,
) -> BenchData:
    """Check the plan against ``out/benchmark.json``, load the data, write the plan.

    Returns:
        The loaded benchmark data (``synthetic.training.load_bench_data``).
    """

    settings = read_settings(data)
    plan: JsonDict = {
        "data": str(Path(data).resolve()),
        "data_settings": settings,
        "palette": settings["palette"],
        "protocol": asdict(protocol),
        "pretrained": weights_path is not None,
        "configs": list(config_ids),
        "seeds": seeds,
        "device": device,
    }
    _check_plan(out, plan)
    bench = load_bench_data(data, protocol, progress=progress)
    out.mkdir(parents=True, exist_ok=True)
    plan["dataset"] = bench.name
    plan["sizes"] = {k: len(v) for k, v in bench.rotations.items()}
    plan["zeta_deg"] = bench.zeta_deg
    atomic_write_text(out / "benchmark.json", json.dumps(plan, indent=2) + "\n")
    return bench


def _tasks(out: Path, config_ids: Sequence[int], seeds: int) -> list[_Task]:
    """Every (seed, configuration) run, seed by seed, with its folder."""

    return [
        (
            seed,
            cid,
            out / "runs" / f"{get_config(cid).id:02d}-{get_config(cid).name}" / f"seed{seed}",
        )
        for seed in range(seeds)
        for cid in config_ids
    ]


def _print_result(k: int, n: int, seed: int, cid: int, result: JsonDict) -> None:
    """One line per finished run: its errors and training time."""

    m, cfg = result["metrics"], get_config(cid)
    print(
        f"[{k}/{n}] {cfg.id:>2} {cfg.name:<16} seed {seed}: mean {m['mean']:6.2f}°  "
        f"median {m['median']:6.2f}°  mAA(10°) {m['maa10']:.2f}  "
        f"({result['train_seconds']:.0f} s training)",
        flush=True,
    )


def _train_in_process(
    tasks: list[_Task],
    bench: BenchData,
    protocol: BenchProtocol,
    kwargs: _TrainKwargs,
    progress: bool,
    report: Callable[[int, int, int, JsonDict], None],
) -> None:
    """The runs one after the other, in this process."""

    for k, (seed, cid, run_dir) in enumerate(tasks, start=1):
        result = train_config(
            get_config(cid), bench, protocol, run_dir, seed=seed, progress=progress, **kwargs
        )
        assert result is not None  # no epoch budget: always trained to the end
        report(k, seed, cid, result)


def _train_in_pool(
    tasks: list[_Task],
    data: str | Path,
    protocol: BenchProtocol,
    kwargs: _TrainKwargs,
    jobs: int,
    threads: int,
    report: Callable[[int, int, int, JsonDict], None],
) -> None:
    """The runs in ``jobs`` worker processes, reported as they finish."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    # Separate processes, one torch thread each: on a small, shared CPU this beats one
    # process with several threads (OpenMP threads spin when the cores are busy).
    with ProcessPoolExecutor(
        max_workers=jobs,
        mp_context=mp.get_context("spawn"),
        initializer=_job_init,
        initargs=(str(data), protocol, threads or 1, os.getpid()),
    ) as pool:
        futures = {
            pool.submit(_job_run, cid, seed, str(run_dir), kwargs): (seed, cid)
            for seed, cid, run_dir in tasks
        }
        for k, fut in enumerate(as_completed(futures), start=1):
            seed, cid = futures[fut]
            report(k, seed, cid, fut.result())


_JOB_DATA: Any = None


def _exit_with_parent(parent_pid: int, interval_s: float = 1.0) -> None:
    """End this worker process as soon as the benchmark process that started it is gone.

    A parent killed without the chance to stop its pool (SIGKILL, SIGTERM, a closed
    terminal) would otherwise leave its workers training on, writing into a results folder
    the user may already have removed or restarted. A daemon thread polls the parent pid
    (the worker is re-parented when the parent dies) and exits the process; the run's
    ``last.pt`` is written atomically, so a re-run resumes from the last finished epoch.
    """
    import threading
    import time

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(interval_s)
        os._exit(1)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def _job_init(data: str, protocol: BenchProtocol, threads: int, parent_pid: int) -> None:
    global _JOB_DATA
    import torch

    _exit_with_parent(parent_pid)
    torch.set_num_threads(threads)
    _JOB_DATA = (load_bench_data(data, protocol, progress=False), protocol)


def _job_run(cid: int, seed: int, run_dir: str, kwargs: _TrainKwargs) -> JsonDict:
    bench, protocol = _JOB_DATA
    result = train_config(
        get_config(cid), bench, protocol, run_dir, seed=seed, progress=False, **kwargs
    )
    assert result is not None
    return result


def _bf16_from_args(args: argparse.Namespace) -> bool | None:
    """The protocol's bf16 from ``--precision`` or ``--bf16`` (None: the profile's).

    Raises:
        ValueError: both were given.
    """
    if args.precision is None:
        return args.bf16
    if args.bf16 is not None:
        raise ValueError("give --precision or --bf16, not both")
    if args.precision == "auto":
        from binpose.training.runs import bf16_supported

        return bool(bf16_supported("cuda" if str(args.device).startswith("cuda") else "cpu"))
    return args.precision == "bf16"


def _cmd_benchmark(args: argparse.Namespace) -> int:
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    protocol = with_overrides(
        PROFILES[args.profile],
        epochs=args.epochs,
        batch_size=args.batch_size,
        image_size=args.image_size,
        lr=args.lr,
        max_train=args.max_train,
        bf16=_bf16_from_args(args),
        precise_bn=args.precise_bn,
        bin_decode=args.bin_decode,
    )
    if protocol.precise_bn < 0:
        raise ValueError(f"--precise-bn must be >= 0 images, got {protocol.precise_bn}")
    if args.report_only:
        plan_path = Path(args.out) / "benchmark.json"
        if not plan_path.is_file():
            raise BinposeError(f"{plan_path}: not found; --report-only needs a benchmark folder")
        plan = json.loads(plan_path.read_text(encoding="utf-8"))
        rows = write_report(args.out, plan.get("dataset"))
    else:
        if not args.data:
            raise ValueError("--data is required (the dataset folder to train on)")
        configs = parse_configs(args.configs, beyond=args.beyond)
        rows = run_benchmark(
            args.data,
            args.out,
            configs,
            protocol,
            seeds=args.seeds,
            device=args.device,
            weights_path=args.weights,
            progress=not args.no_progress,
            jobs=args.jobs,
            threads=args.threads,
        )
    print(f"\n{len(rows)} configurations in {args.out}/table.md:\n")
    print((Path(args.out) / "table.md").read_text(encoding="utf-8"))
    return 0


PROFILE_HELP = """\
paper: the paper's protocol (ResNet18 cut after layer3, Adam 1e-3, batch 128, 100 epochs,
256x256 input, the last epoch reported), for a GPU. cpu-small: 64x64 input, the first 4000
train / 1000 val images and all test images, batch 64, 12 epochs, bf16 autocast (for 2 CPU
cores with --jobs 2: generate the data with --size 64). Short runs score better and more
steadily with --precise-bn 1024 (docs/cube-benchmark.md); no profile turns it on, to keep
the paper's rule."""


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``benchmark`` subcommand to ``python -m synthetic``."""

    p = sub.add_parser(
        "benchmark",
        help="train and compare the rotation configurations on a dataset",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        description="Train each configuration (binpose.rotations CONFIGS) on a generated "
        "dataset, evaluate the model after the last epoch on its test split and write the "
        "paper's table (Markdown, CSV) and figures. Resumable: re-run the same command.",
    )

    p.add_argument("--data", help="dataset folder (python -m synthetic generate)")
    p.add_argument("--out", required=True, help="results folder (one per dataset)")
    p.add_argument(
        "--configs", default="1-20", help="ids, ranges or names, e.g. 1-20 or 11,15,18-20"
    )
    p.add_argument("--beyond", action="store_true", help="add configurations 21-23 (SVD 9D, 10D)")
    p.add_argument(
        "--profile", choices=("paper", "cpu-small"), default="cpu-small", help=PROFILE_HELP
    )
    p.add_argument("--epochs", type=int, help="override the profile's epochs")
    p.add_argument("--batch-size", type=int, help="override the profile's batch size")
    p.add_argument("--image-size", type=int, help="override the profile's input size")
    p.add_argument("--lr", type=float, help="override the profile's learning rate")
    p.add_argument("--max-train", type=int, help="override the profile's training-set limit")
    add_precision_arg(
        p,
        default=None,
        help="as binpose train's: auto = bf16 autocast where bf16 is native (AVX512-BF16/AMX "
        "CPUs, Ampere+ GPUs), else fp32; None: the profile's",
    )
    p.add_argument(
        "--bf16",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the same as --precision bf16 (--no-bf16: fp32); kept for older command lines",
    )
    p.add_argument(
        "--precise-bn",
        type=int,
        metavar="N",
        help="recompute batch-norm statistics from N training images before every "
        "evaluation (default: the profile's, 0 = the paper's running averages)",
    )
    p.add_argument(
        "--bin-decode",
        choices=BIN_DECODES,
        default=None,
        help="how the binned configurations 3, 4, 13, 14 decode their class logits: soft "
        "(the profile's default: a circular soft mean) or argmax (the paper's code; config "
        "3 then trains through the plain mean of the bin centres over [0, 360) deg)",
    )
    p.add_argument("--seeds", type=int, default=1, help="seeds per configuration (mean ± std)")
    p.add_argument("--device", default="auto", help="auto, cpu, cuda or cuda:N")
    p.add_argument(
        "--jobs",
        type=int,
        default=1,
        help="configurations trained in parallel processes (2 on a 2-core CPU)",
    )
    p.add_argument(
        "--threads",
        type=int,
        default=0,
        help="torch CPU threads per job (0: torch's default with --jobs 1, else 1)",
    )
    p.add_argument(
        "--weights",
        help="ImageNet resnet18 state-dict for the trunk (the paper's "
        "start); without it the trunk starts from random weights",
    )
    p.add_argument("--report-only", action="store_true", help="only rewrite tables and figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bars (for logs)")
    p.set_defaults(func=_cmd_benchmark)
