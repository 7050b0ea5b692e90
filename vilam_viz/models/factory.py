"""The models' one entry point: build or load a teacher, derive students, load what a run names."""

from __future__ import annotations

import copy
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Literal, Protocol

from vilam_viz.config import PROJECT_ROOT, load_config, resolve_path
from vilam_viz.errors import ModelError
from vilam_viz.models.checkpoint import LoadReport, load_model
from vilam_viz.models.configuration_vanp import PAPER_PRESET, StudentConfig, VanpConfig, VanpPreset
from vilam_viz.models.modeling_vanp import VanpModel
from vilam_viz.models.modeling_vilam import (
    ADAPTER_CONFIG_NAME,
    TeacherMismatchError,
    VilamStudent,
    load_student,
    merged_student,
)

if TYPE_CHECKING:
    from vilam_viz.models.streaming import CalibrationFrames, StreamingAttention

__all__ = [
    "SAMPLE_MODELS_DIR",
    "TEACHER_MAP",
    "MapKind",
    "MissingModelError",
    "ModelsSource",
    "StudentSource",
    "TeacherSource",
    "build_attention",
    "build_model",
    "check_named_models",
    "is_sample_model",
    "load_preset",
    "load_student_spec",
    "load_teacher",
    "load_teacher_spec",
    "make_student",
    "student_adapters",
]

MODEL_TYPES: dict[str, type[VanpModel]] = {"vanp": VanpModel}
TEACHER_MAP = "teacher"  # the teacher's map key (students are keyed by their names)

MapKind = Literal["default", "vanp", "history"]


class MissingModelError(ModelError):
    """A model file or folder a run names does not exist."""


# The presets' default models (the project's small sample teacher and students). Only these may be
# absent or unfit and be left out with a note: a model the user names elsewhere must load.
SAMPLE_MODELS_DIR = PROJECT_ROOT / "recordings" / "models"
STUDENT_FIX = (
    "give a `vilam-viz distill --out` folder (its best/ is used), a best/ or --export folder, or a "
    "merged checkpoint folder (--student DIR, or models.students.NAME.adapters/checkpoint)"
)


def load_preset(
    config: Path | None = None, sets: Sequence[str] = (), preset: Path | None = PAPER_PRESET
) -> VanpPreset:
    """Resolve a models preset: defaults < `preset` < `config` < `--set` overrides."""
    return load_config(VanpPreset, config, sets, preset=preset)


def build_model(config: VanpConfig) -> VanpModel:
    """A freshly initialised model of `config.type` (seeded by `config.seed`)."""
    cls = MODEL_TYPES.get(config.type)
    if cls is None:
        raise ModelError(f"unknown model type {config.type!r}; choose from {sorted(MODEL_TYPES)}")
    return cls(config)


def load_teacher(
    checkpoint: Path | None, config: VanpConfig | None = None
) -> tuple[VanpModel, LoadReport]:
    """The teacher from a checkpoint (VANP .pth, project dir or .safetensors), eval mode."""
    # Without a checkpoint the teacher is randomly initialised, and the report says so.
    if checkpoint is None:
        cfg = config or VanpConfig()
        report = LoadReport(Path("<none>"), "random-init", initialised={"all": f"seed {cfg.seed}"})
        return build_model(cfg).eval(), report
    model, report = load_model(Path(checkpoint), config)
    return model.eval(), report


def make_student(
    teacher: VanpModel, config: StudentConfig | None = None, adapters: Path | None = None
) -> VilamStudent:
    """A LoRA student of `teacher`: fresh adapters (maps equal the teacher's) or saved ones."""
    if adapters is not None:
        return load_student(teacher, adapters)
    return VilamStudent(teacher, config)


# -- loading what a run's config names (replay.config.ModelsConfig has these fields) ----------


class TeacherSource(Protocol):
    """Where a teacher comes from (`replay.config.TeacherSpec`)."""

    checkpoint: Path | None
    preset: Path
    map: MapKind


class StudentSource(Protocol):
    """Where a student comes from (`replay.config.StudentSpec`)."""

    adapters: Path | None
    checkpoint: Path | None
    use_history: bool | None
    map: MapKind


