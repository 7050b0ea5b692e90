"""Runtimes for the per-frame backbone pass: torch, torch.compile, ONNX Runtime or OpenVINO, in
float32, bfloat16 or int8 (ONNX Runtime's static post-training quantizer, run in either runtime)."""

# Streaming spends almost all of a frame in the ResNet convolutions (the history Transformer and the
# maps are small). `BackbonePass` is that work for one or more models as one module (the shared
# leading units once, then each model's own units), whatever stages the models adapt;
# `compile_backbone` hands it to a runtime and returns a function from a float32 (B, 3, H, W) batch
# in [0, 1] to each model's layer4 output. ONNX Runtime and OpenVINO are optional extras (`pip
# install 'vilam-viz[onnx]'`, `'vilam-viz[openvino]'`); `auto` takes the fastest one that is
# installed, in the order measured by benchmarks/models.py (docs/models.md says why), and falls back
# to torch when neither is.
# int8: `quantize_backbone` exports the float32 pass to ONNX and quantizes it with ONNX Runtime's
# static quantizer (QDQ, per-channel int8 weights, uint8 activations, MinMax ranges from calibration
# images); ONNX Runtime fuses the QDQ pairs into QLinearConv, OpenVINO reads the same model and
# runs its int8 kernels. Why not NNCF: it needs scikit-learn, scipy, networkx and more beside
# OpenVINO, while the quantizer ships with onnxruntime, and one quantized model serves both.

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib.util
import io
import json
import logging
import os
import warnings
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import Any, Literal, get_args

import numpy as np
import torch
from torch import nn

from vilam_viz.errors import ModelError
from vilam_viz.models.modeling_vanp import VanpModel, native_map_size
from vilam_viz.models.resnet import ResNet

log = logging.getLogger(__name__)

Runtime = Literal["auto", "torch", "torch_compile", "onnxruntime", "openvino"]
# `auto`'s order: fastest first among those that keep float32 maps within 1e-4 (measured on the
# 2-core dev machine, benchmarks/models.py; torch.compile is never picked by `auto`: it needs a
# C compiler and minutes of warm-up, and was not faster there).
AUTO_ORDER: tuple[str, ...] = ("openvino", "onnxruntime", "torch")
# the runtimes that run the int8 model, `auto`'s order for precision int8 (benchmarks/models.py)
INT8_ORDER: tuple[str, ...] = ("onnxruntime", "openvino")
_NEEDS = {"onnxruntime": ("onnxruntime", "onnx"), "openvino": ("openvino",)}
_EXTRA = {"onnxruntime": "onnx", "openvino": "openvino"}

BackboneFn = Callable[[torch.Tensor], tuple[torch.Tensor, ...]]


def runtime_available(name: str) -> bool:
    """Whether `name`'s packages are importable (torch always is)."""
    return all(importlib.util.find_spec(mod) is not None for mod in _NEEDS.get(name, ()))


def resolve_runtime(name: str, precision: str = "float32") -> str:
    """`auto` -> the first installed of AUTO_ORDER (INT8_ORDER for int8); an explicit runtime
    must be installed, and for int8 be one that runs the quantized model."""
    if precision == "int8":
        if name == "auto":
            found = next((r for r in INT8_ORDER if runtime_available(r)), None)
            if found is None:
                raise ModelError(
                    "precision int8 needs ONNX Runtime (it quantizes the backbone): "
                    "pip install 'vilam-viz[onnx]'"
                )
            return found
        if name not in INT8_ORDER:
            raise ModelError(
                f"precision int8 runs in {' or '.join(INT8_ORDER)}, not {name!r}: "
                "set inference.runtime to one of them or auto"
            )
        if not runtime_available("onnxruntime"):
            raise ModelError(
                "precision int8 needs ONNX Runtime (it quantizes the backbone): "
                "pip install 'vilam-viz[onnx]'"
            )
    if name == "auto":
        return next(r for r in AUTO_ORDER if runtime_available(r))
    if name not in ("torch", "torch_compile", "onnxruntime", "openvino"):
        raise ModelError(
            f"unknown inference runtime {name!r}; choose from {list(get_args(Runtime))}"
        )
    if not runtime_available(name):
        raise ModelError(
            f"inference runtime {name!r} is not installed: pip install 'vilam-viz[{_EXTRA[name]}]'"
        )
    return name


