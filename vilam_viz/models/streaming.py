"""Streaming inference: maps for each new camera frame, one backbone pass per frame and model."""

# A per-recording cache keeps each frame's embedding, so the history Transformer's n inputs (sampled
# at `history_rate_hz` from a camera stream of any rate) cost nothing to rebuild. Several models
# (teacher and merged student) can share one stream: the leading ResNet units (the stem, then each
# residual block) whose weights are identical in all of them run once (the student adapts only
# layer4 by default, so stem to layer3 are shared). A motion student with a detail head
# (`detail_layer: layer3`) also reads the newest frame's layer3 output, taken from the same pass.

from __future__ import annotations

import contextlib
import copy
import logging
from collections import OrderedDict
from collections.abc import Callable, Collection, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np
import torch
from torch import nn

from vilam_viz.errors import ModelError, VilamError
from vilam_viz.models.configuration_vanp import InferenceConfig, VanpConfig
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.models.modeling_vilam import VilamStudent
from vilam_viz.models.preprocess import prepare
from vilam_viz.models.resnet import ResNet
from vilam_viz.models.runtime import (
    INT8_ORDER,
    BackboneFn,
    BackbonePass,
    FrameFn,
    FramePass,
    compile_backbone,
    compile_frame,
    frame_example,
    past_shape,
    quantize_backbone,
    quantize_frame,
    resolve_runtime,
    runtime_available,
)

log = logging.getLogger(__name__)

STAGES = ("stem", "layer1", "layer2", "layer3", "layer4")

# int8's map tolerance against float32 (maps in [0, 1]; docs/models.md says why): precision int8
# is used only where every map of the held-out calibration images is within both bounds.
INT8_MAX_ABS = 0.02
INT8_MIN_COSINE = 0.999


class _ImageLike(Protocol):
    def rgb(self) -> np.ndarray: ...


class FrameLike(Protocol):
    """What `maps_of_frame` needs from a `vilam_viz.recording.Frame` (models never import recording)."""

    @property
    def stamp_ns(self) -> int:
        """The frame's time, ns."""

    @property
    def recording_id(self) -> str:
        """The recording the frame belongs to."""

    @property
    def image(self) -> _ImageLike:
        """The frame's image (decoded on demand)."""


@dataclass(frozen=True)
class StreamResult:
    """One model's maps for the newest frame, float32 h×w in [0, 1] at native resolution; a map
    the stream was told it need not compute (`StreamingAttention.only_maps`) is None."""

    map: np.ndarray | None  # the model's configured default (`attention`: vanp, history, motion)
    vanp_map: np.ndarray | None
    history_map: np.ndarray | None
    history_stamps_ns: tuple[int, ...]  # the frames the history encoder saw, oldest first
    backbone_passes: int  # full-backbone image passes this step cost this model

    def get(self, field: str) -> np.ndarray:
        """The map `field` ('map', 'vanp_map' or 'history_map'); a ModelError if not computed."""
        value = getattr(self, field) if field in MAP_FIELDS else None
        if value is None:
            raise ModelError(f"the stream did not compute {field!r} (StreamingAttention.only_maps)")
        return value


MAP_FIELDS = ("map", "vanp_map", "history_map")  # StreamResult's maps


@dataclass(frozen=True)
class _HeadPlan:
    """Which heads a model runs for each frame, from the maps its results carry."""

    main: str  # the model's default map: 'vanp', 'history' or 'motion'
    vanp: bool
    history: bool
    motion: bool

    @property
    def cls(self) -> bool:
        """Whether the history Transformer runs (the history and motion maps read its CLS)."""
        return self.history or self.motion


def _head_plan(model: VanpModel, wanted: Collection[str]) -> _HeadPlan:
    attention = model.cfg.attention
    main = (
        "motion"
        if attention == "motion" and model.motion_head is not None
        else "history"
        if attention == "history"
        else "vanp"
    )
    default = "map" in wanted
    return _HeadPlan(
        main,
        vanp="vanp_map" in wanted or (default and main == "vanp"),
        history="history_map" in wanted or (default and main == "history"),
        motion=default and main == "motion",
    )


def _row(maps: np.ndarray | None, i: int) -> np.ndarray | None:
    return None if maps is None else maps[i]


@dataclass
class _RecordingCache:
    stamps: list[int] = field(default_factory=list)
    embeddings: dict[str, list[torch.Tensor]] = field(default_factory=dict)
    features: dict[str, list[torch.Tensor]] = field(default_factory=dict)  # motion models only
    images: list[torch.Tensor] = field(default_factory=list)  # only without the feature cache

    def copy(self) -> _RecordingCache:
        """The same history in new lists (the tensors shared): a step that fails restores it."""
        return _RecordingCache(
            list(self.stamps),
            {n: list(v) for n, v in self.embeddings.items()},
            {n: list(v) for n, v in self.features.items()},
            list(self.images),
        )


def _units(resnet: ResNet) -> list[tuple[tuple[str, ...], nn.Module | None]]:
    """The ResNet as a chain of units: the stem (None: `resnet.stem`), then every block."""
    units: list[tuple[tuple[str, ...], nn.Module | None]] = [(("conv1.", "bn1."), None)]
    for stage in STAGES[1:]:
        layer = getattr(resnet, stage)
        units.extend(((f"{stage}.{i}.",), block) for i, block in enumerate(layer))
    return units


