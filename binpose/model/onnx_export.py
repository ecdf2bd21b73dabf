"""Export a checkpoint's network to ONNX (``binpose export CK --onnx OUT.onnx``) and check
the export against torch: the file format is :mod:`binpose.model.onnx_model`'s, which
also reads and runs such files.

Importing this module imports neither torch nor onnx (they load on first use).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING

from binpose.checkpoint import Checkpoint, load_checkpoint, to_jsonable
from binpose.errors import BinposeError
from binpose.io_utils import atomic_write
from binpose.jsontypes import JsonDict
from binpose.model.onnx_model import (
    FORMAT,
    INPUT_NAME,
    PREFIX,
    OnnxCheckpoint,
    OnnxNetwork,
    graph_fingerprint,
    is_onnx_path,
    parse_onnx_checkpoint,
)

if TYPE_CHECKING:
    import torch
    from onnx import ModelProto

__all__ = ["DEFAULT_TOLERANCE", "export_onnx"]

DEFAULT_TOLERANCE = 1e-4
"""Largest accepted |onnxruntime - torch| of an export, relative to each output's largest
magnitude (at least 1): 0.12 mm on a translation of 1.2 m."""


def _first_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return f"{type(exc).__name__}: {lines[0][:300]}" if lines else type(exc).__name__


def _torch_to_onnx(
    net: torch.nn.Module, names: tuple[str, ...], example: torch.Tensor, opset: int | None
) -> ModelProto:
    """``torch.onnx.export`` (dynamo) of ``net`` with a dynamic batch axis -> ModelProto.

    Args:
        net: the eval-mode PoseNet.
        names: its output keys, in the order of the graph's outputs.
        example: (N, C, H, W) float32 example input (N >= 2: a batch of 1 would be fixed).
        opset: the ONNX opset, None for torch's default.
    """
    import contextlib
    import io
    import warnings

    import torch

    class _Outputs(torch.nn.Module):
        """The network's dict as a tuple, in the order of ``names``."""

        def __init__(self) -> None:
            super().__init__()
            self.net = net

        def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
            out = self.net(x)
            return tuple(out[n] for n in names)

    batch = torch.export.Dim("batch", min=1, max=4096)
    with warnings.catch_warnings(), contextlib.redirect_stdout(io.StringIO()):
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            _Outputs().eval(),
            (example,),
            dynamo=True,
            input_names=[INPUT_NAME],
            output_names=list(names),
            dynamic_shapes=({0: batch},),
            opset_version=opset,
            optimize=True,
            verbose=False,
        )
    if program is None:  # pragma: no cover - the dynamo exporter always returns one
        raise RuntimeError("torch.onnx.export returned no program")
    return program.model_proto


def _compare(
    net: torch.nn.Module, onnx_net: OnnxNetwork, x: torch.Tensor, tolerance: float
) -> JsonDict:
    """Both networks on ``x`` ((N, C, H, W) float32): per output, the largest absolute
    difference (raw units; mm for ``"translation"``), its value relative to the output's
    largest magnitude (at least 1), and whether every output is within ``tolerance``."""
    import torch

    with torch.no_grad():
        ref = net(x)
    got = onnx_net(x)
    check: JsonDict = {"batch": int(x.shape[0]), "tolerance": float(tolerance)}
    diffs, rel = {}, {}
    for name, r in ref.items():
        if name not in got or tuple(got[name].shape) != tuple(r.shape):
            shape = None if name not in got else tuple(got[name].shape)
            raise BinposeError(f"onnx output {name!r} is {shape}, torch's {tuple(r.shape)}")
        d = float((got[name].double() - r.double()).abs().max())
        diffs[name] = d
        rel[name] = d / max(1.0, float(r.double().abs().max()))
    check["max_abs_diff"] = diffs
    check["max_rel_diff"] = rel
    check["ok"] = all(v <= tolerance for v in rel.values()) and all(
        v == v
        for v in rel.values()  # NaN: never ok
    )
    return check


def _set_metadata(proto: ModelProto, values: dict[str, str]) -> None:
    """Replace the ``binpose.*`` entries of ``proto.metadata_props`` by ``values``.

    They go last, ``graph_sha256`` the very last: a file cut at an entry's boundary lacks
    at least that one, so the loader calls it truncated instead of loading it.
    """
    keep = [(p.key, p.value) for p in proto.metadata_props if not p.key.startswith(PREFIX)]
    del proto.metadata_props[:]
    for key, value in [*keep, *((PREFIX + k, v) for k, v in values.items())]:
        entry = proto.metadata_props.add()
        entry.key, entry.value = key, value


