"""Logging of time series (commands, cost terms, errors, agreement, latency): one entity per
series; the static styling of every series is logged once from the run's `RunContents`."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import rerun as rr

from vilam_viz.figures.style import method_color, method_label
from vilam_viz.types import Twist2D
from vilam_viz.viz.contents import RunContents
from vilam_viz.viz.paths import EntityPaths

__all__ = [
    "FEW_POINTS",
    "SeriesStyle",
    "log_agreement",
    "log_commands",
    "log_cost_terms",
    "log_errors",
    "log_latency",
    "log_scalar",
    "log_series_markers",
    "log_series_styles",
    "series_styles",
]

_TERM_COLORS = [(90, 200, 255), (255, 120, 80), (170, 230, 90), (230, 200, 60), (200, 140, 255)]
_PAIR_COLORS = [
    (90, 200, 255),
    (30, 120, 200),
    (255, 180, 60),
    (200, 110, 20),
    (170, 230, 90),
    (90, 160, 40),
    (255, 110, 160),
    (190, 60, 110),
]


def log_scalar(rec: rr.RecordingStream, entity: str, value: float | None) -> bool:
    """Log one value; None or NaN logs nothing (a gap in the plot). Returns whether it logged."""
    if value is None or not math.isfinite(float(value)):
        return False
    rec.log(entity, rr.Scalars(float(value)))
    return True


def log_commands(
    rec: rr.RecordingStream,
    paths: EntityPaths,
    commands: Mapping[str, Twist2D | Sequence[float] | None],
    human: Twist2D | Sequence[float] | None = None,
) -> None:
    """v and ω of each method's command (and the human's) at /plots/{v,w}/<method>."""
    items = dict(commands)
    if human is not None:
        items["human"] = human
    for name, cmd in items.items():
        if cmd is None:
            continue
        v, w = (float(x) for x in cmd)
        log_scalar(rec, paths.plot_v(name), v)
        log_scalar(rec, paths.plot_w(name), w)


def log_cost_terms(
    rec: rr.RecordingStream, paths: EntityPaths, method: str, terms: Mapping[str, float | None]
) -> None:
    """The chosen candidate's cost terms (e.g. goal, social, total) for one method."""
    for term, value in terms.items():
        log_scalar(rec, paths.plot_cost(method, term), value)


def log_errors(
    rec: rr.RecordingStream, paths: EntityPaths, method: str, errors: Mapping[str, float | None]
) -> None:
    """Open-loop errors against the human (dv, dw, frechet) for one method."""
    for metric, value in errors.items():
        log_scalar(rec, paths.plot_error(method, metric), value)


def log_agreement(
    rec: rr.RecordingStream, paths: EntityPaths, pair: str, measures: Mapping[str, float | None]
) -> None:
    """Attention agreement of one pair of maps (e.g. 'vilam_vs_vlm': cosine, ssim, missed)."""
    for measure, value in measures.items():
        log_scalar(rec, paths.plot_agreement(pair, measure), value)


def log_latency(
    rec: rr.RecordingStream, paths: EntityPaths, latencies_ms: Mapping[str, float | None]
) -> None:
    """Per-stage latency, ms (None: a gap)."""
    for stage, value in latencies_ms.items():
        log_scalar(rec, paths.plot_latency(stage), value)


SeriesStyle = tuple[str, tuple[int, int, int], float]  # name, colour, line width

# a series with at most this many values also gets a marker at each value: a line needs two
# points, so a one-frame run's values were invisible, and a few points read better as dots
FEW_POINTS = 20


def series_styles(paths: EntityPaths, contents: RunContents) -> dict[str, SeriesStyle]:
    """Name, colour and width of every series the run will log, by entity."""
    out: dict[str, SeriesStyle] = {}
    series = [*contents.methods, *(["human"] if contents.has_human else [])]
    for name in series:
        width = 2.5 if name == "human" else 1.5
        label = contents.human_label if name == "human" and contents.human_label else None
        label = label or method_label(name)
        out[paths.plot_v(name)] = (label, method_color(name), width)
        out[paths.plot_w(name)] = (label, method_color(name), width)
    for method in contents.methods:
        for i, term in enumerate(contents.cost_terms):
            color = _TERM_COLORS[i % len(_TERM_COLORS)]
            out[paths.plot_cost(method, term)] = (f"{method} {term}", color, 1.5)
        for metric in contents.error_metrics:
            out[paths.plot_error(method, metric)] = (
                f"{method_label(method)} {metric}",
                method_color(method),
                1.5,
            )
    k = 0
    for pair in contents.agreement_pairs:
        for measure in contents.agreement_measures:
            color = _PAIR_COLORS[k % len(_PAIR_COLORS)]
            out[paths.plot_agreement(pair, measure)] = (f"{pair} {measure}", color, 1.5)
            k += 1
    for i, stage in enumerate(contents.latency_stages):
        color = _TERM_COLORS[i % len(_TERM_COLORS)]
        out[paths.plot_latency(stage)] = (f"{stage} ms", color, 1.5)
    return out


def log_series_styles(rec: rr.RecordingStream, paths: EntityPaths, contents: RunContents) -> None:
    """Static names and colours for every series the run will log (call once at the start)."""
    for entity, (name, color, width) in series_styles(paths, contents).items():
        rec.log(entity, rr.SeriesLines(names=name, colors=[color], widths=width), static=True)


def log_series_markers(
    rec: rr.RecordingStream, entity: str, style: SeriesStyle | None = None
) -> None:
    """A marker at each value of a series (beside its line), in its colour: for a series with
    few values (`FEW_POINTS`), where a line alone shows little or, for one value, nothing."""
    if style is None:
        rec.log(entity, rr.SeriesPoints(markers="circle", marker_sizes=3.0), static=True)
        return
    name, color, _ = style
    rec.log(
        entity,
        rr.SeriesPoints(names=name, colors=[color], markers="circle", marker_sizes=3.0),
        static=True,
    )
