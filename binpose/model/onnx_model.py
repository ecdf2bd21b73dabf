"""The pose network exported to ONNX (``binpose export CK --onnx OUT.onnx``), run by onnxruntime.

An exported ``.onnx`` file is self-describing like a checkpoint: the network (input
``"input"`` (N, C, H, W) float32 with a dynamic batch axis; outputs named as the keys of
:meth:`binpose.model.network.PoseNet.forward`: ``"rotation"`` (N, dim) raw head output and,
with a translation head, ``"translation"`` (N, 3) mm, camera frame) and, in the model's
``metadata_props``, everything :class:`binpose.predictor.Predictor` needs (all values are
strings; JSON where noted)::

    binpose.format         "binpose-onnx/1"
    binpose.version        the binpose version that exported it
    binpose.config         JSON {"id", "name", "representation", "loss_label", "dim", "bin_decode"}
    binpose.input_spec     JSON InputSpec.to_dict(), as the checkpoint stores it
    binpose.symmetry       JSON SymmetryGroup.to_dict()
    binpose.model_kwargs   JSON {"in_channels", "trunk", "head", "translation"}
    binpose.fingerprint    the source checkpoint's weights fingerprint
    binpose.metrics        JSON (NaN allowed)
    binpose.meta           JSON (NaN allowed)
    binpose.export         JSON {"source", "created", "torch", "onnx_opset", "check"}
    binpose.graph_sha256   short sha256 of the serialised graph (checked on load)

:func:`load_onnx_checkpoint` reads such a file into an :class:`OnnxCheckpoint`: a
:class:`binpose.checkpoint.Checkpoint` whose descriptive parts (``config``,
``input_spec``, ``symmetry``, ``model_kwargs``, ``metrics``, ``meta``, ``fingerprint``,
``path``) are validated exactly as a ``.pt`` file's are, and whose :meth:`build_model`
returns an :class:`OnnxNetwork`: called like the torch network, run by an onnxruntime
``InferenceSession`` on the CPU. ``Predictor.from_checkpoint`` dispatches on the file's
suffix (:func:`is_onnx_path`), so an ``.onnx`` is taken wherever a checkpoint is.

Importing this module imports neither onnx nor onnxruntime (they load on first use).
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from binpose.checkpoint import Checkpoint, load_checkpoint, to_jsonable
from binpose.errors import BinposeError, CheckpointError

if TYPE_CHECKING:
    import torch
    from onnx import ModelProto

__all__ = [
    "DEFAULT_TOLERANCE",
    "FORMAT",
    "INPUT_NAME",
    "METADATA_KEYS",
    "OnnxCheckpoint",
    "OnnxNetwork",
    "export_onnx",
    "graph_fingerprint",
    "is_onnx_path",
    "load_onnx_checkpoint",
    "parse_onnx_checkpoint",
]

FORMAT = "binpose-onnx/1"
"""The format marker in ``metadata_props["binpose.format"]``."""

_FORMAT_PREFIX, _, _FORMAT_VERSION = FORMAT.rpartition("/")

INPUT_NAME = "input"
"""The network input's name in the exported graph."""

PREFIX = "binpose."

METADATA_KEYS = (
    "format",
    "version",
    "config",
    "input_spec",
    "symmetry",
    "model_kwargs",
    "fingerprint",
    "metrics",
    "meta",
    "export",
    "graph_sha256",
)
"""The keys (after the ``binpose.`` prefix) an exported model's metadata holds."""

DEFAULT_TOLERANCE = 1e-4
"""Largest accepted |onnxruntime - torch| of an export, relative to each output's largest
magnitude (at least 1): 0.12 mm on a translation of 1.2 m."""

_JSON_KEYS = ("config", "input_spec", "symmetry", "model_kwargs", "metrics", "meta", "export")


def is_onnx_path(path: str | Path) -> bool:
    """Whether ``path`` names an ONNX model (by its suffix, ``.onnx`` in any case)."""
    return Path(path).suffix.lower() == ".onnx"


def graph_fingerprint(model_proto: Any) -> str:
    """Short (16 hex digits) sha256 of an ``onnx.ModelProto``'s serialised graph."""
    data = model_proto.graph.SerializeToString(deterministic=True)
    return hashlib.sha256(data).hexdigest()[:16]


