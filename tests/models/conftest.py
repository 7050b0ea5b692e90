"""Fixtures for the model tests: tiny configs, and a torchvision-layout reference written here.

The reference builds ResNet state dicts from a key/shape table and runs them with
torch.nn.functional only, independently of vilam_viz.models.resnet, so the tests compare our
network against a second implementation rather than against itself.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from types import SimpleNamespace

import pytest
import torch
import torch.nn.functional as F

from vilam_viz.models.configuration_vanp import (
    ActionEncoderConfig,
    BackboneConfig,
    HistoryEncoderConfig,
    ProjectorConfig,
    StudentConfig,
    VanpConfig,
)
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.models.modeling_vilam import VilamStudent

# torchvision's resnet builders: depth -> (bottleneck?, blocks per stage)
ARCH = {18: (False, (2, 2, 2, 2)), 50: (True, (3, 4, 6, 3))}


def tiny_vanp_config(**over: object) -> VanpConfig:
    """A VANP small enough for unit tests (ResNet-18 layout at width 8, 32-d Transformer)."""
    base: dict[str, object] = {
        "backbone": BackboneConfig(depth=18, width=8, zero_init_residual=False),
        "feature_size": 32,
        "history": HistoryEncoderConfig(nhead=2, dim_feedforward=64, num_layers=2, dropout=0.0),
        "action": ActionEncoderConfig(
            d_model=16, nhead=2, dim_feedforward=32, num_layers=1, dropout=0.0
        ),
        "projector": ProjectorConfig(hidden_dim=64, out_dim=64),
        "inference": {"precision": "float32", "channels_last": False},
    }
    base.update(over)
    return VanpConfig.model_validate(base)


@pytest.fixture(autouse=True)
def _one_torch_thread() -> Iterator[None]:
    """Tiny models gain nothing from a second thread, and on a shared 2-core machine OpenMP's
    spin-waiting made these tests ~5x slower with two (measured); restored afterwards."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture
def tiny_config() -> VanpConfig:
    return tiny_vanp_config()


@pytest.fixture
def tiny_student_config() -> StudentConfig:
    return StudentConfig(rank=2, alpha=4.0, dropout=0.0, backbone_targets=["layer4.*"])


def resnet_key_shapes(
    depth: int, width: int = 64, num_classes: int | None = 1000
) -> list[tuple[str, tuple[int, ...]]]:
    """torchvision's state-dict keys and shapes for resnet{depth}, in torchvision's order."""
    bottleneck, blocks = ARCH[depth]
    exp = 4 if bottleneck else 1
    out: list[tuple[str, tuple[int, ...]]] = []

    def bn(prefix: str, c: int) -> None:
        out.extend(
            [
                (f"{prefix}.weight", (c,)),
                (f"{prefix}.bias", (c,)),
                (f"{prefix}.running_mean", (c,)),
                (f"{prefix}.running_var", (c,)),
                (f"{prefix}.num_batches_tracked", ()),
            ]
        )

    out.append(("conv1.weight", (width, 3, 7, 7)))
    bn("bn1", width)
    inplanes = width
    for s, n in enumerate(blocks):
        planes = width * 2**s
        for b in range(n):
            p = f"layer{s + 1}.{b}"
            if bottleneck:
                out.append((f"{p}.conv1.weight", (planes, inplanes, 1, 1)))
                bn(f"{p}.bn1", planes)
                out.append((f"{p}.conv2.weight", (planes, planes, 3, 3)))
                bn(f"{p}.bn2", planes)
                out.append((f"{p}.conv3.weight", (planes * exp, planes, 1, 1)))
                bn(f"{p}.bn3", planes * exp)
            else:
                out.append((f"{p}.conv1.weight", (planes, inplanes, 3, 3)))
                bn(f"{p}.bn1", planes)
                out.append((f"{p}.conv2.weight", (planes, planes, 3, 3)))
                bn(f"{p}.bn2", planes)
            if b == 0 and (s > 0 or inplanes != planes * exp):
                out.append((f"{p}.downsample.0.weight", (planes * exp, inplanes, 1, 1)))
                bn(f"{p}.downsample.1", planes * exp)
            inplanes = planes * exp
    if num_classes is not None:
        out.append(("fc.weight", (num_classes, inplanes)))
        out.append(("fc.bias", (num_classes,)))
    return out


