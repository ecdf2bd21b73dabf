"""``binpose serve``: the HTTP service (``POST /predict``) under uvicorn."""

from __future__ import annotations

import argparse
import copy
import json
import os
import signal
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from binpose._deps import SERVE_MODULES, require
from binpose.cli import _outputs as shared
from binpose.errors import BinposeError, CheckpointError

if TYPE_CHECKING:
    from service.settings import Settings

DESCRIPTION = """\
Serve a checkpoint (without --checkpoint: the pretrained bin model shipped with binpose)
over HTTP: POST /predict takes a scan (multipart: the positions EXR as
field `positions` and optionally the intensity PNG as `intensity`, or one .npy/.npz array
as `scan`) and answers the bin's pose in the camera frame (R_cam_bin, translation in mm,
T_cam_bin, quaternion x y z w, symmetric equivalent, timing). GET /healthz answers while
the process lives, GET /readyz once the model is loaded and warmed up (503 before), GET
/model describes what is loaded, /docs shows the OpenAPI documentation.

Every option falls back to its BINPOSE_* environment variable (e.g. BINPOSE_CHECKPOINT,
BINPOSE_PORT, BINPOSE_MAX_UPLOAD_BYTES), then to the default shown. Bad uploads get a 4xx
naming the field and the problem; uploads beyond the limit get 413; when all inference
slots are busy and the queue is full the server answers 503 with Retry-After.
"""

EPILOG = """\
examples:
  binpose serve                                    # the pretrained model shipped with binpose
  binpose serve --checkpoint runs/exp1/gs6d-ere/best.pt
  binpose serve --checkpoint best.pt --host 0.0.0.0 --port 8080 --refine icp
  binpose serve --checkpoint best.pt --rerun served.rrd      # log every answer for review
  curl -F positions=@scan_000_positions.exr -F intensity=@scan_000_intensitymap.png \\
       http://127.0.0.1:8000/predict
"""

# option -> Settings field
_FIELDS = {
    "checkpoint": "checkpoint",
    "host": "host",
    "port": "port",
    "workers": "workers",
    "refine": "refine",
    "bin": "bin",
    "z_range": "z_range_mm",
    "extrinsic": "extrinsic",
    "units": "units",
    "rerun": "rerun",
    "device": "device",
    "max_upload_bytes": "max_upload_bytes",
    "max_concurrency": "max_concurrency",
    "max_queue": "max_queue",
    "torch_threads": "torch_threads",
    "log_level": "log_level",
}


def _default(field: str, shown: object) -> str:
    env = f"BINPOSE_{field.upper()}"
    return f"(default: ${env} or {shown})"


HELP = "serve a checkpoint over HTTP (POST /predict) with uvicorn"
"""The one-line help of the command in ``binpose --help``."""


def register(sub: argparse._SubParsersAction) -> None:
    p = shared.add_command(sub, "serve", help=HELP, description=DESCRIPTION, epilog=EPILOG)
    p.add_argument(
        "--checkpoint",
        type=Path,
        metavar="PATH",
        help="binpose .pt file, an .onnx from binpose export, or 'pretrained' for the model "
        "shipped with binpose "
        f"{_default('checkpoint', 'pretrained')}",
    )
    p.add_argument("--host", metavar="HOST", help=f"interface {_default('host', '127.0.0.1')}")
    p.add_argument("--port", type=int, metavar="PORT", help=f"TCP port {_default('port', 8000)}")
    p.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help=f"worker processes, each with its own model {_default('workers', 1)}",
    )
    shared.add_refine_arg(
        p,
        default=None,
        help="default refinement (icp: the hypotheses refined, the best-verified pose kept; "
        f"none: the network's pose); ?refine= overrides per request {_default('refine', 'icp')}",
    )
    p.add_argument(
        "--bin",
        metavar="NAME|auto",
        help="the catalogue bin POST /predict aligns and verifies (binpose bins list); auto "
        f"tries every catalogue bin; ?bin= overrides per request {_default('bin', 'grey box')}",
    )
    p.add_argument(
        "--extrinsic",
        type=Path,
        metavar="FILE",
        help="camera -> robot-base transform: answers also give the pose in that frame "
        f"{_default('extrinsic', 'none')}",
    )
    p.add_argument(
        "--units",
        choices=("mm", "m"),
        help=f"unit of the output frame's translation (m for ROS) {_default('units', 'mm')}",
    )
    p.add_argument(
        "--z-range",
        type=float,
        nargs=2,
        metavar=("LO", "HI"),
        help="the scanner's working range on z in mm; points outside it are dropped "
        f"{_default('z_range_mm', '[458, 2118]')}",
    )
    p.add_argument(
        "--rerun",
        metavar="FILE.rrd|ADDR",
        help="log every served scan and pose to a rerun recording file or a viewer at "
        f"host:port, off the request path {_default('rerun', 'off')}",
    )
    shared.add_device_arg(p, default=None, help=f"torch device {_default('device', 'cpu')}")
    p.add_argument(
        "--max-upload-bytes",
        type=int,
        metavar="BYTES",
        help="request body limit (413 beyond) "
        f"{_default('max_upload_bytes', '268435456 = 256 MiB')}",
    )
    p.add_argument(
        "--max-concurrency",
        type=int,
        metavar="N",
        help=f"inferences running at once {_default('max_concurrency', 2)}",
    )
    p.add_argument(
        "--max-queue",
        type=int,
        metavar="N",
        help=f"requests waiting for a slot before 503 {_default('max_queue', 16)}",
    )
    p.add_argument(
        "--torch-threads",
        type=int,
        metavar="N",
        help="torch intra-op threads and ICP starts side by side, per inference "
        + _default("torch_threads", "cores // max-concurrency"),
    )
    p.add_argument(
        "--log-level",
        choices=("critical", "error", "warning", "info", "debug", "trace"),
        help=f"log level {_default('log_level', 'info')}",
    )
    p.set_defaults(func=run)