class ModelsSource(Protocol):
    """The teacher and the named students of a run (`replay.config.ModelsConfig`)."""

    @property
    def teacher(self) -> TeacherSource:
        """Where the teacher comes from."""

    @property
    def students(self) -> Mapping[str, StudentSource]:
        """Where each student comes from, by name."""

    torch_threads: int | None
    use_cache: bool


def teacher_presets() -> list[Path]:
    """The teacher architectures a VANP `.pth` is matched against (configs/models/vanp_*.yaml)."""
    from vilam_viz.config import CONFIGS_DIR

    return sorted((CONFIGS_DIR / "models").glob("vanp_*.yaml"))


def infer_vanp_preset(ckpt: Path, configured: Path) -> tuple[VanpPreset, Path]:
    """The preset whose network has a VANP `.pth`'s shapes: the configured one if it fits, else
    the first of `teacher_presets()` that does; a ModelError naming the mismatch otherwise."""
    import torch

    from vilam_viz.models.checkpoint import read_pth, vanp_state_for_check

    data = read_pth(ckpt)
    candidates = [configured] + [
        p for p in teacher_presets() if p.resolve() != configured.resolve()
    ]
    first_error = ""
    for path in candidates:
        preset = load_preset(preset=path)
        try:
            with torch.device("meta"):  # shapes only: nothing is allocated or initialised
                own = VanpModel(preset.model).state_dict()
        except Exception:  # a model that cannot be built on the meta device: build it for real
            own = VanpModel(preset.model).state_dict()
        try:
            vanp_state_for_check(data, own, str(ckpt))
            return preset, path
        except ModelError as err:
            first_error = first_error or str(err)
    names = ", ".join(p.name for p in candidates)
    raise ModelError(
        f"{first_error}; none of the teacher presets ({names}) has this checkpoint's shapes: "
        "write a preset of its architecture (configs/models/vanp_paper.yaml is VANP's) and pass "
        "--set models.teacher.preset=THAT.yaml"
    )


def load_teacher_spec(spec: TeacherSource) -> tuple[VanpModel, str]:
    """The teacher a spec names, and a note saying what it is (a random one is a stand-in)."""
    # A VANP `.pth` carries no config: its architecture is the preset whose shapes it has
    # (`infer_vanp_preset`), which need not be the run's configured preset.
    ckpt = resolve_path(spec.checkpoint)
    preset_path = resolve_path(spec.preset)
    assert preset_path is not None
    preset = load_preset(preset=preset_path)
    if ckpt is None:
        model, report = load_teacher(None, preset.model)
        return model, (
            f"teacher: RANDOM weights ({preset_path.name}, seed {preset.model.seed}) - a stand-in"
        )
    if not ckpt.exists():
        if is_sample_model(ckpt):
            raise ModelError(
                f"{ckpt}: the sample teacher is absent from this checkout (make sample-teacher), "
                "or give one with --teacher CHECKPOINT (a VANP .pth or a project checkpoint)"
            )
        raise ModelError(
            f"{ckpt}: teacher checkpoint not found (--teacher / models.teacher.checkpoint): give "
            "a VANP .pth, a project checkpoint folder or a .safetensors file"
        )
    foreign = ckpt.suffix in (".pth", ".pt", ".ckpt")
    arch = ""
    if foreign:
        preset, used = infer_vanp_preset(ckpt, preset_path)
        if used.resolve() != preset_path.resolve():
            arch = f"; architecture {used.name}, inferred from the checkpoint's shapes"
    model, report = load_teacher(ckpt, preset.model if foreign else None)
    if foreign or report.initialised:  # what a VANP file lacked matters; say it in full
        return model, f"teacher: {report.summary()}{arch}"
    epoch = next((x for x in report.loaded if x.startswith("epoch")), "")
    return model, f"teacher: {ckpt} ({report.kind}{', ' + epoch if epoch else ''})"


def is_sample_model(path: Path | None) -> bool:
    """Whether `path` is one of the project's sample models (under `recordings/models/`), which the
    presets name by default; relative paths are taken as `resolve_path` takes them."""
    if path is None:
        return False
    root = os.path.abspath(SAMPLE_MODELS_DIR)
    p = resolve_path(Path(path))
    assert p is not None
    # an existing path is the one resolve_path found; a missing relative one may mean either
    candidates = [p] if p.is_absolute() or p.exists() else [Path.cwd() / p, PROJECT_ROOT / p]
    return any(
        os.path.abspath(c) == root or os.path.abspath(c).startswith(root + os.sep)
        for c in candidates
    )