class OnnxNetwork:
    """The exported network, called like :class:`binpose.model.network.PoseNet`.

    One onnxruntime ``InferenceSession`` (CPUExecutionProvider); ``session.run`` is
    thread-safe, so one OnnxNetwork serves a thread pool (the Predictor's contract).

    Args:
        model: the serialised ONNX model.
        name: the file it came from (for error messages).
        threads: intra-op threads of the session; None takes torch's current
            ``torch.get_num_threads()`` (what the service and ``one_torch_thread`` set).

    Raises:
        CheckpointError: onnxruntime cannot build a session from the model.
    """

    def __init__(self, model: bytes, name: str | Path, threads: int | None = None) -> None:
        import onnxruntime as ort
        import torch

        self.name = str(name)
        opts = ort.SessionOptions()
        opts.intra_op_num_threads = int(threads or torch.get_num_threads())
        opts.inter_op_num_threads = 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        opts.log_severity_level = 3  # errors only
        try:
            self.session = ort.InferenceSession(
                model, sess_options=opts, providers=["CPUExecutionProvider"]
            )
        except Exception as exc:  # onnxruntime's Fail / InvalidGraph / NotImplemented
            detail = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:300]
            raise CheckpointError(f"{name}: onnxruntime cannot load the model: {detail}") from exc
        inputs = self.session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise CheckpointError(f"{name}: expected one (N, C, H, W) input, got {inputs}")
        self.input_name = inputs[0].name
        self.input_shape: tuple[Any, ...] = tuple(inputs[0].shape)
        self.output_names = [o.name for o in self.session.get_outputs()]
        self.threads = opts.intra_op_num_threads

    @property
    def has_translation(self) -> bool:
        return "translation" in self.output_names

    def eval(self) -> OnnxNetwork:
        """Itself (always in inference mode), as ``nn.Module.eval`` would."""
        return self

    def __call__(self, x: torch.Tensor) -> dict[str, torch.Tensor]:
        """Raw rotation output and translation in mm, as ``PoseNet.forward``.

        Args:
            x: (N, C, H, W) float network input (``binpose.data.prepare_input``), on the
                CPU; cast to float32.

        Returns:
            ``{"rotation": (N, dim) raw, "translation": (N, 3) mm, camera frame}``, float32
            CPU tensors; without a translation head the ``"translation"`` key is absent.

        Raises:
            ValueError: an input whose shape is not (N, C, H, W) of the exported model.
        """
        import torch

        c, h, w = self.input_shape[1:]
        if x.ndim != 4 or tuple(x.shape[1:]) != (c, h, w):
            raise ValueError(f"expected input (N, {c}, {h}, {w}), got {tuple(x.shape)}")
        feed = {self.input_name: x.detach().to("cpu", torch.float32).contiguous().numpy()}
        outputs = self.session.run(self.output_names, feed)
        return {n: torch.from_numpy(v) for n, v in zip(self.output_names, outputs, strict=True)}

    forward = __call__

    def __repr__(self) -> str:
        return f"<OnnxNetwork {self.name} input {self.input_shape}, {self.threads} thread(s)>"


@dataclass
class OnnxCheckpoint(Checkpoint):
    """An exported ``.onnx`` model, loaded: a :class:`Checkpoint` without torch weights.

    ``config``, ``input_spec``, ``symmetry``, ``model_kwargs``, ``metrics``, ``meta`` and
    ``fingerprint`` (the source checkpoint's) come from the model's metadata and are
    checked as a ``.pt`` file's; :meth:`build_model` runs the graph with onnxruntime.

    Attributes:
        path: the ``.onnx`` file.
        data: the decoded metadata, laid out as a checkpoint's (no ``weights``).
        model_bytes: the serialised model (sessions are built from it).
        export: the export record (``binpose.export``: source, created, torch, opset,
            the torch-vs-onnxruntime check).
        binpose_version: the binpose version that exported it.
    """

    model_bytes: bytes = field(default=b"", repr=False)
    export: dict[str, Any] = field(default_factory=dict)
    binpose_version: str = ""

    @property
    def state_dict(self) -> dict[str, Any]:
        raise CheckpointError(
            f"{self.path}: an exported ONNX model holds no torch weights (use the .pt it was "
            "exported from)"
        )

    @property
    def optimizer_state(self) -> dict[str, Any] | None:
        return None

    @property
    def epoch(self) -> int | None:
        return None

    @property
    def rng_state(self) -> dict[str, Any] | None:
        return None

    def build_model(self, device: str = "cpu") -> OnnxNetwork:
        """The network as an onnxruntime session on the CPU (see :class:`OnnxNetwork`).

        Raises:
            BinposeError: a device other than the CPU (onnxruntime runs this model there).
            CheckpointError: onnxruntime cannot load the model.
        """
        if str(device).split(":")[0] != "cpu":
            raise BinposeError(
                f"{self.path}: an ONNX model runs on the CPU (onnxruntime's CPU provider), "
                f"not on {device!r}; pass --device cpu or use the .pt checkpoint"
            )
        return OnnxNetwork(self.model_bytes, self.path)


def _metadata(proto: Any) -> dict[str, str]:
    return {p.key[len(PREFIX) :]: p.value for p in proto.metadata_props if p.key.startswith(PREFIX)}


