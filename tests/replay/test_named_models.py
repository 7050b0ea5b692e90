"""Models and annotation files the user names: a `distill --out` folder is its best student, and
one that cannot be used stops the run (exit 2, the cause and the fix) instead of being dropped;
only the presets' sample models may be absent or unfit and be left out with a note."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from tests.cli import inproc
from tests.replay.fixtures import short_recording
from vilam_viz.cli import main
from vilam_viz.config import PROJECT_ROOT, load_config
from vilam_viz.core.config import ModelsConfig
from vilam_viz.errors import ModelError
from vilam_viz.models.factory import build_attention, is_sample_model

SAMPLE = PROJECT_ROOT / "recordings" / "sample" / "scenario2_seed0.bag"


# the tests on `distilled` share one xdist worker, so `make test` builds it once, not once per worker
NAMED_MODELS_DISTILLED = pytest.mark.xdist_group("named_models_distilled")


@pytest.fixture(scope="module")
def distilled(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """(the oracle annotations of the sample, a `vilam-viz distill --out` folder over the sample
    teacher): one epoch, as a user makes them. Both commands run in-process
    (`tests.cli.inproc.run`, the CLI's entry point; their folders are the point here, and
    tests/vlm/test_annotate_cli.py and tests/train run them as subprocesses), sparing two
    interpreter start-ups."""
    base = tmp_path_factory.mktemp("distilled")
    ann = base / "sample.jsonl"
    out = base / "run"
    with inproc.like_run_cli():
        r = inproc.run("annotate", str(SAMPLE), "--out", str(ann), "--every", "1s")
        assert r.rc == 0, r.err
        r = inproc.run(
            "distill",
            str(SAMPLE),
            "--teacher",
            "recordings/models/sample_teacher",
            "--annotations",
            str(ann),
            "--out",
            str(out),
            "--config",
            "configs/models/vilam_small.yaml",
            "--set",
            "distill.epochs=1",
            "--no-merged",
        )
    assert r.rc == 0, r.err
    assert (out / "best" / "adapter_config.yaml").is_file()
    return ann, out


@NAMED_MODELS_DISTILLED
@pytest.mark.slow
def test_a_distill_out_folder_replays_its_best_student(
    distilled: tuple[Path, Path], tmp_path: Path
) -> None:
    """In-process (`tests.cli.inproc.run`): the run's notes and the console's line are the point
    (tests/cli/test_replay_cli.py runs replay as a subprocess)."""
    _, run = distilled
    out = tmp_path / "replay"
    with inproc.like_run_cli():
        r = inproc.run(
            "replay",
            str(SAMPLE),
            "--max-frames",
            "3",
            "--no-rrd",
            "--student",
            str(run),
            "--out",
            str(out),
        )
    assert r.rc == 0, r.err
    metrics = json.loads((out / "metrics.json").read_text())
    line = f"vilam: LoRA adapters {run}/best, the best student (epoch 1) of the distill run {run}"
    assert line in metrics["notes"]
    assert "vilam" in metrics["methods"] and "vilam" in metrics["maps"]
    assert not any("LEFT OUT" in n for n in metrics["notes"])
    assert "the best student (epoch 1)" in " ".join(r.err.split())  # said on the console


@NAMED_MODELS_DISTILLED
@pytest.mark.slow
def test_a_named_student_that_cannot_be_used_exits_2_with_its_cause(
    distilled: tuple[Path, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _, run = distilled
    empty = tmp_path / "empty"
    empty.mkdir()
    cases = {
        "not a student": (["--student", str(empty)], "not a ViLAM student"),
        "missing": (["--student", str(tmp_path / "nope")], "adapters of student 'vilam' not found"),
        # the student is fine, the teacher is another one (a random stand-in)
        "another teacher": (
            ["--student", str(run), "--set", "models.teacher.checkpoint=null"],
            "does not fit this teacher",
        ),
    }
    err = ""
    for name, (args, cause) in cases.items():
        out = tmp_path / f"out-{name.replace(' ', '-')}"
        with pytest.raises(SystemExit) as exc:  # the CLI's entry point, in this process
            main(["replay", str(SAMPLE), "--max-frames", "3", "--no-rrd", *args, "--out", str(out)])
        err = capsys.readouterr().err.strip()
        assert exc.value.code == 2, (name, err)
        assert err.count("\n") == 0 and "Traceback" not in err, name
        assert cause in err, (name, err)
        assert "distill --out" in err or "--teacher" in err, (name, err)  # the fix
        if name != "another teacher":
            assert "does not fit" not in err, (name, err)  # not the cause here
        assert not out.exists() and not Path(f"{out}.failed").exists(), name
    # the fix names the teacher the student was distilled from (its summary.json)
    assert "recordings/models/sample_teacher" in err


@NAMED_MODELS_DISTILLED
@pytest.mark.slow
def test_annotations_of_another_recording_exit_2(
    distilled: tuple[Path, Path], tmp_path: Path
) -> None:
    """In-process (`tests.cli.inproc.run`): the exit code and the line are the point, not the
    process (the replay above runs as a subprocess)."""
    ann, _ = distilled
    rec = short_recording(tmp_path)
    out = tmp_path / "run"
    r = inproc.run("replay", str(rec), "--annotations", str(ann), "--out", str(out), "--no-rrd")
    assert r.rc == 2, r.err
    assert "no annotation of this recording" in r.err and "vilam-viz annotate" in r.err
    assert r.err.strip().count("\n") == 0 and not out.exists()


def test_absent_sample_students_are_left_out_with_a_note_that_says_so(tmp_path: Path) -> None:
    absent = "recordings/models/sample_student_not_in_this_checkout"
    assert is_sample_model(Path(absent)) and not is_sample_model(tmp_path / "mine")
    cfg = ModelsConfig(students={"vilam": {"adapters": absent}})
    _, kinds, notes = build_attention(cfg, ["vilam"])
    assert "vilam" not in kinds
    assert f"vilam: LEFT OUT, the sample student {absent} is absent (make sample-student)" in notes
    assert not any("does not fit" in n for n in notes)
    # the same folder named outside the samples stops the run
    mine = tmp_path / "mine"
    with pytest.raises(ModelError, match="adapters of student 'vilam' not found: give a"):
        build_attention(ModelsConfig(students={"vilam": {"adapters": mine}}), ["vilam"])


def test_evaluate_and_replay_each_stop_before_writing_on_a_named_student(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from vilam_viz.evaluate.config import EVALUATE_PRESET, EvaluateConfig
    from vilam_viz.evaluate.schedule import run_evaluation

    empty = tmp_path / "empty"
    empty.mkdir()
    cfg = load_config(
        EvaluateConfig,
        None,
        [f"models.students.vilam.adapters={empty}", "methods.run=[vilam]", "trials=1"],
        preset=EVALUATE_PRESET,
    )
    out = tmp_path / "eval"
    with pytest.raises(ModelError, match="not a ViLAM student"):
        run_evaluation(cfg, out)
    assert not out.exists()
    teacher = load_config(
        EvaluateConfig,
        None,
        [f"models.teacher.checkpoint={tmp_path / 'no.pth'}", "methods.run=[vanp]", "trials=1"],
        preset=EVALUATE_PRESET,
    )
    with pytest.raises(ModelError, match=r"no\.pth: teacher checkpoint not found"):
        run_evaluation(teacher, out)
    assert not out.exists()
    batch = tmp_path / "batch"
    rec = tmp_path / "copy.bag"
    shutil.copy(SAMPLE, rec)
    with pytest.raises(SystemExit) as exc:
        main(["replay", str(rec), "--each", "--student", str(empty), "--out", str(batch)])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and "not a ViLAM student" in err and not batch.exists()