def student_adapters(path: Path) -> tuple[Path, str]:
    """The adapter folder `path` names and a note on how it was found: `path` itself when it holds
    adapter_config.yaml (distill's best/, an --export folder), or a `vilam-viz distill --out`
    folder's best/ (the note says which epoch). A ModelError names what else `path` is."""
    path = Path(path)
    if (path / ADAPTER_CONFIG_NAME).is_file():
        return path, ""
    best = path / "best"
    if (best / ADAPTER_CONFIG_NAME).is_file():
        epoch = ""
        try:
            summary = json.loads((path / "summary.json").read_text(encoding="utf-8"))
            epoch = f" (epoch {int(summary['best_epoch'])})"
        except (OSError, ValueError, KeyError, TypeError):
            pass
        return best, f", the best student{epoch} of the distill run {path}"
    if (path / "checkpoints").is_dir() or (path / "summary.json").is_file():
        raise ModelError(
            f"{path}: a distill run folder without best/{ADAPTER_CONFIG_NAME} (no epoch finished "
            "yet?): resume it with `vilam-viz distill ... --out` until it saves best/"
        )
    if (path / "model.safetensors").is_file():
        raise ModelError(
            f"{path}: a merged checkpoint, not adapters: name it as "
            "models.students.NAME.checkpoint (--student finds it by itself)"
        )
    raise ModelError(f"{path}: not a ViLAM student (no {ADAPTER_CONFIG_NAME}, no best/)")


def load_student_spec(name: str, spec: StudentSource, teacher: VanpModel) -> tuple[VanpModel, str]:
    """Student `name` (merged, ready for inference) over `teacher`, and a note saying what it is."""
    adapters, ckpt = resolve_path(spec.adapters), resolve_path(spec.checkpoint)
    if adapters is not None:
        if not adapters.exists():
            raise MissingModelError(f"{adapters}: adapters of student {name!r} not found")
        folder, how = student_adapters(adapters)
        # merged in plain torch: inference never imports peft (nor transformers behind it)
        return merged_student(teacher, folder), f"{name}: LoRA adapters {folder}{how}"
    if ckpt is not None:
        if not ckpt.exists():
            raise MissingModelError(f"{ckpt}: checkpoint of student {name!r} not found")
        model, report = load_teacher(ckpt)
        return model, f"{name}: merged checkpoint {report.summary()}"
    # An untrained student's LoRA B matrices are zero, so its merged weights ARE the teacher's;
    # copying the teacher (with the student's history setting) avoids loading peft for nothing.
    model = copy.deepcopy(teacher)
    if spec.use_history is not None:
        model.cfg = model.cfg.model_copy(update={"use_history": spec.use_history})
    history = "current frame only" if not model.cfg.use_history else "with history"
    return model, f"{name}: UNTRAINED stand-in (the teacher's weights, {history})"


def _student_failure(name: str, spec: StudentSource, err: Exception) -> str:
    """What a student that did not load gets: a note (a sample model: left out) or a ModelError
    (a model the user named), with the cause it really has."""
    source = spec.adapters if spec.adapters is not None else spec.checkpoint
    why = str(err).splitlines()[0][:300] if str(err) else type(err).__name__
    # adapters made for another teacher, or a network over it that their config cannot build
    unfit = isinstance(err, TeacherMismatchError) or not isinstance(err, ModelError)
    if is_sample_model(source):
        if isinstance(err, MissingModelError):
            return f"{name}: LEFT OUT, the sample student {source} is absent (make sample-student)"
        if unfit:
            return f"{name}: LEFT OUT, it does not fit this teacher ({why})"
        return f"{name}: LEFT OUT, the sample student cannot be read ({why})"
    if unfit:
        raise ModelError(
            f"student {name!r} ({source}) does not fit this teacher ({why}): use the teacher it "
            f"was distilled from{_distilled_from(source)} (--teacher / models.teacher.checkpoint)"
        ) from err
    raise ModelError(f"{why}: {STUDENT_FIX}") from err