def parse_onnx_checkpoint(data: bytes, path: str | Path) -> OnnxCheckpoint:
    """An :class:`OnnxCheckpoint` from a serialised model (what :func:`load_onnx_checkpoint`
    reads; ``binpose export`` checks its output with it before writing).

    Args:
        data: the ``.onnx`` file's bytes.
        path: the file they are (or will be) in, for ``path`` and error messages.

    Raises:
        CheckpointError: naming ``path``: empty, truncated or corrupt data, a model not
            written by ``binpose export``, a newer format, or bad metadata.
    """
    import onnx
    from google.protobuf.message import DecodeError

    path = Path(path)
    if not data:
        raise CheckpointError(f"{path}: empty file (expected an ONNX model from binpose export)")
    try:
        proto = onnx.load_model_from_string(data)
    except (DecodeError, ValueError, RuntimeError) as exc:
        detail = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:200]
        raise CheckpointError(
            f"{path}: cannot read the ONNX model (truncated, corrupt or not ONNX): {detail}"
        ) from exc
    meta = _metadata(proto)
    marker = meta.get("format")
    if marker is None:
        raise CheckpointError(
            f"{path}: not a binpose ONNX model (no '{PREFIX}format' metadata): a foreign or "
            f"truncated file; export a checkpoint with `binpose export CK --onnx {path.name}`"
        )
    prefix, _, version = marker.rpartition("/")
    if prefix != _FORMAT_PREFIX or not version.isdigit():
        raise CheckpointError(f"{path}: unknown model format {marker!r} (expected {FORMAT!r})")
    if int(version) > int(_FORMAT_VERSION):
        raise CheckpointError(
            f"{path}: ONNX model format {marker!r} is newer than this binpose reads "
            f"({FORMAT!r}); upgrade binpose"
        )
    missing = [PREFIX + k for k in METADATA_KEYS if k not in meta]
    if missing:
        raise CheckpointError(
            f"{path}: binpose metadata incomplete (missing {', '.join(missing)}): the file is "
            "truncated or corrupt"
        )
    actual = graph_fingerprint(proto)
    if actual != meta["graph_sha256"]:
        raise CheckpointError(
            f"{path}: graph fingerprint {actual} does not match the stored "
            f"{meta['graph_sha256']} (the file is corrupt)"
        )
    decoded: dict[str, Any] = {}
    for key in _JSON_KEYS:
        try:
            decoded[key] = json.loads(meta[key])
        except ValueError as exc:
            raise CheckpointError(f"{path}: metadata {PREFIX}{key} is not JSON ({exc})") from exc
        if not isinstance(decoded[key], dict):
            raise CheckpointError(f"{path}: metadata {PREFIX}{key} is not a JSON object")
    layout = {k: decoded[k] for k in _JSON_KEYS if k != "export"}
    ckpt = OnnxCheckpoint(
        path=path,
        data={**layout, "weights_sha256": meta["fingerprint"]},
        model_bytes=data,
        export=decoded["export"],
        binpose_version=meta["version"],
    )
    for check in ("config", "input_spec", "symmetry"):  # the .pt file's checks, now
        getattr(ckpt, check)
    return ckpt


def load_onnx_checkpoint(path: str | Path) -> OnnxCheckpoint:
    """Read and validate an ``.onnx`` file written by ``binpose export``.

    Args:
        path: the ``.onnx`` file.

    Returns:
        The :class:`OnnxCheckpoint` (no session built yet: :meth:`~OnnxCheckpoint.build_model`).

    Raises:
        CheckpointError: naming the file when it is missing, empty, truncated, corrupt, not
            written by ``binpose export``, or of a newer format.
    """
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"{path}: no such ONNX model file")
    if not path.is_file():
        raise CheckpointError(f"{path}: not a file (expected an .onnx model)")
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read ({exc.strerror or exc})") from exc
    return parse_onnx_checkpoint(data, path)


# -- export --------------------------------------------------------------------------------


def _first_line(exc: BaseException) -> str:
    lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
    return f"{type(exc).__name__}: {lines[0][:300]}" if lines else type(exc).__name__


def _torch_to_onnx(
    net: Any, names: tuple[str, ...], example: torch.Tensor, opset: int | None
) -> Any:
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


def _compare(net: Any, onnx_net: OnnxNetwork, x: torch.Tensor, tolerance: float) -> dict[str, Any]:
    """Both networks on ``x`` ((N, C, H, W) float32): per output, the largest absolute
    difference (raw units; mm for ``"translation"``), its value relative to the output's
    largest magnitude (at least 1), and whether every output is within ``tolerance``."""
    import torch

    with torch.no_grad():
        ref = net(x)
    got = onnx_net(x)
    check: dict[str, Any] = {"batch": int(x.shape[0]), "tolerance": float(tolerance)}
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


def _set_metadata(proto: Any, values: dict[str, str]) -> None:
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
    from binpose.io_utils import atomic_write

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
) -> dict[str, Any]:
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
