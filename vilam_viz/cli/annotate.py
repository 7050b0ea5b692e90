"""`vilam-viz annotate`: frontier crowding scores for recordings, from the ground-truth oracle
(synthetic recordings) or a real VLM endpoint, appended to a resumable JSONL cache."""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from vilam_viz.cli.app import ConfigOpt, SetOpt, app, executor_opt, ray_address_opt, workers_opt
from vilam_viz.config import CONFIGS_DIR, dump_config
from vilam_viz.errors import ConfigError

if TYPE_CHECKING:
    from rich.console import Console
    from rich.progress import Progress

    from vilam_viz.executors import ExecutorSpec
    from vilam_viz.recording.inputs import InputLine
    from vilam_viz.vlm.annotate import AnnotateStats, Annotator
    from vilam_viz.vlm.config import VlmConfig

BACKENDS = ("oracle", "openai")


def parse_duration(text: str) -> float:
    """'0.25s', '250ms' or '0.25' (seconds) to seconds."""
    m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:e-?[0-9]+)?)\s*(ms|s)?\s*", text)
    if not m or float(m.group(1)) <= 0:
        raise ConfigError(f"--every {text!r}: expected a positive duration like 0.25s or 250ms")
    value = float(m.group(1))
    return value / 1000.0 if m.group(2) == "ms" else value


def names_camera(config: Path | None, sets: list[str]) -> bool:
    """Whether the user gave the camera: a `--set recording.camera…` (or `--set recording=FILE`
    with a camera), or a --config whose recording section has one."""
    from vilam_viz.config import read_yaml
    from vilam_viz.recording.options import read_layer

    for item in sets:
        key, _, value = item.partition("=")
        key = key.strip()
        if key == "recording.camera" or key.startswith("recording.camera."):
            return True
        if key == "recording" and value.strip():
            data = read_yaml(Path(value.strip()))
            if "camera" in data or "camera" in (data.get("recording") or {}):
                return True
    if config is not None:
        section = read_layer(config).get("recording")
        return isinstance(section, dict) and "camera" in section
    return False


@app.command("annotate")
def annotate_cmd(
    recordings: Annotated[
        list[Path], typer.Argument(help="Recordings (.bag, rosbag2 folder, .mcap, .db3).")
    ],
    out: Annotated[
        Path, typer.Option("--out", "-o", help="Annotation cache (JSONL, appended to).")
    ] = Path("annotations.jsonl"),
    every: Annotated[
        str | None, typer.Option("--every", help="Annotate one frame per period, e.g. 0.25s.")
    ] = None,
    vlm: Annotated[
        str,
        typer.Option(
            "--vlm",
            help="oracle: ground-truth stand-in for the VLM (synthetic recordings only); "
            "openai: a real OpenAI-compatible endpoint (preset configs/vlm/openai.yaml).",
        ),
    ] = "oracle",
    preview: Annotated[
        Path | None,
        typer.Option(
            "--preview",
            help="Write the marked image the VLM would receive for each frame on the --every "
            "grid into this folder (JPEG), and ask nothing.",
        ),
    ] = None,
    executor: Annotated[
        str | None, executor_opt("Where the recordings are annotated, one task each: ")
    ] = None,
    workers: Annotated[int, workers_opt("Processes (or a local Ray's CPUs).")] = 1,
    ray_address: Annotated[str | None, ray_address_opt()] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
) -> None:
    """Score the left/centre/right frontiers of RECORDING... every --every seconds into --out.

    Resumes: frames already in the cache (same recording, time, prompt version and model) are
    not asked again. The API key (env OPENAI_API_KEY) is never written anywhere. With
    --executor processes|ray each recording is a task; this process writes the cache.
    """
    from rich.console import Console

    from vilam_viz.executors import ExecutorSpec

    spec = ExecutorSpec.resolve(executor, workers, ray_address, default="local")
    cfg, preset = _annotate_config(recordings, vlm, every, config, set_ or [])
    console = Console(stderr=True)
    camera_given = names_camera(config, set_ or [])
    inputs = _inputs_printer(console, many=len(recordings) > 1)
    if preview is not None:  # what the VLM would see; no key, no request, no cache
        _write_previews(recordings, cfg, preview, camera_given, inputs, console)
        return
    from vilam_viz.vlm.annotate import make_annotator

    annotator = make_annotator(cfg)
    if vlm == "openai":  # where the images (and the key) go, before the first request
        _print_endpoint(console, cfg, annotator, config, set_ or [], preset)
    stats = _annotate_with_progress(
        recordings, cfg, out, annotator, spec, camera_given, inputs, console
    )
    what = _annotator_summary(annotator, cfg)
    typer.echo(
        f"{what}: {stats.done} annotated, {stats.failed} failed ({stats.failed_attempts} failed "
        f"attempts), {stats.cached} already cached, {stats.requests} requests in "
        f"{stats.elapsed_s:.1f} s -> {out}"
    )


def _annotator_summary(annotator: Annotator, cfg: VlmConfig) -> str:
    """What answered, for the closing line: the oracle said to be a stand-in, or the VLM with
    its endpoint and prompt version."""
    if annotator.source == "oracle":
        return f"ground-truth oracle {annotator.model} (a stand-in for the VLM, not a VLM)"
    return f"VLM {annotator.model} at {cfg.openai.base_url}, prompt {annotator.prompt_version}"