class _Stem(nn.Module):
    def __init__(self, resnet: ResNet) -> None:
        super().__init__()
        self.conv1, self.bn1, self.relu, self.maxpool = (
            resnet.conv1,
            resnet.bn1,
            resnet.relu,
            resnet.maxpool,
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.maxpool(self.relu(self.bn1(self.conv1(x))))


def _unit_modules(resnet: ResNet) -> list[nn.Module]:
    """The ResNet as a chain of units: the stem, then every residual block in order."""
    units: list[nn.Module] = [_Stem(resnet)]
    for stage in ("layer1", "layer2", "layer3", "layer4"):
        units.extend(getattr(resnet, stage))
    return units


def _folded(conv: nn.Conv2d, bn: nn.BatchNorm2d) -> tuple[torch.Tensor, torch.Tensor]:
    """`bn(conv(x))` as one convolution's (weight, bias) (eval-mode BatchNorm statistics)."""
    assert bn.running_var is not None and bn.running_mean is not None
    scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
    bias = conv.bias if conv.bias is not None else torch.zeros_like(bn.running_mean)
    return conv.weight * scale[:, None, None, None], bn.bias + (bias - bn.running_mean) * scale


def _fused_conv(pairs: Sequence[tuple[nn.Conv2d, nn.BatchNorm2d]], grouped: bool) -> nn.Conv2d:
    """Several models' conv + BatchNorm as one convolution: their outputs side by side in the
    channels; `grouped`: each model reads its own block of input channels (groups = models)."""
    folded = [_folded(c, b) for c, b in pairs]
    first = pairs[0][0]
    n = len(pairs)
    groups = n * first.groups if grouped else first.groups
    conv = nn.Conv2d(
        first.in_channels * (n if grouped else 1),
        first.out_channels * n,
        first.kernel_size,  # type: ignore[arg-type]
        stride=first.stride,  # type: ignore[arg-type]
        padding=first.padding,  # type: ignore[arg-type]
        dilation=first.dilation,  # type: ignore[arg-type]
        groups=groups,
        bias=True,
    )
    with torch.no_grad():
        conv.weight.copy_(torch.cat([w for w, _ in folded]))
        assert conv.bias is not None
        conv.bias.copy_(torch.cat([b for _, b in folded]))
    return conv


class _FusedBlock(nn.Module):
    """One residual block of every model at once (BatchNorm folded): the models' channels side by
    side, their convolutions grouped, so the small late-stage grids run as one wider convolution
    instead of one per model. `shared_input`: all models read the same input (the trunk's)."""

    def __init__(self, blocks: Sequence[nn.Module], shared_input: bool) -> None:
        super().__init__()
        b0 = blocks[0]
        self.n = len(blocks)
        self.shared_input = shared_input
        names = ["conv1", "conv2", "conv3"] if hasattr(b0, "conv3") else ["conv1", "conv2"]
        self.convs = nn.ModuleList(
            _fused_conv(
                [(getattr(b, c), getattr(b, "bn" + c[-1])) for b in blocks],
                grouped=not (shared_input and i == 0),
            )
            for i, c in enumerate(names)
        )
        self.down: nn.Conv2d | None = None
        if b0.downsample is not None:
            downs: list[Any] = [b.downsample for b in blocks]  # Sequential(conv, BatchNorm)
            self.down = _fused_conv([(d[0], d[1]) for d in downs], grouped=not shared_input)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """(B, C or n·C, h, w) -> (B, n·C', h', w'), the models' outputs side by side."""
        if self.down is not None:
            identity = self.down(x)
        else:
            identity = x.repeat(1, self.n, 1, 1) if self.shared_input else x
        out = x
        for i, conv in enumerate(self.convs):
            out = conv(out)
            if i < len(self.convs) - 1:
                out = torch.relu(out)
        return torch.relu(out + identity)


class BackbonePass(nn.Module):
    """(B, 3, H, W) in [0, 1] -> each model's layer4 output, the first `shared` units run once.

    The models' leading `shared` units must hold identical weights (`shared_unit_count`); the
    same operations as running each model's `frame_features` on its own.
    """

    def __init__(
        self, models: Sequence[VanpModel], shared: int, *, fuse_heads: bool = False
    ) -> None:
        super().__init__()
        first = models[0]
        self.mean: torch.Tensor
        self.std: torch.Tensor
        self.register_buffer("mean", torch.as_tensor(first.pixel_mean).detach().clone())
        self.register_buffer("std", torch.as_tensor(first.pixel_std).detach().clone())
        chains = [_unit_modules(m.visual_encoder) for m in models]
        self.shared = shared
        self.trunk = nn.ModuleList(chains[0][:shared])
        self.heads: list[nn.ModuleList] = [nn.ModuleList(c[shared:]) for c in chains]
        for i, head in enumerate(self.heads):
            self.add_module(f"head{i}", head)
        # fuse_heads: the models' own units as one chain of grouped convolutions (BatchNorm
        # folded; the same maps to float rounding), for runtimes where one wider convolution on
        # layer4's small grid beats one per model (benchmarks/models.py --profile measures it)
        self.fused: nn.ModuleList | None = None
        if fuse_heads and len(models) > 1 and self.heads[0] and shared > 0:
            self.fused = nn.ModuleList(
                _FusedBlock([h[k] for h in self.heads], shared_input=k == 0)
                for k in range(len(self.heads[0]))
            )

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Normalised (B, 3, H, W) images through the backbone: the tensors the maps need."""
        x = (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)
        for unit in self.trunk:
            x = unit(x)
        if self.fused is not None:
            for block in self.fused:
                x = block(x)
            return tuple(x.chunk(len(self.heads), dim=1))
        outs = []
        for head in self.heads:
            y = x
            for unit in head:
                y = unit(y)
            outs.append(y)
        return tuple(outs)


class FramePass(nn.Module):
    """One streamed frame of every model as one graph: the backbone pass (`BackbonePass`), then
    each model's frame embedding, history Transformer and maps (VANP's, the history map, and a
    motion student's motion map).

    Inputs: `images` (1, 3, H, W) in [0, 1], then per model `history` (1, n, d), its cached
    embeddings of the selected history frames, oldest first, and `newest` (1, n, 1), 1.0 where
    that history slot is the frame being added (its embedding is computed here, so the caller
    cannot supply it; those rows of `history` are ignored), and for a model with a motion head
    `past` (1, n, C, h, w), the cached layer4 outputs of the same frames (the `newest` rows
    ignored likewise). Outputs, per model in turn: the new frame's embedding (1, d), the VANP map
    (1, h, w) and the history map (1, h, w), and for a motion head the new frame's layer4 output
    (1, C, h, w), which the caller caches, and the motion map (1, h·s, w·s). A DetailHead (it
    reads layer3) is not covered.
    """

    def __init__(self, models: Sequence[VanpModel], shared: int) -> None:
        super().__init__()
        if any(m.detail_head is not None for m in models):
            raise ModelError("FramePass: a model with a layer3 detail head needs the torch pass")
        self.backbone = BackbonePass(models, shared)
        self.models = nn.ModuleList(models)
        self._typed: list[VanpModel] = list(models)  # the same modules, for the type checker
        self.motion = [m.motion_head is not None for m in models]

    @property
    def n_outputs(self) -> int:
        """How many arrays a call returns (3 a model, 5 with a motion head)."""
        return sum(5 if m else 3 for m in self.motion)

    def forward(self, images: torch.Tensor, *inputs: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """images, (history, newest[, past]) per model -> (embedding, vanp map, history map[,
        layer4 output, motion map]) per model."""
        feats = self.backbone(images)
        out: list[torch.Tensor] = []
        pos = 0
        for model, f, motion in zip(self._typed, feats, self.motion, strict=True):
            history, newest = inputs[pos], inputs[pos + 1]
            pos += 2
            emb = model.embed(f)  # (1, d)
            hist = history * (1.0 - newest) + emb[:, None, :] * newest
            cls = model.encode_history(hist)
            out += [emb, model.vanp_map(f), model.history_map(f, cls)]
            if motion:
                mask = newest[:, :, :, None, None]  # (1, n, 1, 1, 1)
                past = inputs[pos] * (1.0 - mask) + f[:, None] * mask
                pos += 1
                out += [f, model.motion_map(past, cls)]
        return tuple(out)


def _onnx_bytes(module: nn.Module, example: torch.Tensor, n_out: int) -> bytes:
    buf = io.BytesIO()
    outputs = [f"features{i}" for i in range(n_out)]
    target: Any = buf  # the exporter writes to file-like objects too
    torch.onnx.export(
        module,
        (example,),
        target,
        opset_version=17,
        dynamo=False,
        input_names=["images"],
        output_names=outputs,
        dynamic_axes={"images": {0: "batch"}, **{o: {0: "batch"} for o in outputs}},
    )
    return buf.getvalue()


def frame_example(module: FramePass, size: tuple[int, int]) -> tuple[torch.Tensor, ...]:
    """Example inputs of `module` for one frame of `size` (H, W): the image, then per model a
    history of random embeddings and a `newest` mask taking the new frame in the last slot."""
    g = torch.Generator().manual_seed(0)
    out: list[torch.Tensor] = [torch.rand(1, 3, *size, generator=g)]
    for m, motion in zip(module._typed, module.motion, strict=True):
        n, d = m.cfg.obs_len, int(m.ctx_token_emb.shape[-1])
        newest = torch.zeros(1, n, 1)
        newest[0, -1] = 1.0
        out += [torch.randn(1, n, d, generator=g), newest]
        if motion:
            out.append(torch.randn(1, n, *past_shape(m), generator=g))
    return tuple(out)


def past_shape(model: VanpModel) -> tuple[int, int, int]:
    """(C, h, w) of one cached layer4 output of `model` (a `FramePass` `past` row)."""
    return (model.feature_channels, *native_map_size(model.cfg))


def _frame_names(motion: Sequence[bool]) -> tuple[list[str], list[str]]:
    """A `FramePass`'s input and output names, given which models have a motion head."""
    ins, outs = ["images"], []
    for i, m in enumerate(motion):
        ins += [f"history{i}", f"newest{i}", *([f"past{i}"] if m else [])]
        outs += [f"embedding{i}", f"vanp_map{i}", f"history_map{i}"]
        outs += [f"features{i}", f"motion_map{i}"] if m else []
    return ins, outs


def export_frame_onnx(module: FramePass, example: Sequence[torch.Tensor]) -> bytes:
    """`module` (float32, eval) as an ONNX model with static batch-1 shapes (opset 17)."""
    module = module.eval().requires_grad_(False)
    ins, outs = _frame_names(module.motion)

    def build() -> bytes:
        buf = io.BytesIO()
        target: Any = buf  # torch's stubs name paths only; the exporter takes a file object too
        with _plain_attention():
            torch.onnx.export(
                module,
                tuple(t.float() for t in example),
                target,
                opset_version=17,
                dynamo=False,
                input_names=ins,
                output_names=outs,
            )
        return buf.getvalue()

    return exported("frame", module, example, build)


@contextlib.contextmanager
def _plain_attention() -> Iterator[None]:
    """Trace nn.MultiheadAttention as its plain operations, not the fused eval-mode kernel: the
    ONNX exporter has no form for the kernel, and OpenVINO ran the paper pair's frame graph
    traced from the plain ops in 50.2 ms against 54.2 (1 thread, load 2.7, 40 runs
    interleaved, 2026-12-24). Tracing warnings about the constant history length are hidden."""
    fastpath = torch.backends.mha.get_fastpath_enabled()
    torch.backends.mha.set_fastpath_enabled(False)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", torch.jit.TracerWarning)
            yield
    finally:
        torch.backends.mha.set_fastpath_enabled(fastpath)


FrameFn = Callable[[Sequence[np.ndarray]], list[np.ndarray]]


def compile_frame(
    module: FramePass,
    runtime: str,
    example: Sequence[torch.Tensor],
    *,
    threads: int | None = None,
    onnx_model: bytes | None = None,
    options: dict[str, Any] | None = None,
) -> FrameFn:
    """A function running `module` (float32 weights) in ONNX Runtime or OpenVINO in one call:
    float32 numpy inputs in `FramePass`'s order -> its outputs as float32 numpy arrays (copies).
    Shapes are static (batch 1). `onnx_model`: the model to run instead of a float32 export
    (e.g. the int8 one from `quantize_onnx`); `options` as in `compile_backbone`."""
    if runtime not in ("onnxruntime", "openvino"):
        raise ModelError(f"the whole-frame graph runs in ONNX Runtime or OpenVINO, not {runtime!r}")
    threads = threads or torch.get_num_threads()
    module = module.eval().requires_grad_(False)
    n_out = module.n_outputs
    if runtime == "onnxruntime":
        session = ort_session(
            onnx_model if onnx_model is not None else export_frame_onnx(module, example),
            threads,
            options,
        )
        names = [i.name for i in session.get_inputs()]

        def ort_frame(inputs: Sequence[np.ndarray]) -> list[np.ndarray]:
            return list(session.run(None, dict(zip(names, inputs, strict=True))))

        return ort_frame
    import openvino as ov

    core = ov.Core()
    if onnx_model is not None:
        model = core.read_model(onnx_model)
    else:
        shapes = [ov.PartialShape(list(t.shape)) for t in example]
        with torch.no_grad(), _plain_attention():
            model = ov.convert_model(
                module, example_input=tuple(t.float() for t in example), input=shapes
            )
    props: dict[str, Any] = {
        "INFERENCE_NUM_THREADS": threads,
        "INFERENCE_PRECISION_HINT": "f32",
        "PERFORMANCE_HINT": "LATENCY",
    }
    if any(module.motion):
        # OpenVINO 2026.5's CPU plugin crashed (SIGSEGV in compile_model) on the MotionHead's
        # read-out with its subgraph JIT ("snippets") on, from torch or from ONNX alike
        props["SNIPPETS_MODE"] = "DISABLE"
    props.update(options or {})
    compiled = core.compile_model(model, "CPU", props)
    request = compiled.create_infer_request()
    outputs = [compiled.output(i) for i in range(n_out)]

    def ov_frame(inputs: Sequence[np.ndarray]) -> list[np.ndarray]:
        # the inputs are read in place (contiguous float32); the outputs are copied, as the
        # request reuses its buffers for the next frame
        res = request.infer(list(inputs), share_inputs=True)
        return [np.array(res[o]) for o in outputs]

    return ov_frame


def export_onnx(module: BackbonePass, example: torch.Tensor) -> bytes:
    """`module` (float32, eval) as an ONNX model (opset 17, batch axis dynamic; BatchNorm folded
    into the convolutions by the exporter)."""
    module = module.eval().requires_grad_(False)
    x = example.float()
    return exported("backbone", module, [x], lambda: _onnx_bytes(module, x, len(module.heads)))


class _Calibration:
    """ONNX Runtime's CalibrationDataReader over a (B, 3, H, W) batch, one image at a time."""

    def __init__(self, images: torch.Tensor, extra: Sequence[torch.Tensor] = ()) -> None:
        # `extra`: a whole-frame graph's history inputs (`FramePass`), the same for every image
        names, _ = _frame_names([False] * (len(extra) // 2))  # (int8: no motion heads)
        fixed = {n: t.float().numpy() for n, t in zip(names[1:], extra, strict=False)}
        self._items = [{"images": x[None].float().numpy(), **fixed} for x in images]
        self._next = 0

    def get_next(self) -> dict[str, np.ndarray] | None:
        """The next calibration input, None when all were given."""
        if self._next >= len(self._items):
            return None
        self._next += 1
        return self._items[self._next - 1]

    def rewind(self) -> None:
        """Start again from the first image."""
        self._next = 0


# The quantized models kept on disk (`quantize_onnx`): VILAM_INT8_CACHE names the folder ("" or
# "off": no cache); by default $XDG_CACHE_HOME/vilam-viz/int8 (~/.cache/...), never the project.
INT8_CACHE_ENV = "VILAM_INT8_CACHE"
# entries kept, the most recently used (a paper-pair frame graph is about 108 MB)
INT8_CACHE_KEEP = 8
_CACHE_MAGIC = b"vilam-int8-cache 1\n"


def _cache_dir(env: str, name: str) -> Path | None:
    """The folder `env` names ("", "off", "0" or "none": no cache), else
    $XDG_CACHE_HOME/vilam-viz/`name` (~/.cache/vilam-viz/`name`), never the project."""
    raw = os.environ.get(env)
    if raw is not None:
        return None if raw.strip().lower() in ("", "off", "0", "none") else Path(raw).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "vilam-viz" / name


def int8_cache_dir() -> Path | None:
    """The folder of cached int8 models (None: caching off, VILAM_INT8_CACHE set to "" or off)."""
    return _cache_dir(INT8_CACHE_ENV, "int8")


def _cache_key(model: bytes, inputs: Sequence[torch.Tensor], settings: dict[str, Any]) -> str:
    """sha256 of everything that determines a quantized model: the float32 ONNX model (its
    weights, shapes and graph), the calibration inputs, the quantizer's settings and the
    versions of the packages that export and quantize it."""
    import onnx
    import onnxruntime

    h = hashlib.sha256()
    versions = (
        f"onnxruntime {onnxruntime.__version__} onnx {onnx.__version__} torch {torch.__version__}"
    )
    for text in (_CACHE_MAGIC.decode(), versions, json.dumps(settings, sort_keys=True)):
        h.update(text.encode() + b"\0")
    h.update(hashlib.sha256(model).digest())
    for t in inputs:
        arr = np.ascontiguousarray(t.detach().float().numpy())
        h.update(f"{arr.shape}".encode() + b"\0" + hashlib.sha256(arr.tobytes()).digest())
    return h.hexdigest()


def _read_cached(path: Path, what: str = "int8", redo: str = "quantizing") -> bytes | None:
    """The model in cache entry `path`; None if there is none; a corrupt one (cut short, bytes
    changed) is reported and None returned, so it is rebuilt."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as err:
        log.warning("%s cache entry %s unreadable (%s): %s again", what, path, err, redo)
        return None
    n = len(_CACHE_MAGIC)
    payload = data[n + 32 :]
    if data[:n] != _CACHE_MAGIC or hashlib.sha256(payload).digest() != data[n : n + 32]:
        log.warning("%s cache entry %s is corrupt: %s again and replacing it", what, path, redo)
        return None
    with contextlib.suppress(OSError):
        os.utime(path)  # recently used: kept by `_prune_cache`
    return payload


def _prune_cache(folder: Path, keep: int) -> None:
    """Remove all but the `keep` most recently used entries of `folder`."""
    entries = []
    for p in folder.glob("*.onnx"):
        with contextlib.suppress(OSError):
            entries.append((p.stat().st_mtime_ns, p))
    for _, p in sorted(entries, reverse=True)[keep:]:
        with contextlib.suppress(OSError):
            p.unlink()


def _write_cached(path: Path, model: bytes, what: str = "int8", keep: int | None = None) -> None:
    """Keep `model` as cache entry `path` (written under a temporary name, then renamed), and
    the `keep` most recently used entries of its folder (default INT8_CACHE_KEEP)."""
    from vilam_viz.config import atomic_write_bytes

    try:  # (atomic_write_bytes makes the folder)
        atomic_write_bytes(path, _CACHE_MAGIC + hashlib.sha256(model).digest() + model)
    except OSError as err:
        log.warning("%s cache entry %s not written (%s)", what, path, err)
        return
    _prune_cache(path.parent, INT8_CACHE_KEEP if keep is None else keep)


# The float32 ONNX models exported from torch, kept on disk the same way (`exported`):
# VILAM_ONNX_CACHE names the folder ("" or "off": none), by default $XDG_CACHE_HOME/vilam-viz/onnx.
# torch.onnx.export takes seconds (the sample teacher's ONNX Runtime stream built in 1.95 s
# without this cache, 0.31 s with it); a later run, or another worker, reads the same bytes.
ONNX_CACHE_ENV = "VILAM_ONNX_CACHE"
ONNX_CACHE_KEEP = 8
_MODELS_DIR = Path(__file__).resolve().parent


def onnx_cache_dir() -> Path | None:
    """The folder of cached float32 exports (None: caching off, VILAM_ONNX_CACHE "" or off)."""
    return _cache_dir(ONNX_CACHE_ENV, "onnx")


@functools.cache
def _models_source_digest() -> bytes:
    """sha256 over every source file of `vilam_viz/models/` (read once a process)."""
    h = hashlib.sha256()
    for src in sorted(_MODELS_DIR.glob("*.py")):
        h.update(src.name.encode() + b"\0" + hashlib.sha256(src.read_bytes()).digest())
    return h.digest()


def _export_key(kind: str, module: nn.Module, inputs: Sequence[torch.Tensor]) -> str:
    """sha256 of everything an export depends on: the torch version (its exporter), the source
    of every module of this package's models (the forward code traced), the module's contents
    (`_module_contents`: settings, parameters, buffers, plain values) and the example inputs
    (shapes and values). Deliberately wide: a change to any models source file misses."""
    h = hashlib.sha256()
    for text in (_CACHE_MAGIC.decode(), f"torch {torch.__version__}", kind):
        h.update(text.encode() + b"\0")
    h.update(_models_source_digest())
    for name, item in _module_contents(module):
        if isinstance(item, torch.Tensor):
            arr = np.ascontiguousarray(item.detach().cpu().numpy())
            head = f"{name} {arr.dtype} {arr.shape}".encode()
            h.update(head + b"\0" + hashlib.sha256(arr.tobytes()).digest())
        else:
            h.update(f"{name} {item}".encode() + b"\0")
    for t in inputs:
        arr = np.ascontiguousarray(t.detach().float().cpu().numpy())
        h.update(f"{arr.shape}".encode() + b"\0" + hashlib.sha256(arr.tobytes()).digest())
    return h.hexdigest()


def _module_contents(module: nn.Module) -> Iterator[tuple[str, object]]:
    """What a traced `module` can depend on, in a fixed order with its path: each module's class
    and settings (`extra_repr`), its parameters, buffers, plain tensors and plain values (ints,
    floats, bools, strings), through its registered submodules and through modules or tensors
    kept in plain lists or tuples, where `state_dict` would not look (FramePass keeps its models
    in one as well as registered: each module is visited once)."""
    seen: set[int] = set()
    todo: list[tuple[str, object]] = [("", module)]
    while todo:
        path, obj = todo.pop(0)
        if isinstance(obj, list | tuple):
            for i, v in enumerate(obj):
                if isinstance(v, torch.Tensor):
                    yield f"{path}[{i}]", v
                elif isinstance(v, nn.Module | list | tuple):
                    todo.append((f"{path}[{i}]", v))
            continue
        if not isinstance(obj, nn.Module) or id(obj) in seen:
            continue
        seen.add(id(obj))
        yield f"{path}:class", f"{type(obj).__qualname__}({obj.extra_repr()})"
        for name, value in vars(obj).items():
            where = f"{path}.{name}"
            if name in ("_parameters", "_buffers"):
                yield from ((f"{path}.{k}", t) for k, t in value.items() if t is not None)
            elif name == "_modules":
                todo += [(f"{path}.{k}", m) for k, m in value.items() if m is not None]
            elif isinstance(value, torch.Tensor):
                yield where, value
            elif isinstance(value, bool | int | float | str) or value is None:
                yield where, repr(value)
            elif isinstance(value, list | tuple):
                if all(isinstance(v, bool | int | float | str) for v in value):
                    yield where, repr(value)
                else:
                    todo.append((where, value))


def exported(
    kind: str, module: nn.Module, inputs: Sequence[torch.Tensor], build: Callable[[], bytes]
) -> bytes:
    """`build()`'s ONNX bytes for `module` on `inputs`, read from `onnx_cache_dir()` when an
    export of the same module, weights, inputs, code and torch was kept there (`_export_key`);
    else built and kept. The bytes are the same either way, so is everything built on them."""
    folder = onnx_cache_dir()
    if folder is None:
        return build()
    path = folder / f"{_export_key(kind, module, inputs)}.onnx"
    hit = _read_cached(path, "ONNX export", "exporting")
    if hit is not None:
        log.info("ONNX export read from the cache: %s", path)
        return hit
    model = build()
    _write_cached(path, model, "ONNX export", ONNX_CACHE_KEEP)
    return model


def quantize_onnx(
    model: bytes,
    calibration: torch.Tensor,
    *,
    op_types: Sequence[str] | None = ("Conv",),
    method: str = "MinMax",
    exclude: Sequence[str] = (),
    extra_inputs: Sequence[torch.Tensor] = (),
) -> bytes:
    """The float32 ONNX `model` quantized to int8 by ONNX Runtime's static quantizer.

    QDQ format, per-channel symmetric int8 weights with a reduced (7-bit) range, asymmetric uint8
    activations with MinMax ranges over the calibration images (B, 3, H, W) in [0, 1]. The
    reduced weight range keeps AVX2's u8×s8 pair sums (`vpmaddubsw`) from saturating, so CPUs with
    and without VNNI compute the same integers. The result is kept in `int8_cache_dir()` under a
    digest of everything that determines it (`_cache_key`) and read from there next time.
    """
    if calibration.ndim != 4 or len(calibration) == 0:
        raise ModelError(
            f"int8 calibration needs a (B, 3, H, W) batch of images, got {tuple(calibration.shape)}"
        )
    settings = {
        "op_types": None if op_types is None else list(op_types),
        "method": method,
        "exclude": list(exclude),
    }
    folder = int8_cache_dir()
    path = None
    if folder is not None:
        path = folder / f"{_cache_key(model, [calibration, *extra_inputs], settings)}.onnx"
        hit = _read_cached(path)
        if hit is not None:
            log.info("int8 model read from the cache: %s", path)
            return hit
    quantized = _quantize(model, calibration, op_types, method, exclude, extra_inputs)
    if path is not None:
        _write_cached(path, quantized)
    return quantized


def _quantize(
    model: bytes,
    calibration: torch.Tensor,
    op_types: Sequence[str] | None,
    method: str,
    exclude: Sequence[str],
    extra_inputs: Sequence[torch.Tensor],
) -> bytes:
    """ONNX Runtime's static quantizer on `model` (`quantize_onnx`'s work, uncached)."""
    import tempfile

    from onnxruntime.quantization import CalibrationMethod, QuantFormat, QuantType, quantize_static
    from onnxruntime.quantization.shape_inference import quant_pre_process

    with tempfile.TemporaryDirectory(prefix="vilam-int8-") as tmp:
        raw, src, dst = (Path(tmp) / f"{n}.onnx" for n in ("float32", "prepared", "int8"))
        raw.write_bytes(model)
        # ORT's recommended pre-processing: shape inference and graph optimisation (folds the
        # exporter's Identity nodes, so every bias is an initializer the quantizer can fold)
        quant_pre_process(raw, src, skip_symbolic_shape=True)
        quantize_static(
            src,
            dst,
            _Calibration(calibration, extra_inputs),  # duck-typed CalibrationDataReader
            quant_format=QuantFormat.QDQ,
            per_channel=True,
            reduce_range=True,
            activation_type=QuantType.QUInt8,
            weight_type=QuantType.QInt8,
            op_types_to_quantize=list(op_types) if op_types is not None else None,
            nodes_to_exclude=_matching_nodes(src, exclude),
            calibrate_method=getattr(CalibrationMethod, method),
            extra_options={"WeightSymmetric": True, "ActivationSymmetric": False},
        )
        return dst.read_bytes()


def _matching_nodes(path: Any, patterns: Sequence[str]) -> list[str]:
    """Names of the graph's nodes matching any fnmatch pattern (e.g. `/head*`: layer4)."""
    if not patterns:
        return []
    import fnmatch

    import onnx

    names = [n.name for n in onnx.load(str(path)).graph.node]
    return [n for n in names if any(fnmatch.fnmatchcase(n, p) for p in patterns)]


def stem_patterns(shared: int) -> list[str]:
    """fnmatch patterns of the stem's nodes in an exported pass (`BackbonePass` or `FramePass`):
    in the shared trunk's first unit, or in each model's first when nothing is shared."""
    return ["*/trunk.0/*"] if shared > 0 else ["*/head*.0/*"]


def quantize_backbone(
    module: BackbonePass,
    example: torch.Tensor,
    calibration: torch.Tensor,
    *,
    float_stem: bool = True,
) -> bytes:
    """`module` exported to ONNX and quantized to int8 (`quantize_onnx`): the QDQ model bytes.
    `float_stem`: the stem's 7×7 convolution stays float32 (docs/models.md: it halved the paper
    pair's map difference for 1.3 % of the FLOPs)."""
    exclude = stem_patterns(module.shared) if float_stem else []
    return quantize_onnx(export_onnx(module, example), calibration, exclude=exclude)


def quantize_frame(
    module: FramePass,
    example: Sequence[torch.Tensor],
    calibration: torch.Tensor,
    *,
    float_stem: bool = True,
) -> bytes:
    """`module`'s whole-frame graph quantized as `quantize_backbone` does (the convolutions; the
    heads stay float32), calibrated on the images (B, 3, H, W); the history inputs, which never
    reach a convolution, are the example's."""
    model = export_frame_onnx(module, example)
    exclude = stem_patterns(module.backbone.shared) if float_stem else []
    return quantize_onnx(model, calibration, exclude=exclude, extra_inputs=example[1:])


def ort_session(
    model: bytes, threads: int, options: dict[str, Any] | None = None
) -> Any:  # onnxruntime.InferenceSession (optional extra)
    """An ONNX Runtime CPU session for `model`. `options`: `graph_optimization_level`
    (`disable`, `basic`, `extended`, `all`; default all), `allow_spinning` (bool; ORT's default
    spins), `execution_mode` (`sequential`, `parallel`), `optimized_model_filepath`
    (where ORT writes the graph it runs, for inspection)."""
    import onnxruntime as ort

    options = dict(options or {})
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.log_severity_level = 3
    levels = {
        "disable": ort.GraphOptimizationLevel.ORT_DISABLE_ALL,
        "basic": ort.GraphOptimizationLevel.ORT_ENABLE_BASIC,
        "extended": ort.GraphOptimizationLevel.ORT_ENABLE_EXTENDED,
        "all": ort.GraphOptimizationLevel.ORT_ENABLE_ALL,
    }
    opts.graph_optimization_level = levels[options.pop("graph_optimization_level", "all")]
    if "allow_spinning" in options:
        spin = "1" if options.pop("allow_spinning") else "0"
        opts.add_session_config_entry("session.intra_op.allow_spinning", spin)
    if "execution_mode" in options:
        mode = options.pop("execution_mode")
        opts.execution_mode = (
            ort.ExecutionMode.ORT_PARALLEL
            if mode == "parallel"
            else ort.ExecutionMode.ORT_SEQUENTIAL
        )
    if "optimized_model_filepath" in options:
        opts.optimized_model_filepath = str(options.pop("optimized_model_filepath"))
    if "enable_profiling" in options:
        opts.enable_profiling = bool(options.pop("enable_profiling"))
        opts.profile_file_prefix = str(options.pop("profile_file_prefix", "ort_profile"))
    if options:
        raise ModelError(f"unknown ONNX Runtime options {sorted(options)}")
    return ort.InferenceSession(model, opts, providers=["CPUExecutionProvider"])


def compile_backbone(
    module: BackbonePass,
    runtime: str,
    example: torch.Tensor,
    *,
    threads: int | None = None,
    precision: str = "float32",
    channels_last: bool = True,
    calibration: torch.Tensor | None = None,
    onnx_model: bytes | None = None,
    options: dict[str, Any] | None = None,
) -> BackboneFn:
    """A function running `module` (float32 weights) in `runtime`; features come back float32
    torch tensors (bfloat16 from torch in bfloat16). `precision` bfloat16 applies to torch and
    to OpenVINO where the CPU has native bf16 (OpenVINO falls back to f32 elsewhere); ONNX
    Runtime's CPU provider runs it in float32. `precision` int8 (ONNX Runtime or OpenVINO)
    quantizes the pass on `calibration` images (`quantize_backbone`), unless `onnx_model`
    already holds the model to run (float32 or quantized ONNX bytes, e.g. made once and shared
    by several sessions). `options`: ONNX Runtime session options (`ort_session`) or OpenVINO
    compile properties (e.g. `PERFORMANCE_HINT`, `NUM_STREAMS`), over the defaults."""
    runtime = resolve_runtime(runtime, precision)
    threads = threads or torch.get_num_threads()
    module = module.eval().requires_grad_(False)
    if precision == "int8" and onnx_model is None:
        if calibration is None:
            raise ModelError("precision int8 needs calibration images to quantize the backbone")
        onnx_model = quantize_backbone(module, example, calibration)
    if runtime in ("torch", "torch_compile"):
        return _torch_backbone(module, runtime, precision, channels_last)
    if runtime == "onnxruntime":
        return _ort_backbone(module, example, threads, onnx_model, options)
    return _openvino_backbone(module, example, threads, precision, onnx_model, options)


def _torch_backbone(
    module: BackbonePass, runtime: str, precision: str, channels_last: bool
) -> BackboneFn:
    """The torch (or torch.compile) runner: weights and inputs in `precision`'s dtype/layout."""
    dtype = torch.bfloat16 if precision == "bfloat16" else torch.float32
    module = module.to(dtype)
    if channels_last:
        module = module.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
    run: Callable[[torch.Tensor], tuple[torch.Tensor, ...]] = module
    if runtime == "torch_compile":
        run = torch.compile(module, dynamic=False)

    def torch_fn(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        x = x.to(dtype)
        if channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        with torch.inference_mode():
            return tuple(run(x))

    return torch_fn


def _ort_backbone(
    module: BackbonePass,
    example: torch.Tensor,
    threads: int,
    onnx_model: bytes | None,
    options: dict[str, Any] | None,
) -> BackboneFn:
    """The ONNX Runtime runner: `onnx_model`, else a float32 export of `module`, in a session."""
    session = ort_session(
        onnx_model if onnx_model is not None else export_onnx(module, example),
        threads,
        options,
    )

    def ort_fn(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        arr = np.ascontiguousarray(x.detach().float().numpy())
        return tuple(torch.from_numpy(o) for o in session.run(None, {"images": arr}))

    return ort_fn


def _openvino_backbone(
    module: BackbonePass,
    example: torch.Tensor,
    threads: int,
    precision: str,
    onnx_model: bytes | None,
    options: dict[str, Any] | None,
) -> BackboneFn:
    """The OpenVINO runner: `onnx_model` or `module` converted, compiled for the CPU."""
    import openvino as ov

    n_out = len(module.heads)
    core = ov.Core()
    if onnx_model is not None:  # the QDQ int8 model (or a float32 export): OpenVINO's ONNX reader
        model = core.read_model(onnx_model)
    else:
        shape = ov.PartialShape([-1, *example.shape[1:]])
        with torch.no_grad():
            model = ov.convert_model(module, example_input=example.float(), input=[shape])
    hint = "bf16" if precision == "bfloat16" else "f32"  # int8 comes from the QDQ nodes
    props: dict[str, Any] = {
        "INFERENCE_NUM_THREADS": threads,
        "INFERENCE_PRECISION_HINT": hint,
        "PERFORMANCE_HINT": "LATENCY",
    }
    props.update(options or {})
    compiled = core.compile_model(model, "CPU", props)
    request = compiled.create_infer_request()
    log.info("OpenVINO runs the backbone in %s", compiled.get_property("INFERENCE_PRECISION_HINT"))

    def ov_fn(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        arr = np.ascontiguousarray(x.detach().float().numpy())
        res = request.infer({0: arr})
        # the request reuses its output buffers: copy before the next frame
        return tuple(torch.from_numpy(np.array(res[compiled.output(i)])) for i in range(n_out))

    return ov_fn