def random_state_dict(
    table: list[tuple[str, tuple[int, ...]]], seed: int
) -> dict[str, torch.Tensor]:
    """Random tensors for a key/shape table, scaled so activations stay O(1) through 50 layers."""
    g = torch.Generator().manual_seed(seed)
    sd: dict[str, torch.Tensor] = {}
    for key, shape in table:
        leaf = key.rsplit(".", 1)[1]
        if leaf == "num_batches_tracked":
            sd[key] = torch.tensor(7, dtype=torch.int64)
        elif len(shape) == 4:
            fan_in = shape[1] * shape[2] * shape[3]
            sd[key] = torch.randn(shape, generator=g) * math.sqrt(2.0 / fan_in)
        elif key.startswith("fc."):
            sd[key] = torch.randn(shape, generator=g) * 0.02
        elif leaf == "weight":
            sd[key] = torch.rand(shape, generator=g) * 0.6 + 0.4
        elif leaf == "bias" or leaf == "running_mean":
            sd[key] = torch.randn(shape, generator=g) * 0.1
        elif leaf == "running_var":
            sd[key] = torch.rand(shape, generator=g) + 0.5
        else:  # pragma: no cover - table only has the kinds above
            raise AssertionError(key)
    return sd


def reference_resnet(
    sd: dict[str, torch.Tensor], depth: int, x: torch.Tensor, stride_on_first_conv: bool = False
) -> dict[str, torch.Tensor]:
    """torchvision ResNet forward written with torch.nn.functional over a raw state dict.

    `stride_on_first_conv=True` is the original (v1) ResNet; the tests use it to show that a
    wrong stride placement is detected.
    """
    bottleneck, blocks = ARCH[depth]

    def bn(t: torch.Tensor, p: str) -> torch.Tensor:
        return F.batch_norm(
            t,
            sd[f"{p}.running_mean"],
            sd[f"{p}.running_var"],
            sd[f"{p}.weight"],
            sd[f"{p}.bias"],
            training=False,
            eps=1e-5,
        )

    out: dict[str, torch.Tensor] = {}
    h = F.relu(bn(F.conv2d(x, sd["conv1.weight"], stride=2, padding=3), "bn1"))
    h = F.max_pool2d(h, kernel_size=3, stride=2, padding=1)
    out["stem"] = h
    for s, n in enumerate(blocks):
        for b in range(n):
            p = f"layer{s + 1}.{b}"
            stride = 2 if (s > 0 and b == 0) else 1
            idt = h
            if f"{p}.downsample.0.weight" in sd:
                idt = bn(
                    F.conv2d(h, sd[f"{p}.downsample.0.weight"], stride=stride), f"{p}.downsample.1"
                )
            if bottleneck:
                s1, s2 = (stride, 1) if stride_on_first_conv else (1, stride)
                y = F.relu(bn(F.conv2d(h, sd[f"{p}.conv1.weight"], stride=s1), f"{p}.bn1"))
                y = F.relu(
                    bn(F.conv2d(y, sd[f"{p}.conv2.weight"], stride=s2, padding=1), f"{p}.bn2")
                )
                y = bn(F.conv2d(y, sd[f"{p}.conv3.weight"]), f"{p}.bn3")
            else:
                y = F.relu(
                    bn(F.conv2d(h, sd[f"{p}.conv1.weight"], stride=stride, padding=1), f"{p}.bn1")
                )
                y = bn(F.conv2d(y, sd[f"{p}.conv2.weight"], padding=1), f"{p}.bn2")
            h = F.relu(y + idt)
        out[f"layer{s + 1}"] = h
    out["pool"] = h.mean(dim=(2, 3))
    if "fc.weight" in sd:
        out["fc"] = F.linear(out["pool"], sd["fc.weight"], sd["fc.bias"])
    return out


@pytest.fixture
def reference() -> Callable[..., dict[str, torch.Tensor]]:
    return reference_resnet


@pytest.fixture
def helpers() -> SimpleNamespace:
    """The builders above, for tests (conftest modules cannot be imported under importlib mode)."""
    return SimpleNamespace(
        key_shapes=resnet_key_shapes,
        random_state_dict=random_state_dict,
        reference=reference_resnet,
        tiny_config=tiny_vanp_config,
    )


@pytest.fixture
def noisy_pair(
    tiny_config: VanpConfig, tiny_student_config: StudentConfig
) -> Callable[[], dict[str, VanpModel | VilamStudent]]:
    """A maker of {"teacher", "student"}: a tiny teacher and a student whose LoRA B weights are
    drawn N(0, 0.3), so the merged student differs from its teacher (a new pair each call)."""

    def make() -> dict[str, VanpModel | VilamStudent]:
        teacher = VanpModel(tiny_config).eval()
        student = VilamStudent(teacher, tiny_student_config).eval()
        with torch.no_grad():
            for n, p in student.trainable_parameters().items():
                if "lora_B" in n:
                    p.normal_(0, 0.3)
        return {"teacher": teacher, "student": student}

    return make