def shared_unit_count(models: list[VanpModel]) -> int:
    """How many leading ResNet units (stem, then blocks) have identical weights in every model."""
    if len(models) < 2:
        return 0
    states = [m.visual_encoder.state_dict() for m in models]
    units = _units(models[0].visual_encoder)
    for count, (prefixes, _) in enumerate(units):
        a = {k: v for k, v in states[0].items() if k.startswith(prefixes)}
        for other in states[1:]:
            b = {k: v for k, v in other.items() if k.startswith(prefixes)}
            if a.keys() != b.keys() or not all(torch.equal(a[k], b[k]) for k in a):
                return count
    return len(units)


def layer3_end(resnet: ResNet) -> int:
    """How many leading units (stem, then blocks) end with layer3's output."""
    return 1 + len(resnet.layer1) + len(resnet.layer2) + len(resnet.layer3)


def _run_units(resnet: ResNet, x: torch.Tensor, start: int, stop: int) -> torch.Tensor:
    for _, block in _units(resnet)[start:stop]:
        x = resnet.stem(x) if block is None else block(x)
    return x


def _conv_weights_channels_last(model: nn.Module) -> None:
    """Lay out every Conv2d weight of `model` channels-last, in place. A stream's input is the
    camera image's HWC array permuted (`preprocess.to_input` keeps those strides), so torch runs
    every convolution channels-last and, with contiguous weights, converted each weight again
    on every call: for the sample student about 1 ms a frame of copies. The values and the
    kernels are the same, so the maps are bitwise the same (tests/models/test_streaming.py)."""
    for mod in model.modules():
        if isinstance(mod, nn.Conv2d) and mod.weight.dim() == 4:
            mod.weight.data = mod.weight.data.contiguous(memory_format=torch.channels_last)


def _pad_rows(x: torch.Tensor, rows: int) -> torch.Tensor:
    """`x` with zero rows appended up to `rows` (a fixed batch shape)."""
    if x.shape[0] >= rows:
        return x
    return torch.cat([x, x.new_zeros((rows - x.shape[0], *x.shape[1:]))])


def run_stages(resnet: ResNet, x: torch.Tensor, start: int, stop: int) -> torch.Tensor:
    """Run ResNet stages STAGES[start:stop] (0 = stem ... 4 = layer4) on `x`."""
    for stage in STAGES[start:stop]:
        x = resnet.stem(x) if stage == "stem" else getattr(resnet, stage)(x)
    return x


def cpu_has_native_bf16(cpuinfo: str | None = None) -> bool:
    """Whether the CPU computes bfloat16 natively (AMX-BF16 or AVX512-BF16 in /proc/cpuinfo);
    elsewhere bfloat16 is emulated and slower than float32."""
    if cpuinfo is None:
        try:
            cpuinfo = Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace")
        except OSError:
            return False
    flags = next(
        (ln.split(":", 1)[1].split() for ln in cpuinfo.splitlines() if ln.startswith("flags")), []
    )
    return "amx_bf16" in flags or "avx512_bf16" in flags


def resolve_precision(precision: str) -> str:
    """`auto` without int8 -> bfloat16 on CPUs with native bf16, else float32; others
    unchanged. (A stream with precision `auto` tries int8 first where its runtime runs int8 and
    it has calibration images: `StreamingAttention`.)"""
    if precision == "auto":
        return "bfloat16" if cpu_has_native_bf16() else "float32"
    return precision


@dataclass(frozen=True)
class CalibrationFrames:
    """Camera images a stream may calibrate int8 on, read only if it does (`load`, called at
    most once), and what they are (`source`, for the run's notes)."""

    source: str
    load: Callable[[], Sequence[np.ndarray]]
    _images: list[Sequence[np.ndarray]] = field(default_factory=list, compare=False, repr=False)

    def images(self) -> Sequence[np.ndarray]:
        """The images (loaded on first call, then kept: every stream of a run shares them)."""
        if not self._images:
            self._images.append(list(self.load()))
        return self._images[0]


@dataclass(frozen=True)
class MapDifference:
    """How far one backbone's maps are from another's on the same images (maps in [0, 1])."""

    max_abs: float  # worst |a - b| over every pixel of every map
    min_cosine: float  # worst cosine similarity of a pair of maps (flattened)
    maps: int  # how many pairs of maps were compared

    def within(self, max_abs: float | None = None, min_cosine: float | None = None) -> bool:
        """Whether both bounds hold (default: int8's, INT8_MAX_ABS and INT8_MIN_COSINE)."""
        max_abs = INT8_MAX_ABS if max_abs is None else max_abs
        min_cosine = INT8_MIN_COSINE if min_cosine is None else min_cosine
        return self.max_abs <= max_abs and self.min_cosine >= min_cosine


def map_difference(a: Sequence[np.ndarray], b: Sequence[np.ndarray]) -> MapDifference:
    """Max abs difference and min cosine similarity between paired maps (any shapes)."""
    worst, cos = 0.0, 1.0
    for x, y in zip(a, b, strict=True):
        u, v = np.asarray(x, np.float64).ravel(), np.asarray(y, np.float64).ravel()
        worst = max(worst, float(np.abs(u - v).max()))
        den = float(np.linalg.norm(u) * np.linalg.norm(v))
        cos = min(cos, float(u @ v) / den if den > 0 else float(np.array_equal(u, v)))
    return MapDifference(worst, cos, len(a))


def select_history(stamps: np.ndarray, now_ns: int, n: int, rate_hz: float) -> np.ndarray:
    """Indices into `stamps` (ascending, all <= now) nearest to now - k/rate, k = n-1..0.

    Before the stream holds n/rate seconds, the oldest frame repeats (VANP has no such
    samples; repeating is the least surprising padding).
    """
    period_ns = 1e9 / rate_hz
    targets = now_ns - period_ns * np.arange(n - 1, -1, -1, dtype=np.float64)  # (n,) oldest first
    return np.abs(stamps[None, :].astype(np.float64) - targets[:, None]).argmin(axis=1)