def _distilled_from(source: Path | None) -> str:
    """', TEACHER' from the distill run's summary.json beside (or above) the adapters, if any."""
    p = resolve_path(source)
    if p is None:
        return ""
    for folder in (p, p.parent):
        try:
            teacher = json.loads((folder / "summary.json").read_text(encoding="utf-8"))["teacher"]
        except (OSError, ValueError, KeyError, TypeError):
            continue
        return f", {teacher}"
    return ""


def check_named_models(
    cfg: ModelsSource, students: Sequence[str], *, needs_teacher: bool = True
) -> None:
    """Load the teacher and each of `students` that is not a sample model, once, so a named
    model that cannot be used stops a run before it starts (a ModelError saying why and the
    fix). Nothing is loaded when every one of them is a sample model or an untrained stand-in;
    a teacher checkpoint that does not exist is refused whenever the run needs a teacher
    (`needs_teacher`, or any student)."""
    ckpt = resolve_path(cfg.teacher.checkpoint)
    if (needs_teacher or students) and ckpt is not None and not ckpt.exists():
        load_teacher_spec(cfg.teacher)  # raises its one-line error (absent sample, or not found)
    named = [
        n
        for n in students
        if n in cfg.students
        and not is_sample_model(cfg.students[n].adapters or cfg.students[n].checkpoint)
        and (cfg.students[n].adapters or cfg.students[n].checkpoint) is not None
    ]
    if not named:
        return
    teacher, _ = load_teacher_spec(cfg.teacher)
    for name in named:
        try:
            load_student_spec(name, cfg.students[name], teacher)
        except (ModelError, RuntimeError, ValueError, KeyError) as err:
            _student_failure(name, cfg.students[name], err)


def build_attention(
    cfg: ModelsSource,
    students: Sequence[str],
    *,
    include_teacher: bool = True,
    calibration: CalibrationFrames | None = None,
) -> tuple[StreamingAttention, dict[str, MapKind], list[str]]:
    """The teacher and `students` in one streaming wrapper, each one's map kind, a note per
    model (and one saying which precision runs and why, where the runtime is not torch).
    `calibration`: frames for precision int8 or auto (`StreamingAttention`)."""
    # Shared ResNet stages run once per frame; `include_teacher=False` (students only; the teacher
    # is still loaded as their base) leaves the teacher out, so a student's episode runs one model.
    import torch

    from vilam_viz.models.streaming import StreamingAttention

    if cfg.torch_threads is not None:
        torch.set_num_threads(cfg.torch_threads)
    teacher, note = load_teacher_spec(cfg.teacher)
    models: dict[str, VanpModel] = {TEACHER_MAP: teacher}
    kinds: dict[str, MapKind] = {TEACHER_MAP: cfg.teacher.map}
    notes = [note]
    for name in students:
        if name not in cfg.students:
            raise ModelError(f"no student {name!r} in models.students ({sorted(cfg.students)})")
        try:
            models[name], note = load_student_spec(name, cfg.students[name], teacher)
        except (ModelError, RuntimeError, ValueError, KeyError) as err:
            # a sample student that is absent or made for another teacher (the small sample ones
            # beside a real VANP .pth) is left out with a note, and so are the methods using its
            # map; a student the user named stops the run
            notes.append(_student_failure(name, cfg.students[name], err))
            continue
        kinds[name] = cfg.students[name].map
        notes.append(note)
    if not include_teacher and students:
        del models[TEACHER_MAP], kinds[TEACHER_MAP]
    inference = None
    # models.runtime and models.precision override every model's own
    over = {k: v for k in ("runtime", "precision") if (v := getattr(cfg, k, None)) is not None}
    if over:
        inference = next(iter(models.values())).cfg.inference.model_copy(update=over)
    # the models were loaded for this stream alone: it uses them in place (no copy of each)
    stream = StreamingAttention(
        models,
        use_cache=cfg.use_cache,
        inference=inference,
        owned=True,
        calibration=calibration,
    )
    if stream.precision_note is not None:
        notes.append(stream.precision_note)
    return stream, kinds, notes