def export_onnx(
    checkpoint: str | Path,
    out: str | Path,
    *,
    tolerance: float = DEFAULT_TOLERANCE,
    opset: int | None = None,
    check_batch: int = 3,
    seed: int = 0,
) -> OnnxCheckpoint:
    """Export a checkpoint's network to ONNX, check it against torch, write it atomically.

    The graph takes ``"input"`` (N, C, H, W) float32 (N dynamic; C, H, W the checkpoint's
    input spec) and gives ``"rotation"`` (N, dim) raw and ``"translation"`` (N, 3) mm; the
    metadata are listed in the module docstring. Before anything is written, onnxruntime
    runs the serialised model (as :func:`load_onnx_checkpoint` would load it) on a seeded
    random batch of ``check_batch`` normalised inputs and is compared with torch.

    Args:
        checkpoint: a ``.pt`` checkpoint or ``"pretrained"``.
        out: the ``.onnx`` file to write (parent folders are created).
        tolerance: largest accepted difference per output, relative to the output's
            largest magnitude (at least 1).
        opset: ONNX opset version; None: torch's default.
        check_batch: batch size of the check (differs from the export's example batch of
            2, so the dynamic axis is exercised).
        seed: seed of the check's random input.

    Returns:
        The written model, loaded (``.export["check"]`` holds the comparison).

    Raises:
        CheckpointError: the checkpoint cannot be loaded.
        BinposeError: ``out`` is not ``.onnx``, the source is already ONNX, the exporter
            fails, or onnxruntime and torch differ beyond ``tolerance`` (nothing written).
    """

    out = Path(out)
    src = _export_source(checkpoint, out, check_batch)
    ckpt = load_checkpoint(src)
    net = ckpt.build_model("cpu")
    shape = ckpt.input_spec.shape
    proto = _export_graph(net, shape, src, opset)
    export_info = _export_info(src, proto)
    values = _metadata_values(ckpt, proto, export_info)
    _set_metadata(proto, values)
    export_info["check"] = _check_export(net, proto, out, shape, check_batch, seed, tolerance)
    values["export"] = _dumps(export_info)
    _set_metadata(proto, values)
    data = proto.SerializeToString()
    final = parse_onnx_checkpoint(data, out)
    with atomic_write(out, "wb") as fh:
        fh.write(data)
    return final


def _export_source(checkpoint: str | Path, out: Path, check_batch: int) -> Path:
    """The ``.pt`` file to export, after the arguments were checked."""
    from binpose.pretrained import resolve_checkpoint

    if not is_onnx_path(out):
        raise BinposeError(f"{out}: the ONNX output must end in .onnx")
    src = resolve_checkpoint(checkpoint)
    if is_onnx_path(src):
        raise BinposeError(f"{src}: already an ONNX model (export a .pt checkpoint)")
    if check_batch < 1:
        raise ValueError(f"check_batch must be >= 1, got {check_batch}")
    return src


def _export_graph(
    net: torch.nn.Module, shape: tuple[int, int, int], src: Path, opset: int | None
) -> ModelProto:
    """The ONNX ModelProto of ``net`` for inputs (N, C, H, W) = (N, *shape)."""
    import torch

    example = torch.zeros((2, *shape), dtype=torch.float32)
    with torch.no_grad():
        names = tuple(net(example))
    try:
        return _torch_to_onnx(net, names, example, opset)
    except Exception as exc:  # the exporter's many failure types
        raise BinposeError(f"{src}: torch.onnx.export failed: {_first_line(exc)}") from exc


def _export_info(src: Path, proto: ModelProto) -> dict[str, object]:
    """``binpose.export`` without the check: source, time, torch version, opset."""
    import datetime as dt

    import torch

    return {
        "source": str(src),
        "created": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "torch": str(torch.__version__),
        "onnx_opset": max(
            (int(o.version) for o in proto.opset_import if o.domain == ""), default=0
        ),
    }


def _dumps(value: object) -> str:
    return json.dumps(to_jsonable(value), allow_nan=True)


def _metadata_values(
    ckpt: Checkpoint, proto: ModelProto, export_info: dict[str, object]
) -> dict[str, str]:
    """The ``binpose.*`` metadata of the module docstring (without the prefix)."""
    from binpose import __version__

    return {
        "format": FORMAT,
        "version": str(__version__),
        "config": _dumps(ckpt.config_dict),
        "input_spec": _dumps(ckpt.data["input_spec"]),
        "symmetry": _dumps(ckpt.data["symmetry"]),
        "model_kwargs": _dumps(ckpt.model_kwargs),
        "fingerprint": ckpt.fingerprint,
        "metrics": _dumps(ckpt.metrics),
        "meta": _dumps(ckpt.meta),
        "export": _dumps(export_info),
        "graph_sha256": graph_fingerprint(proto),
    }


def _check_export(
    net: torch.nn.Module,
    proto: ModelProto,
    out: Path,
    shape: tuple[int, int, int],
    check_batch: int,
    seed: int,
    tolerance: float,
) -> JsonDict:
    """onnxruntime on the serialised ``proto`` against torch on a seeded random batch.

    Raises:
        BinposeError: they differ beyond ``tolerance`` (nothing is written).
    """
    import torch

    exported = parse_onnx_checkpoint(proto.SerializeToString(), out)
    gen = torch.Generator().manual_seed(seed)
    x = torch.randn((check_batch, *shape), generator=gen, dtype=torch.float32)
    check = _compare(net, exported.build_model("cpu"), x, tolerance)
    if not check["ok"]:
        worst = max(check["max_rel_diff"], key=lambda k: check["max_rel_diff"][k])
        raise BinposeError(
            f"{out}: not written: onnxruntime and torch differ by "
            f"{check['max_abs_diff'][worst]:.3g} on {worst!r} (relative "
            f"{check['max_rel_diff'][worst]:.3g} > tolerance {tolerance:g})"
        )
    return check