def _images_of(
    calibration: Sequence[np.ndarray] | CalibrationFrames | None,
) -> Sequence[np.ndarray] | None:
    """The images of `calibration` (a `CalibrationFrames` is read now)."""
    if isinstance(calibration, CalibrationFrames):
        return calibration.images()
    return calibration


def _common_config(plain: Mapping[str, VanpModel]) -> VanpConfig:
    """The first model's config, after checking every model reads the same frames (image size,
    history length and rate): one stream feeds them all."""
    first = next(iter(plain.values())).cfg
    for name, m in plain.items():
        c = m.cfg
        if (c.image_size, c.obs_len, c.history_rate_hz) != (
            first.image_size,
            first.obs_len,
            first.history_rate_hz,
        ):
            raise ModelError(
                f"model {name!r} differs from the first in image size, obs_len or history rate"
            )
    return first


class StreamingAttention:
    """Feeds camera frames one at a time to one or more models and returns their maps.

    `models` maps a name to a VanpModel or VilamStudent (a student is merged for inference).
    `use_cache=False` recomputes every history frame's features each step (the baseline the
    cache is measured against in benchmarks/models.py). `owned=True`: the models are the
    stream's own (cast in place, not copied). `calibration`: RGB camera images (or a
    `CalibrationFrames`, read only if used) for precision int8 (at least 2): the even-indexed
    ones calibrate the quantizer, the others check the int8 maps against float32 (`int8_check`);
    outside the tolerance (`int8_tolerance` = (max abs, min cosine), default INT8_MAX_ABS /
    INT8_MIN_COSINE) the stream runs float32 instead (`precision` says which it runs).
    Precision `auto` runs int8 where the runtime runs it (ONNX Runtime or OpenVINO, not torch),
    calibration images are given and the check is within the tolerance; otherwise what
    `resolve_precision('auto')` says (bfloat16 on CPUs with native bf16, else float32).
    `precision_note` says which ran and why, where the runtime is not torch.
    """

    def __init__(
        self,
        models: Mapping[str, VanpModel | VilamStudent] | VanpModel | VilamStudent,
        *,
        use_cache: bool = True,
        inference: InferenceConfig | None = None,
        max_recordings: int = 4,
        owned: bool = False,
        calibration: Sequence[np.ndarray] | CalibrationFrames | None = None,
        int8_tolerance: tuple[float, float] | None = None,
    ) -> None:
        if isinstance(models, VanpModel | VilamStudent):
            models = {"model": models}
        if not models:
            raise ModelError("StreamingAttention needs at least one model")
        plain = {
            name: m.merged() if isinstance(m, VilamStudent) else m for name, m in models.items()
        }
        first = _common_config(plain)
        self.cfg = first
        self.inference = inference or first.inference
        self.use_cache = use_cache
        self.max_recordings = max_recordings
        self.shared_units = shared_unit_count(list(plain.values()))  # stem = 1, then blocks
        n_units = len(_units(next(iter(plain.values())).visual_encoder))
        requested = self.inference.precision
        self.precision = resolve_precision(requested)
        self.int8_check: MapDifference | None = None
        # what ran and why where it is not plain torch: a line for the run's notes (None: torch)
        self.precision_note: str | None = None
        self._int8_bounds = int8_tolerance
        # models whose motion map also reads layer3 (a DetailHead): the torch pass hands it out
        self._detail = [n for n, m in plain.items() if m.detail_head is not None]
        runtime = self._detail_runtime(self.inference.runtime)
        # the per-frame backbone pass in another runtime (float32 weights exported once)
        self.runtime = resolve_runtime(runtime, self.precision)
        self._calibration_source = (
            calibration.source if isinstance(calibration, CalibrationFrames) else None
        )
        images = self._int8_images(requested, calibration)
        self._dtype = torch.bfloat16 if self.precision == "bfloat16" else torch.float32
        self.models: dict[str, VanpModel] = self._run_copies(plain, owned)
        self.n_units = n_units
        self._owned = owned
        self._layer3_end = layer3_end(next(iter(plain.values())).visual_encoder)
        self._backbone: BackboneFn | None = None
        # ONNX Runtime's threads spin-wait between operations only where asked (docs/models.md)
        self._options = (
            {"allow_spinning": self.inference.spinning} if self.runtime == "onnxruntime" else None
        )
        # the whole frame (backbone, history Transformer, maps) as one graph for `step`; the
        # batched paths then build the backbone-alone pass on first use (`_lazy_backbone`)
        self._frame: FrameFn | None = None
        self._lazy_backbone: Callable[[], BackboneFn] | None = None
        self._no_motion = all(m.motion_head is None for m in plain.values())
        self.frame_graph = self._frame_graph_applies()
        if self.precision == "int8":
            assert images is not None
            fallback = resolve_precision(requested) if requested == "auto" else "float32"
            self._int8_backbone(plain, images, fallback)
        elif self.runtime != "torch":
            self._compiled_passes(plain)
        if self.precision_note is None and self.runtime != "torch":
            # a compiled runtime rounds differently from torch: the run's notes say which ran
            self.precision_note = f"maps: {self.precision} in {self.runtime}"
        self._caches: OrderedDict[str, _RecordingCache] = OrderedDict()
        self._plans = {n: _head_plan(m, MAP_FIELDS) for n, m in self.models.items()}
        log.info(
            "streaming %s: %d of %d ResNet units (stem, blocks) shared, cache %s, %s, %s",
            ", ".join(self.models),
            self.shared_units,
            n_units,
            "on" if use_cache else "off",
            self.precision,
            self.runtime,
        )

    def _compiled_passes(self, plain: Mapping[str, VanpModel]) -> None:
        """The float32 (or bfloat16) passes in a compiled runtime: the whole-frame graph for
        `step` with the backbone alone built on first batched use, or the backbone alone."""
        own = [copy.deepcopy(m).float() for m in plain.values()]
        example = torch.rand(1, 3, *self.cfg.image_size)
        backbone = BackbonePass(own, self.shared_units)

        def build() -> BackboneFn:
            return compile_backbone(
                backbone,
                self.runtime,
                example,
                precision=self.precision,
                channels_last=self.inference.channels_last,
                options=self._options,
            )

        if self.frame_graph:
            fp = FramePass(own, self.shared_units)
            self._frame = compile_frame(
                fp, self.runtime, frame_example(fp, self.cfg.image_size), options=self._options
            )
            self._lazy_backbone = build
        else:
            self._backbone = build()

    def _detail_runtime(self, runtime: str) -> str:
        """The runtime to run: `runtime`, or torch under `auto` when a model has a layer3 detail
        head (the compiled backbone passes hand out layer4 only); an explicit compiled runtime
        or int8 with such a model is a ModelError."""
        if not self._detail or (runtime == "torch" and self.precision != "int8"):
            return runtime
        if runtime != "auto" or self.precision == "int8":
            how = "precision int8" if self.precision == "int8" else f"runtime {runtime!r}"
            raise ModelError(
                f"model {self._detail[0]!r} has a layer3 detail head, which the compiled "
                f"backbone pass of {how} does not hand out (layer4 only): use "
                "inference.runtime torch or auto, precision float32 or bfloat16"
            )
        log.info(
            "runtime auto -> torch: %s has a layer3 detail head, which the compiled "
            "backbone runtimes do not hand out",
            ", ".join(self._detail),
        )
        return "torch"

    def _run_copies(self, plain: Mapping[str, VanpModel], owned: bool) -> dict[str, VanpModel]:
        """The models the torch pass runs, in eval mode, cast and laid out for this stream.

        `owned`: the caller made the models for this stream alone (`build_attention`), so in
        float32 they are used as they are instead of copied (a copy per model at start-up); a
        cast or a layout change still works on a copy (the float32 originals feed `runtime`)."""
        in_place = owned and self._dtype == torch.float32 and not self.inference.channels_last
        # float32 in torch with the input as `_input` makes it: the weights as the convolutions
        # read them (`_conv_weights_channels_last`), on a copy unless the models are the stream's
        relaid = self.runtime == "torch" and self._dtype == torch.float32
        runs: dict[str, VanpModel] = {}
        for name, m in plain.items():
            run = (m if in_place else copy.deepcopy(m)).eval().to(self._dtype)
            if self.inference.channels_last:
                run = run.to(memory_format=torch.channels_last)  # type: ignore[call-overload]
            elif relaid:
                _conv_weights_channels_last(run)
            run.requires_grad_(False)
            runs[name] = run
        return runs

    def _int8_images(
        self, requested: str, calibration: Sequence[np.ndarray] | CalibrationFrames | None
    ) -> Sequence[np.ndarray] | None:
        """The calibration images where the stream runs int8 (asked for, or `auto` where it
        applies: `_auto_int8`), else None; int8 without 2 images is a ModelError."""
        if self.precision == "int8":
            images = _images_of(calibration)
            if images is None or len(images) < 2:
                raise ModelError(
                    "precision int8 needs at least 2 calibration images (StreamingAttention("
                    "calibration=...), e.g. frames of recordings/sample/scenario2_seed0.bag)"
                )
            return images
        return self._auto_int8(calibration) if requested == "auto" else None

    def _auto_int8(
        self, calibration: Sequence[np.ndarray] | CalibrationFrames | None
    ) -> Sequence[np.ndarray] | None:
        """Precision `auto`: the calibration images where this stream tries int8 (its runtime
        runs int8, the quantizer is installed, there are at least 2 images; `precision` becomes
        int8), else None with `precision` as `resolve_precision` left it. Torch: untouched."""
        if self.runtime not in INT8_ORDER:
            return None  # torch runs no int8: what `auto` always meant, bit for bit
        why = ""
        images: Sequence[np.ndarray] | None = None
        if not runtime_available("onnxruntime"):
            why = "int8 not tried: ONNX Runtime, which quantizes, is not installed"
        else:
            try:
                images = _images_of(calibration)
            except VilamError as err:  # a recording that does not read: the run says so later
                why = f"int8 not tried: the calibration frames did not read ({err})"
            if not why and (images is None or len(images) < 2):
                why = "int8 not tried: no calibration frames"
        if why:
            self.precision_note = (
                f"maps: {self.precision} in {self.runtime} (precision auto; {why})"
            )
            log.info("%s", self.precision_note)
            return None
        self.precision = "int8"
        return images

    def _frame_graph_applies(self) -> bool:
        """Whether `step` runs the whole-frame graph (`inference.frame_graph`, the feature cache
        on, a compiled runtime, float32 or int8, no detail head; a motion head in float32 only,
        as int8's calibration check covers the VANP and history maps)."""
        return bool(
            self.inference.frame_graph
            and self.use_cache
            and self.runtime in ("onnxruntime", "openvino")
            and self.precision in ("float32", "int8")
            and (self.precision == "float32" or self._no_motion)
            and not self._detail
        )

    def _int8_backbone(
        self, plain: Mapping[str, VanpModel], calibration: Sequence[np.ndarray], fallback: str
    ) -> None:
        """The int8 pass (the whole-frame graph or the backbone alone) where its maps on the
        held-out calibration images are within tolerance of float32 (torch), else the
        `fallback` precision's pass (float32; for `auto`, bfloat16 on CPUs with native bf16) in
        the same runtime. With the frame graph, the batched paths' backbone is quantized on
        first use from the same calibration images (the same convolution ranges)."""
        requested = self.inference.precision
        own = [copy.deepcopy(m).float() for m in plain.values()]
        module = BackbonePass(own, self.shared_units)
        images = torch.cat([prepare(r, self.cfg.image_size) for r in calibration])
        example, calib, check = images[:1], images[0::2], images[1::2]
        names = list(self.models)
        with torch.inference_mode():
            ref = self._maps_of(dict(zip(names, module(check), strict=True)))

        def int8_backbone() -> BackboneFn:
            return compile_backbone(
                module,
                self.runtime,
                example,
                precision="int8",
                onnx_model=quantize_backbone(module, example, calib),
                options=self._options,
            )

        if self.frame_graph:
            fp = FramePass(own, self.shared_units)
            fex = frame_example(fp, self.cfg.image_size)
            frame, got = self._int8_frame(fp, fex, calib, check, len(names))
        else:
            fn = int8_backbone()
            with torch.inference_mode():
                got = self._maps_of(dict(zip(names, fn(check), strict=True)))
        max_abs, min_cos = self._int8_bounds or (INT8_MAX_ABS, INT8_MIN_COSINE)
        chk = self.int8_check = map_difference(ref, got)
        measured = (
            f"on {len(check)} held-out of {len(calibration)} calibration frames"
            f"{' (' + self._calibration_source + ')' if self._calibration_source else ''}: "
            f"max abs {chk.max_abs:.3g}, min cosine {chk.min_cosine:.6f}"
        )
        if chk.within(max_abs, min_cos):
            self.precision_note = (
                f"maps: int8 in {self.runtime} (precision {requested}), within {max_abs:g} / "
                f"cosine {min_cos:g} of float32 {measured}"
            )
            log.info("%s", self.precision_note)
            if self.frame_graph:
                self._frame = frame
                self._lazy_backbone = int8_backbone
            else:
                self._backbone = fn
            return
        self.precision_note = (
            f"maps: {fallback} in {self.runtime} (precision {requested}): int8 outside "
            f"{max_abs:g} / cosine {min_cos:g} of float32 {measured}"
        )
        # asked for int8: a warning; `auto` falling back is what it is for (the note says it)
        log.log(logging.WARNING if requested == "int8" else logging.INFO, "%s", self.precision_note)
        self.precision = fallback
        if fallback == "bfloat16":
            self._dtype = torch.bfloat16
            self.models = self._run_copies(plain, self._owned)
        self.frame_graph = self._frame_graph_applies()
        self._compiled_passes(plain)

    def _int8_frame(
        self,
        fp: FramePass,
        fex: tuple[torch.Tensor, ...],
        calib: torch.Tensor,
        check: torch.Tensor,
        n_models: int,
    ) -> tuple[FrameFn, list[np.ndarray]]:
        """The whole-frame graph quantized on `calib`, and its maps of the `check` images in
        `_maps_of`'s order (each image's history the image itself repeated, as there)."""
        frame = compile_frame(
            fp,
            self.runtime,
            fex,
            onnx_model=quantize_frame(fp, fex, calib),
            options=self._options,
        )
        ones = [t.numpy() for t in fex[1:]]
        for k in range(1, len(ones), 2):
            ones[k] = np.ones_like(ones[k])
        outs = [frame([check[i : i + 1].numpy(), *ones]) for i in range(len(check))]
        return frame, self._frame_check_order(outs, n_models)

    @staticmethod
    def _frame_check_order(outs: list[list[np.ndarray]], n_models: int) -> list[np.ndarray]:
        """Frame-graph outputs of several images in `_maps_of`'s order: per model, every
        image's VANP map, then every image's history map."""
        return [out[3 * j + r][0] for j in range(n_models) for r in (1, 2) for out in outs]

    def _maps_of(self, feats: dict[str, torch.Tensor]) -> list[np.ndarray]:
        """Every map each model draws from a batch of layer4 features, the history being the
        newest frame repeated (what the backbone decides; the heads run float32 torch)."""
        maps: list[np.ndarray] = []
        for n, model in self.models.items():
            f = feats[n].float()
            emb = model.embed(f)
            cls = model.encode_history(emb[:, None].expand(-1, self.cfg.obs_len, -1))
            maps.extend(model.vanp_map(f).numpy())
            maps.extend(model.history_map(f, cls).numpy())
            if model.motion_head is not None:
                spatial = f[:, None].expand(f.shape[0], self.cfg.obs_len, *f.shape[1:])
                maps.extend(model.motion_map(spatial, cls).numpy())
        return maps

    def only_maps(self, wanted: Mapping[str, Collection[str]]) -> None:
        """From now on compute only the `wanted` maps of each named model (StreamResult fields:
        'map', 'vanp_map', 'history_map'; a model not named keeps all three); the others come
        back None and the heads that only they need do not run (a model whose VANP map alone is
        wanted skips its history Transformer). The whole-frame graph still returns all three."""
        for n, fields in wanted.items():
            if n not in self.models:
                raise ModelError(f"only_maps: no model {n!r} in this stream ({list(self.models)})")
            unknown = set(fields) - set(MAP_FIELDS)
            if unknown:
                raise ModelError(f"only_maps: unknown maps {sorted(unknown)}; choose {MAP_FIELDS}")
            self._plans[n] = _head_plan(self.models[n], fields)

    def reset(self, recording_id: str | None = None) -> None:
        """Forget the cached history of one recording (or of all)."""
        if recording_id is None:
            self._caches.clear()
        else:
            self._caches.pop(recording_id, None)

    @contextlib.contextmanager
    def _all_or_nothing(self) -> Iterator[None]:
        """Every cache as it was before the block if the block raises: a frame whose maps never
        came out never joins the history (nor do the other frames of its batch), and a reset or
        eviction it caused is undone."""
        saved = OrderedDict((k, c.copy()) for k, c in self._caches.items())
        try:
            yield
        except BaseException:
            self._caches = saved
            raise

    def _cache_for(self, recording_id: str, stamp_ns: int) -> _RecordingCache:
        cache = self._caches.get(recording_id)
        if cache is not None and cache.stamps and stamp_ns < cache.stamps[-1]:
            log.debug("recording %r went back in time; history cache reset", recording_id)
            cache = None
        if cache is None:
            cache = _RecordingCache(
                embeddings={n: [] for n in self.models},
                features={n: [] for n, m in self.models.items() if m.motion_head is not None},
            )
            self._caches[recording_id] = cache
            while len(self._caches) > self.max_recordings:
                self._caches.popitem(last=False)
        self._caches.move_to_end(recording_id)
        return cache

    def _prune(self, cache: _RecordingCache, now_ns: int) -> None:
        """Drop frames older than the history window plus one period of slack."""
        keep_ns = (self.cfg.obs_len / self.cfg.history_rate_hz) * 1e9
        drop = 0
        while drop < len(cache.stamps) - 1 and cache.stamps[drop] < now_ns - keep_ns:
            drop += 1
        if drop:
            del cache.stamps[:drop]
            del cache.images[: min(drop, len(cache.images))]
            for embs in [*cache.embeddings.values(), *cache.features.values()]:
                del embs[:drop]

    def _features(self, x: torch.Tensor) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """layer4 features per model for a batch, running the shared stages once, and layer3's
        output per model with a detail head (taken from the same pass)."""
        names = list(self.models)
        if self._backbone is None and self._lazy_backbone is not None:
            self._backbone, self._lazy_backbone = self._lazy_backbone(), None
        if self._backbone is not None:  # never for detail models (the runtime is torch then)
            out = self._backbone(x)
            return {n: f.to(self._dtype) for n, f in zip(names, out, strict=True)}, {}
        first = self.models[names[0]]
        k = self.shared_units
        if not self._detail:
            shared = _run_units(first.visual_encoder, first.normalize(x), 0, k)
            return {
                n: _run_units(
                    self.models[n].visual_encoder,
                    shared if k else self.models[n].normalize(x),
                    k,
                    self.n_units,
                )
                for n in names
            }, {}
        tap = self._layer3_end
        shared3: torch.Tensor | None = None
        if k >= tap:  # layer3 is in the shared trunk: take it on the way
            shared3 = _run_units(first.visual_encoder, first.normalize(x), 0, tap)
            shared = _run_units(first.visual_encoder, shared3, tap, k)
        else:
            shared = _run_units(first.visual_encoder, first.normalize(x), 0, k)
        feats: dict[str, torch.Tensor] = {}
        layer3: dict[str, torch.Tensor] = {}
        for n in names:
            enc = self.models[n].visual_encoder
            h = shared if k else self.models[n].normalize(x)
            if n not in self._detail:
                feats[n] = _run_units(enc, h, k, self.n_units)
            elif shared3 is not None:
                layer3[n] = shared3
                feats[n] = _run_units(enc, h, k, self.n_units)
            else:
                layer3[n] = _run_units(enc, h, k, tap)
                feats[n] = _run_units(enc, layer3[n], tap, self.n_units)
        return feats, layer3

    def _input(self, rgb: np.ndarray) -> torch.Tensor:
        """One image as the models' (1, 3, h, w) input (resized, scaled, dtype, layout)."""
        x = prepare(rgb, self.cfg.image_size).to(self._dtype)
        if self.inference.channels_last:
            x = x.contiguous(memory_format=torch.channels_last)
        return x

    def step(
        self, rgb: np.ndarray, stamp_ns: int, recording_id: str = ""
    ) -> dict[str, StreamResult]:
        """Maps for a new frame (RGB uint8 H×W×3 at any size) of `recording_id` at `stamp_ns`."""
        if self._frame is not None:
            return self._step_frame(self._frame, rgb, int(stamp_ns), recording_id)
        x = self._input(rgb)
        with torch.inference_mode():
            passed = self._features(x) if self.use_cache else None
            with self._all_or_nothing():
                return self._advance(x, passed, int(stamp_ns), recording_id)

    def _step_frame(
        self, frame: FrameFn, rgb: np.ndarray, now: int, recording_id: str
    ) -> dict[str, StreamResult]:
        """`step` through the whole-frame graph: the history is gathered from the cache first
        (the new frame's slots marked, its embedding and layer4 output come out of the same
        call), then the cache takes them; the same as `_advance` to float rounding."""
        cfg = self.cfg
        x = np.ascontiguousarray(prepare(rgb, cfg.image_size).numpy())  # (1, 3, H, W) float32
        with self._all_or_nothing():
            cache = self._cache_for(recording_id, now)
            cache.stamps.append(now)
            self._prune(cache, now)
            sel = select_history(np.asarray(cache.stamps), now, cfg.obs_len, cfg.history_rate_hz)
            newest = len(cache.stamps) - 1
            inputs: list[np.ndarray] = [x]
            for n, model in self.models.items():
                idx = sel if model.cfg.use_history else np.full_like(sel, newest)
                embs = cache.embeddings[n]
                d = int(model.ctx_token_emb.shape[-1])
                hist = np.zeros((1, cfg.obs_len, d), np.float32)
                for k, j in enumerate(idx):
                    if j != newest:
                        hist[0, k] = embs[j].numpy()
                mask = (idx == newest).astype(np.float32)[None, :, None]
                inputs += [hist, mask]
                if model.motion_head is not None:  # the history frames' layer4 outputs
                    past = np.zeros((1, cfg.obs_len, *past_shape(model)), np.float32)
                    for k, j in enumerate(idx):
                        if j != newest:
                            past[0, k] = cache.features[n][j].numpy()
                    inputs.append(past)
            outs = iter(frame(inputs))
            out: dict[str, StreamResult] = {}
            stamps = tuple(cache.stamps[j] for j in sel)
            for n, model in self.models.items():
                emb, vanp, hmap = next(outs), next(outs), next(outs)
                cache.embeddings[n].append(torch.from_numpy(emb[0]))
                main = hmap if model.cfg.attention == "history" else vanp
                if model.motion_head is not None:
                    feat, motion = next(outs), next(outs)
                    cache.features[n].append(torch.from_numpy(feat[0]))
                    if model.cfg.attention == "motion":
                        main = motion
                out[n] = StreamResult(
                    map=main[0],
                    vanp_map=vanp[0],
                    history_map=hmap[0],
                    history_stamps_ns=stamps,
                    backbone_passes=1,
                )
            return out

    def step_many(
        self, rgbs: Sequence[np.ndarray], stamps_ns: Sequence[int], recording_id: str = ""
    ) -> list[dict[str, StreamResult]]:
        """`step` for several consecutive frames, batched: one backbone pass and one embedding
        call for all of them, each frame's history picked in order as `step` picks it (from the
        cache and the batch's earlier frames), then the history Transformer and the map heads
        once on all the batch's rows. The cache ends as after one `step` per frame; if anything
        raises, as before the call (none of the batch's frames joins it)."""
        # Each frame's history holds the same frames as `step`'s, but the batched convolutions
        # and matrix products round differently from batch-1 ones (about 1e-6 in the maps;
        # tests/models/test_streaming_batch.py, tests/replay/test_pipeline.py compare them).
        if len(rgbs) != len(stamps_ns):
            raise ModelError(f"step_many: {len(rgbs)} images but {len(stamps_ns)} stamps")
        if len(rgbs) <= 1 or not self.use_cache:
            with self._all_or_nothing():
                return [self.step(r, t, recording_id) for r, t in zip(rgbs, stamps_ns, strict=True)]
        xs = [self._input(r) for r in rgbs]
        with torch.inference_mode():
            batch = torch.cat(xs)
            if self.inference.channels_last:
                batch = batch.contiguous(memory_format=torch.channels_last)
            feats, layer3 = self._features(batch)
            stamps = [int(t) for t in stamps_ns]
            with self._all_or_nothing():
                return self._advance_many(feats, layer3, stamps, [recording_id] * len(stamps))

    def step_streams(
        self,
        rgbs: Sequence[np.ndarray],
        stamps_ns: Sequence[int],
        recording_ids: Sequence[str],
        *,
        batch_size: int,
    ) -> list[dict[str, StreamResult]]:
        """One new frame of each of several recordings (episodes stepped in lockstep) in one
        batched pass, backbone and heads padded to `batch_size` rows, whatever the count."""
        # Every row always runs at the same batch shape: on CPU, float32 rows of a fixed-size
        # batch came out bitwise the same whatever the other rows held and wherever the row sat
        # (tests/models/test_streaming_lockstep.py), so a frame's maps do not depend on which
        # frames share its batch. They differ from batch 1's by float rounding (about 1e-6).
        n = len(rgbs)
        if not (n == len(stamps_ns) == len(recording_ids)):
            raise ModelError(f"step_streams: {n} images, {len(stamps_ns)} stamps, ids differ")
        if n > batch_size:
            raise ModelError(f"step_streams: {n} frames do not fit a batch of {batch_size}")
        if len(set(recording_ids)) != n:
            raise ModelError("step_streams: one frame per recording")
        if not self.use_cache:
            raise ModelError("step_streams needs the feature cache (use_cache=True)")
        if n == 0:
            return []
        self.max_recordings = max(self.max_recordings, batch_size + 1)  # never evict a stream
        xs = [self._input(r) for r in rgbs]
        with torch.inference_mode():
            batch = torch.cat([*xs, *[torch.zeros_like(xs[0])] * (batch_size - n)])
            if self.inference.channels_last:
                batch = batch.contiguous(memory_format=torch.channels_last)
            feats, layer3 = self._features(batch)
            with self._all_or_nothing():
                return self._advance_many(
                    feats, layer3, [int(t) for t in stamps_ns], list(recording_ids)
                )

    def _advance_many(
        self,
        feats: dict[str, torch.Tensor],
        layer3: dict[str, torch.Tensor],
        stamps: list[int],
        recording_ids: list[str],
    ) -> list[dict[str, StreamResult]]:
        """`_advance` for the first len(stamps) rows of a batch (one recording's consecutive
        frames, or one frame each of several) with batched heads: the caches are updated and each
        frame's history selected in order, then the history Transformer and the map heads run
        once on all the batch's rows (rows past the frames padded with zeros; equal to frame by
        frame to float rounding)."""
        cfg = self.cfg
        names = list(self.models)
        embs = {n: self.models[n].embed(f) for n, f in feats.items()}  # (B, d)
        rows = next(iter(feats.values())).shape[0]
        hists: dict[str, list[torch.Tensor]] = {n: [] for n in names}
        spatials: dict[str, list[torch.Tensor]] = {n: [] for n in names}
        chosen: list[tuple[int, ...]] = []
        for i, now in enumerate(stamps):
            cache = self._cache_for(recording_ids[i], now)
            cache.stamps.append(now)
            for n in names:
                cache.embeddings[n].append(embs[n][i])
                if n in cache.features:
                    cache.features[n].append(feats[n][i])
            self._prune(cache, now)
            sel = select_history(np.asarray(cache.stamps), now, cfg.obs_len, cfg.history_rate_hz)
            chosen.append(tuple(cache.stamps[j] for j in sel))
            for n in names:
                plan = self._plans[n]
                if plan.cls and self.models[n].cfg.use_history:
                    hists[n].append(torch.stack([cache.embeddings[n][j] for j in sel]))
                if plan.motion and self.models[n].cfg.use_history:
                    spatials[n].append(torch.stack([cache.features[n][j] for j in sel]))
        out: list[dict[str, StreamResult]] = [{} for _ in stamps]
        for n in names:

            def history(n: str = n) -> torch.Tensor:
                return _pad_rows(torch.stack(hists[n]), rows)

            def spatial(n: str = n) -> torch.Tensor:
                return _pad_rows(torch.stack(spatials[n]), rows)

            main, vanp, hmap = self._heads(n, feats[n], history, spatial, embs[n], layer3.get(n))
            for i in range(len(stamps)):
                out[i][n] = StreamResult(
                    map=_row(main, i),
                    vanp_map=_row(vanp, i),
                    history_map=_row(hmap, i),
                    history_stamps_ns=chosen[i],
                    backbone_passes=1,
                )
        return out

    def _heads(
        self,
        n: str,
        f: torch.Tensor,
        history: Callable[[], torch.Tensor],
        spatial: Callable[[], torch.Tensor],
        newest: torch.Tensor,
        detail: torch.Tensor | None,
    ) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None]:
        """Model `n`'s maps (its default, VANP's, the history map; None where not wanted) of a
        batch: layer4 features `f` (B, C, h, w), the history's embeddings `history()` (B, n, d)
        and features `spatial()` (B, n, C, h, w), built only where a wanted map needs them,
        `newest` the rows' own embeddings (B, d) and `detail` their layer3 output (detail heads)."""
        model, plan = self.models[n], self._plans[n]
        k = self.cfg.obs_len
        vanp = model.vanp_map(f).numpy() if plan.vanp else None
        hmap = motion = None
        if plan.cls:  # the ablation (use_history false): the newest frame n times
            hist = history() if model.cfg.use_history else newest[:, None].expand(-1, k, -1)
            cls = model.encode_history(hist)
            if plan.history:
                hmap = model.history_map(f, cls).numpy()
            if plan.motion:
                past = (
                    spatial() if model.cfg.use_history else f[:, None].expand(-1, k, *f.shape[1:])
                )
                motion = model.motion_map(past, cls, detail).numpy()
        main = {"vanp": vanp, "history": hmap, "motion": motion}[plan.main]
        return main, vanp, hmap

    def _advance(
        self,
        x: torch.Tensor,
        passed: tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]] | None,
        now: int,
        recording_id: str,
    ) -> dict[str, StreamResult]:
        """Add one frame (its input `x`; with the cache, its layer4 features and the layer3
        output detail heads read, `passed`) and compute its maps."""
        cfg = self.cfg
        cache = self._cache_for(recording_id, now)
        cache.stamps.append(now)
        feats, layer3 = passed if passed is not None else (None, {})
        if self.use_cache:
            assert feats is not None
            for n, f in feats.items():
                cache.embeddings[n].append(self.models[n].embed(f)[0])
                if n in cache.features:  # a motion map needs every history frame's features
                    cache.features[n].append(f[0])
        else:
            cache.images.append(x[0])
        self._prune(cache, now)
        sel = select_history(np.asarray(cache.stamps), now, cfg.obs_len, cfg.history_rate_hz)
        hist_feats: dict[str, torch.Tensor] = {}
        if not self.use_cache:  # the baseline: every history frame through the backbone again
            stacked = torch.stack([cache.images[i] for i in sel])
            if self.inference.channels_last:
                stacked = stacked.contiguous(memory_format=torch.channels_last)
            hist_feats, hist3 = self._features(stacked)
            feats = {n: f[-1:] for n, f in hist_feats.items()}  # sel ends with the newest
            layer3 = {n: f[-1:] for n, f in hist3.items()}
        assert feats is not None
        out: dict[str, StreamResult] = {}
        for n, model in self.models.items():
            if self.use_cache:
                embs, past, idx = cache.embeddings[n], cache.features.get(n, []), sel
            else:  # the history's (n, d) and (n, C, h, w), the newest last
                embs, past = list(model.embed(hist_feats[n])), list(hist_feats[n])
                idx = np.arange(len(embs))

            def history(embs: list[torch.Tensor] = embs, idx: np.ndarray = idx) -> torch.Tensor:
                return torch.stack([embs[i] for i in idx])[None]

            def spatial(past: list[torch.Tensor] = past, idx: np.ndarray = idx) -> torch.Tensor:
                return torch.stack([past[i] for i in idx])[None]

            main, vanp, hmap = self._heads(
                n, feats[n], history, spatial, embs[-1][None], layer3.get(n)
            )
            out[n] = StreamResult(
                map=_row(main, 0),
                vanp_map=_row(vanp, 0),
                history_map=_row(hmap, 0),
                history_stamps_ns=tuple(cache.stamps[i] for i in sel),
                backbone_passes=1 if self.use_cache else cfg.obs_len,
            )
        return out

    def maps_of_frame(self, frame: FrameLike) -> dict[str, StreamResult]:
        """`step` for a recording Frame (decodes its image once)."""
        return self.step(frame.image.rgb(), frame.stamp_ns, frame.recording_id)