def _annotate_config(
    recordings: list[Path], vlm: str, every: str | None, config: Path | None, sets: list[str]
) -> tuple[VlmConfig, Path]:
    """The resolved VLM config (and the backend's preset file it layers over), after checking
    --vlm and that every recording exists.

    One recording config: a configs/recording/X.yaml --config is read as the recording section;
    for a real VLM the endpoint follows the openai client's OPENAI_BASE_URL over the preset."""
    from vilam_viz.recording.options import load_with_recording
    from vilam_viz.vlm.config import BASE_URL_ENV, VlmConfig, environment_layer

    if vlm not in BACKENDS:
        raise ConfigError(f"--vlm {vlm!r}: choose one of {', '.join(BACKENDS)}")
    preset = CONFIGS_DIR / "vlm" / f"{vlm}.yaml"
    env = (environment_layer(), f"the environment ({BASE_URL_ENV})") if vlm == "openai" else None
    cfg = load_with_recording(VlmConfig, config, sets, preset=preset, environment=env)
    if every is not None:
        cfg.every_s = parse_duration(every)
    for p in recordings:
        if not p.exists():
            raise ConfigError(f"{p}: no such recording")
    return cfg, preset


def _inputs_printer(console: Console, *, many: bool) -> Callable[[Path, list[InputLine]], None]:
    """The `on_inputs` callback: the replay's inputs statement for what annotating uses, each
    under its recording's name when there are several."""

    def inputs(path: Path, lines: list[InputLine]) -> None:
        if many:
            console.print(f"recording: {path}", soft_wrap=True, highlight=False, markup=False)
        for x in lines:
            console.print(f"inputs: {x.text()}", soft_wrap=True, highlight=False, markup=False)

    return inputs


def _write_previews(
    recordings: list[Path],
    cfg: VlmConfig,
    preview: Path,
    camera_given: bool,
    inputs: Callable[[Path, list[InputLine]], None],
    console: Console,
) -> None:
    """--preview: write the marked images the VLM would receive and say how many; no key, no
    request, no cache."""
    from vilam_viz.vlm.annotate import preview_recordings

    written, notes = preview_recordings(
        recordings, cfg, preview, camera_given=camera_given, on_inputs=inputs
    )
    for note in notes:
        console.print(f"note: {note}", soft_wrap=True, highlight=False, markup=False)
    typer.echo(
        f"preview: {len(written)} marked images (what the VLM receives: frontiers drawn, "
        f"{cfg.openai.image_width} px wide at most, JPEG quality {cfg.openai.jpeg_quality}) "
        f"-> {preview}/"
    )


def _print_endpoint(
    console: Console,
    cfg: VlmConfig,
    annotator: object,
    config: Path | None,
    sets: list[str],
    preset: Path,
) -> None:
    """Where the images (and the key) go, and where that setting came from."""
    from vilam_viz.config import read_yaml
    from vilam_viz.vlm.config import base_url_origin, endpoint_host

    origin = base_url_origin(None if config is None else read_yaml(config), config, sets, preset)
    key = cfg.openai.api_key_env
    has_key = getattr(getattr(annotator, "client", None), "has_key", True)
    console.print(
        f"VLM endpoint: {endpoint_host(cfg.openai.base_url)} ({cfg.openai.base_url}, from "
        f"{origin}); key: {'from ' + key if has_key else key + ' unset, none sent'}",
        soft_wrap=True,
        highlight=False,
    )


def _annotate_with_progress(
    recordings: list[Path],
    cfg: VlmConfig,
    out: Path,
    annotator: Annotator,
    spec: ExecutorSpec,
    camera_given: bool,
    inputs: Callable[[Path, list[InputLine]], None],
    console: Console,
) -> AnnotateStats:
    """Annotate the recordings into the cache `out` under a progress bar; the resolved config
    is written beside the cache once there is one (a refused run writes nothing)."""
    from vilam_viz.vlm.annotate import annotate_recordings

    config_file = out.with_name(out.stem + ".config.yaml")
    # started on the first update, so an error found while opening the recordings is one line
    progress, show = _progress_bar(console)
    try:
        stats = annotate_recordings(
            recordings,
            cfg,
            out,
            on_progress=show,
            annotator=annotator,
            executor=spec,
            camera_given=camera_given,
            on_inputs=inputs,
            on_first_write=lambda: dump_config(cfg, config_file),
        )
        stats.expected = stats.cached + stats.done + stats.failed  # the estimate, now exact
        show(stats)
    finally:
        if progress.live.is_started:
            progress.stop()
    return stats


def _progress_bar(console: Console) -> tuple[Progress, Callable[[AnnotateStats], None]]:
    """The progress bar (done, failed, cached, remaining; rates) and its `on_progress`
    callback, which starts it on the first update."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    columns = (
        TextColumn("[bold]annotate"),
        BarColumn(),
        TextColumn("{task.fields[counts]}"),
        TextColumn("{task.fields[rate]}"),
        TimeElapsedColumn(),
    )
    progress = Progress(*columns, console=console)
    task = progress.add_task("annotate", total=None, counts="", rate="")

    def show(s: AnnotateStats) -> None:
        if not progress.live.is_started:
            progress.start()
        handled = s.cached + s.done + s.failed
        total = max(s.expected or 0, handled)
        asked = s.done + s.failed
        dt = max(s.elapsed_s, 1e-9)
        progress.update(
            task,
            total=total,
            completed=handled,
            counts=f"done {s.done} · failed {s.failed} · cached {s.cached} · "
            f"remaining {total - handled}",
            rate=f"{asked / dt:.1f} ann/s · {s.requests / dt:.1f} req/s",
        )

    return progress, show