def resolve_settings(args: argparse.Namespace) -> Settings:
    """The :class:`service.settings.Settings` from the options over the environment.

    Raises:
        BinposeError: a bad value, no checkpoint, a missing file, or ``--rerun FILE`` with
            several workers (each would write the same file).
    """
    from pydantic import ValidationError

    from service.settings import Settings

    overrides = {field: getattr(args, opt) for opt, field in _FIELDS.items()}
    overrides = {k: v for k, v in overrides.items() if v is not None}
    try:
        settings = Settings(**overrides)
    except ValidationError as exc:
        first = exc.errors()[0]
        name = ".".join(str(p) for p in first["loc"]) or "settings"
        raise BinposeError(f"bad setting {name}: {first['msg']}") from None
    from binpose.pretrained import PRETRAINED, resolve_checkpoint

    try:  # no checkpoint given: the model shipped with binpose
        ckpt = resolve_checkpoint(settings.checkpoint or PRETRAINED).expanduser().resolve()
    except CheckpointError as exc:
        raise BinposeError(str(exc)) from None
    if not ckpt.is_file():
        raise BinposeError(f"{settings.checkpoint}: no such checkpoint file")
    settings = settings.model_copy(update={"checkpoint": ckpt})
    if settings.rerun:
        from binpose._deps import require

        require("rerun", "binpose serve --rerun")
    if settings.rerun and settings.workers > 1 and settings.rerun.endswith(".rrd"):
        raise BinposeError(
            f"--rerun {settings.rerun} needs --workers 1 (each worker would write that file); "
            "stream to a viewer address (host:port) instead"
        )
    return settings


def _export(settings: Settings) -> None:
    """Put the resolved settings into the environment: uvicorn's factory (and each worker
    process) rebuilds them from there."""
    from pydantic import SecretStr

    for name, value in settings.model_dump().items():
        key = f"BINPOSE_{name.upper()}"
        if isinstance(value, SecretStr):  # the worker needs the secret, not its mask
            value = value.get_secret_value()
        if value is None:
            os.environ.pop(key, None)
        elif isinstance(value, tuple | list):  # complex fields are JSON in the environment
            os.environ[key] = json.dumps(list(value))
        else:
            os.environ[key] = str(value)


def log_config(level: str) -> dict[str, Any]:
    """uvicorn's logging config plus the service's and binpose's loggers."""
    from uvicorn.config import LOGGING_CONFIG

    cfg = copy.deepcopy(LOGGING_CONFIG)
    upper = "DEBUG" if level == "trace" else level.upper()
    # every line JSON (uvicorn's own too); its access log gives way to the service's, which
    # carries the request id, route, status, timings, verified and confidence
    cfg["formatters"]["json"] = {"()": "service.access.JsonFormatter"}
    for handler in cfg["handlers"].values():
        handler["formatter"] = "json"
    for name in ("service", "binpose"):
        cfg["loggers"][name] = {"handlers": ["default"], "level": upper, "propagate": False}
    cfg["loggers"]["service.access"] = {"handlers": ["access"], "level": "INFO", "propagate": False}
    return cfg


def run(args: argparse.Namespace) -> int:
    for module in SERVE_MODULES:  # the serve extra, checked before uvicorn starts a worker
        require(module, "binpose serve")
    import uvicorn

    settings = resolve_settings(args)
    if settings.host not in ("127.0.0.1", "localhost", "::1") and settings.token() is None:
        print(
            f"warning: serving on {settings.host} without access control: anyone who can reach "
            "it can use it; set BINPOSE_API_TOKEN (or BINPOSE_API_TOKEN_FILE)",
            file=sys.stderr,
        )
    _export(settings)
    run_dir = None
    if settings.workers > 1:
        import tempfile

        from service.workers import READY_DIR_ENV

        # a fresh folder each run (a user's stale one would add old counts), removed at
        # exit: every worker writes its metrics in metrics/ (/metrics, any worker, sums
        # them) and its ready marker in ready/ (/readyz counts the warm workers)
        run_dir = tempfile.mkdtemp(prefix="binpose-serve-")
        metrics_dir = os.path.join(run_dir, "metrics")
        os.mkdir(metrics_dir)
        os.environ["PROMETHEUS_MULTIPROC_DIR"] = metrics_dir
        os.environ[READY_DIR_ENV] = os.path.join(run_dir, "ready")

    # uvicorn finishes the requests in flight on SIGTERM, then raises the signal again
    # with the handler it found: make that a clean exit (status 0), not a kill by signal
    def _exit_cleanly(*_: object) -> None:
        _remove_run_dir(run_dir)
        sys.exit(0)

    signal.signal(signal.SIGTERM, _exit_cleanly)
    uvicorn.run(
        "service.app:create_app_from_env",
        factory=True,
        host=settings.host,
        port=settings.port,
        workers=settings.workers,
        limit_concurrency=settings.max_connections,
        log_config=log_config(settings.log_level),
        log_level=settings.log_level,
        access_log=False,
        timeout_graceful_shutdown=30,
    )
    _remove_run_dir(run_dir)
    return 0


def _remove_run_dir(folder: str | None) -> None:
    if folder is not None:
        import shutil

        shutil.rmtree(folder, ignore_errors=True)
