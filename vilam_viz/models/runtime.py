"""Runtimes for the per-frame backbone pass: torch, torch.compile, ONNX Runtime or OpenVINO."""

# Streaming spends almost all of a frame in the ResNet convolutions (the history Transformer and the
# maps are small). `BackbonePass` is that work for one or more models as one module (the shared
# leading units once, then each model's own units), whatever stages the models adapt;
# `compile_backbone` hands it to a runtime and returns a function from a float32 (B, 3, H, W) batch
# in [0, 1] to each model's layer4 output. ONNX Runtime and OpenVINO are optional extras (`pip
# install 'vilam-viz[onnx]'`, `'vilam-viz[openvino]'`); `auto` takes the fastest one that is
# installed, in the order measured by benchmarks/models.py (docs/models.md says why), and falls back
# to torch when neither is.

from __future__ import annotations

import importlib.util
import io
import logging
from collections.abc import Callable, Sequence
from typing import Any, Literal, get_args

import numpy as np
import torch
from torch import nn

from vilam_viz.errors import ModelError
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.models.resnet import ResNet

log = logging.getLogger(__name__)

Runtime = Literal["auto", "torch", "torch_compile", "onnxruntime", "openvino"]
# `auto`'s order: fastest first among those that keep float32 maps within 1e-4 (measured on the
# 2-core dev machine, benchmarks/models.py; torch.compile is never picked by `auto`: it needs a
# C compiler and minutes of warm-up, and was not faster there).
AUTO_ORDER: tuple[str, ...] = ("openvino", "onnxruntime", "torch")
_NEEDS = {"onnxruntime": ("onnxruntime", "onnx"), "openvino": ("openvino",)}
_EXTRA = {"onnxruntime": "onnx", "openvino": "openvino"}

BackboneFn = Callable[[torch.Tensor], tuple[torch.Tensor, ...]]


def runtime_available(name: str) -> bool:
    """Whether `name`'s packages are importable (torch always is)."""
    return all(importlib.util.find_spec(mod) is not None for mod in _NEEDS.get(name, ()))


def resolve_runtime(name: str) -> str:
    """`auto` -> the first installed of AUTO_ORDER; an explicit runtime must be installed."""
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


class BackbonePass(nn.Module):
    """(B, 3, H, W) in [0, 1] -> each model's layer4 output, the first `shared` units run once.

    The models' leading `shared` units must hold identical weights (`shared_unit_count`); the
    same operations as running each model's `frame_features` on its own.
    """

    def __init__(self, models: Sequence[VanpModel], shared: int) -> None:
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

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        """Normalised (B, 3, H, W) images through the backbone: the tensors the maps need."""
        x = (x - self.mean.to(x.dtype)) / self.std.to(x.dtype)
        for unit in self.trunk:
            x = unit(x)
        outs = []
        for head in self.heads:
            y = x
            for unit in head:
                y = unit(y)
            outs.append(y)
        return tuple(outs)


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


def compile_backbone(
    module: BackbonePass,
    runtime: str,
    example: torch.Tensor,
    *,
    threads: int | None = None,
    precision: str = "float32",
    channels_last: bool = True,
) -> BackboneFn:
    """A function running `module` (float32 weights) in `runtime`; features come back float32
    torch tensors (bfloat16 from torch in bfloat16). `precision` bfloat16 applies to torch and
    to OpenVINO where the CPU has native bf16 (OpenVINO falls back to f32 elsewhere); ONNX
    Runtime's CPU provider always runs float32."""
    runtime = resolve_runtime(runtime)
    threads = threads or torch.get_num_threads()
    module = module.eval().requires_grad_(False)
    n_out = len(module.heads)
    if runtime in ("torch", "torch_compile"):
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
    if runtime == "onnxruntime":
        import onnxruntime as ort

        opts = ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.log_severity_level = 3
        session = ort.InferenceSession(
            _onnx_bytes(module, example.float(), n_out), opts, providers=["CPUExecutionProvider"]
        )

        def ort_fn(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
            arr = np.ascontiguousarray(x.detach().float().numpy())
            return tuple(torch.from_numpy(o) for o in session.run(None, {"images": arr}))

        return ort_fn
    import openvino as ov

    shape = ov.PartialShape([-1, *example.shape[1:]])
    with torch.no_grad():
        model = ov.convert_model(module, example_input=example.float(), input=[shape])
    hint = "bf16" if precision == "bfloat16" else "f32"
    compiled = ov.Core().compile_model(
        model,
        "CPU",
        {
            "INFERENCE_NUM_THREADS": threads,
            "INFERENCE_PRECISION_HINT": hint,
            "PERFORMANCE_HINT": "LATENCY",
        },
    )
    request = compiled.create_infer_request()
    log.info("OpenVINO runs the backbone in %s", compiled.get_property("INFERENCE_PRECISION_HINT"))

    def ov_fn(x: torch.Tensor) -> tuple[torch.Tensor, ...]:
        arr = np.ascontiguousarray(x.detach().float().numpy())
        res = request.infer({0: arr})
        # the request reuses its output buffers: copy before the next frame
        return tuple(torch.from_numpy(np.array(res[compiled.output(i)])) for i in range(n_out))

    return ov_fn
