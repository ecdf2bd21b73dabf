"""``binpose train``: train rotation heads (and a translation head) on bin-dataset roots."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from binpose.training.runs import TrainOptions

EPILOG = """\
Defaults follow the rotation paper's bin experiment: Adam, learning rate 1e-3, 200 epochs,
the five best heads (11 aa4d-l2, 15 stereo5d-ere, 18 gs6d-ere, 19 gs6d-l2l2, 20 gs6d-eteete),
ResNet18 cut after layer3, the best validation epoch kept (best.pt). The split is the
paper's: entry i of each training root validates when i % 5 == 0.

On a CPU, 200 epochs x 5 heads takes hours. A quick look on 2 cores:
  binpose train data/sim --epochs 10 --width 128 --height 96 --head 18
Run the paper's protocol on a GPU (picked automatically), or interrupt and continue with
--resume (same result as an uninterrupted run). --seeds 3 repeats each head with seeds
S, S+1, S+2 and reports mean ± std. Multi-process training:
  torchrun --nproc-per-node 2 -m binpose train data/sim ...   (gloo on the CPU)

Output: OUT/<config>/best.pt, last.pt, metrics.csv, curves.png (OUT/<config>/seed<S>/...
with --seeds > 1), and OUT/summary.csv / summary.json.
"""


def register(sub: argparse._SubParsersAction) -> None:
    from binpose.training.runs import TrainOptions

    d = TrainOptions(train_roots=[]).resolved()  # the defaults, defined once there
    p = sub.add_parser(
        "train",
        help="train rotation (+ translation) heads on bin-dataset roots",
        description=(
            "Train one ResNet18 pose network per rotation head on one or more dataset roots\n"
            "in the bin dataset's format. After every epoch a validation pass measures the\n"
            "symmetry-aware rotation error (mean, median, mAA@5/10/20) and the translation\n"
            "error (mm); best.pt keeps the epoch with the lowest mean rotation error."
        ),
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_data_arguments(p, d)
    _add_input_arguments(p, d)
    _add_optimiser_arguments(p, d)
    _add_start_arguments(p, d)
    _add_model_arguments(p, d)
    _add_runtime_arguments(p, d)
    p.set_defaults(func=run)


def _add_data_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """The roots, the output folder, the heads to train, the data filter and the epochs."""
    from binpose.training.runs import DEFAULT_HEADS

    p.add_argument("train_roots", nargs="+", metavar="TRAIN_ROOT", help="dataset root(s)")
    p.add_argument("--out", default=d.out, help=f"output folder (default {d.out})")
    p.add_argument(
        "--head",
        dest="heads",
        nargs="+",
        action="extend",
        metavar="ID|NAME",
        default=None,
        help=(
            "rotation heads by paper id or name; any config of binpose.rotations.CONFIGS, "
            "the beyond-the-paper 21-23 included "
            f"(default: the five best, {' '.join(DEFAULT_HEADS)}; with --init, its head); "
            "24 binsym9d-l2 is the bin's continuous pose-class head"
        ),
    )
    p.add_argument(
        "--real-only", action="store_true", help="train on real scans only (drop synthetic scenes)"
    )
    p.add_argument(
        "--epochs", type=int, default=d.epochs, help=f"epochs (default {d.epochs}, the paper's)"
    )


def _add_input_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """The network input: size and channels."""
    from binpose.data.spec import CHANNEL_SETS
    from binpose.training.runs import DEFAULT_SIZE

    p.add_argument(
        "--width",
        type=int,
        default=None,
        help=f"input width px (default {DEFAULT_SIZE[0]}, or the --init checkpoint's)",
    )
    p.add_argument(
        "--height",
        type=int,
        default=None,
        help=f"input height px (default {DEFAULT_SIZE[1]}, or the --init checkpoint's)",
    )
    p.add_argument(
        "--channels",
        choices=("auto", *CHANNEL_SETS),
        default=None,
        help="input channels: xyz (the paper), xyz + intensity (xyzi), either + surface "
        "normals from the organised cloud (xyzn, xyzin); auto = xyzin when every scan has an "
        f"intensity image, else xyzn (default {d.channels}, or the --init checkpoint's)",
    )


def _add_optimiser_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """Batch, learning rate and its schedule, the symmetry-aware loss."""
    from binpose.training.choices import SCHEDULES, SYMMETRY_LOSSES

    p.add_argument(
        "--batch-size", type=int, default=d.batch_size, help=f"batch size (default {d.batch_size})"
    )
    p.add_argument("--lr", type=float, default=d.lr, help=f"Adam learning rate (default {d.lr:g})")
    p.add_argument(
        "--schedule",
        choices=SCHEDULES,
        default=d.schedule,
        help="learning-rate schedule: constant (the paper) or cosine (linear warm-up, then "
        f"cosine decay to 1%% of --lr at the last epoch) (default {d.schedule})",
    )
    p.add_argument(
        "--warmup-epochs",
        type=float,
        default=d.warmup_epochs,
        metavar="E",
        help=f"linear warm-up of the cosine schedule, epochs (default {d.warmup_epochs:g})",
    )
    p.add_argument(
        "--symmetry-loss",
        choices=SYMMETRY_LOSSES,
        default=d.symmetry_loss,
        help="canonical: the loss against the bin paper's canonical label; min: the loss "
        f"minimised over the bin's symmetry group (default {d.symmetry_loss})",
    )


def _add_start_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """Where a run starts from: initial weights, seeds, resuming or overwriting."""
    p.add_argument(
        "--init",
        metavar="CHECKPOINT",
        default=None,
        help="start from a trained model's weights: a .pt file or 'pretrained' (the model "
        "shipped with binpose); the run keeps its head and input spec. Fine-tuning on "
        "your real scans: binpose train REAL_ROOT --real-only --init pretrained",
    )
    p.add_argument("--seed", type=int, default=d.seed, help=f"seed (default {d.seed})")
    p.add_argument(
        "--seeds", type=int, default=d.seeds, help="runs per head with seeds S..S+K-1 (default 1)"
    )
    p.add_argument(
        "--resume", action="store_true", help="continue each run from its last.pt where present"
    )
    p.add_argument(
        "--overwrite", action="store_true", help="start again where OUT/<config> holds a run"
    )
    p.add_argument(
        "--weights",
        metavar="PATH",
        default=None,
        help="torchvision resnet18 ImageNet state-dict file to start from "
        "(default: random initialisation)",
    )


def _add_model_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """The network: trunk, heads, translation."""
    p.add_argument(
        "--trunk",
        choices=("layer3", "full"),
        default=d.trunk,
        help="ResNet18 cut after layer3 (256 features, the paper) or full (512) (default layer3)",
    )
    p.add_argument(
        "--head-type",
        choices=("linear", "mlp"),
        default=d.head_type,
        help="linear heads (the paper) or a small MLP (the bin paper) (default linear)",
    )
    p.add_argument(
        "--no-translation",
        dest="translation",
        action="store_false",
        help="no translation head (rotation only, as the rotation paper)",
    )
    p.add_argument(
        "--translation-weight",
        type=float,
        default=d.translation_weight,
        help="weight of the translation L1 loss on the normalised target (default 1)",
    )


def _add_runtime_arguments(p: argparse.ArgumentParser, d: TrainOptions) -> None:
    """Augmentation, data loading, precision, device, progress bars."""
    p.add_argument(
        "--no-augment", dest="augment", action="store_false", help="switch augmentation off"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=d.workers,
        help="DataLoader worker processes (default 0: the scans are cached in memory, and "
        "loading in the training process was fastest on 2 cores)",
    )
    p.add_argument(
        "--precision",
        choices=("auto", "fp32", "bf16"),
        default=d.precision,
        help="auto = bf16 autocast (+ channels-last) where bf16 is native (AVX512-BF16/AMX "
        "CPUs, Ampere+ GPUs; 2-4x faster on the CPU, same accuracy in our bench), else fp32 "
        "(default auto)",
    )
    p.add_argument(
        "--device",
        choices=("auto", "cpu", "cuda"),
        default=d.device,
        help="auto = cuda when a GPU is visible (default auto)",
    )
    p.add_argument("--no-progress", dest="progress", action="store_false", help="no progress bars")


def run(args: argparse.Namespace) -> int:
    from binpose.training.runs import TrainOptions, train_runs

    opts = TrainOptions(
        train_roots=[str(r) for r in args.train_roots],
        out=str(args.out),
        heads=[str(h) for h in args.heads] if args.heads else None,
        real_only=args.real_only,
        epochs=args.epochs,
        width=args.width,
        height=args.height,
        channels=args.channels,
        batch_size=args.batch_size,
        lr=args.lr,
        seed=args.seed,
        seeds=args.seeds,
        resume=args.resume,
        overwrite=args.overwrite,
        weights=args.weights,
        trunk=args.trunk,
        head_type=args.head_type,
        translation=args.translation,
        translation_weight=args.translation_weight,
        augment=args.augment,
        workers=args.workers,
        precision=args.precision,
        device=args.device,
        progress=args.progress,
        schedule=args.schedule,
        warmup_epochs=args.warmup_epochs,
        symmetry_loss=args.symmetry_loss,
        init=args.init,
    )
    try:
        train_runs(opts)
    except KeyboardInterrupt:
        print(
            "training interrupted: each run's last.pt holds its last finished epoch; "
            "continue with the same command and --resume",
            file=sys.stderr,
        )
        raise
    return 0
