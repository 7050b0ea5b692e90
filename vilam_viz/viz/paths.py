"""Every entity path the recordings use, in one place (the viewer layout and tests rely on them);
all under an optional `/runs/<variant>` prefix so ablations share one timeline."""

# Layout:
#   /camera/image                          camera frame (JPEG), logged once per frame
#   /camera/attention/<map>                low-res Jet RGBA heat map (teacher, vlm, vilam, ...)
#   /camera/plan/<method>/candidates       projected DWA candidates, coloured by total cost
#   /camera/plan/<method>/chosen           the chosen candidate, highlighted
#   /camera/human_future                   the human's actual path over the horizon, projected
#   /world/robot                           robot pose (Transform3D); children in the robot frame:
#   /world/robot/body, /scan, /plan/<method>/{candidates,chosen}, /human_future
#   /world/path/<name>                     driven paths in the world frame (human, or a method)
#   /world/people, /world/obstacles, /world/goal   ground truth (synthetic runs)
#   /plots/v/<series>, /plots/w/<series>   commands of each method and the human
#   /plots/cost/<method>/<term>            cost terms of the chosen candidate
#   /plots/error/<method>/<metric>         |Δv|, |Δω|, Fréchet against the human
#   /plots/agreement/<pair>/<measure>      cosine, SSIM, missed mass between maps
#   /plots/latency/<stage>                 per-stage latency, ms
#   /summary                               the run's summary (Markdown)
#   /bookmarks                             failure bookmarks (text log)
# The three camera views share one logged image and differ only in which map and which planner's
# candidates they include (blueprint contents), so the JPEG is stored once per frame.

from __future__ import annotations

import functools
import re
from dataclasses import dataclass

__all__ = ["FRAME_TIMELINE", "ROS_TIME_TIMELINE", "EntityPaths", "check_name", "variant_prefix"]

FRAME_TIMELINE = "frame"  # sequence: the frame index
ROS_TIME_TIMELINE = "ros_time"  # timestamp: the frame's stamp in ns

_NAME = re.compile(r"^[A-Za-z0-9_.\-]+$")


def check_name(name: str) -> str:
    """An entity-path part must be a plain name (letters, digits, _ . -); returns it."""
    if not _NAME.match(name):
        raise ValueError(f"{name!r} is not a valid entity name (use letters, digits, _ . -)")
    return name


@functools.lru_cache(maxsize=4096)
def _join(prefix: str, parts: tuple[str, ...]) -> str:
    # a sink asks for the same ~90 paths every record: checked and joined once (a bad name
    # raises every time, exceptions are not cached)
    return "/".join([prefix, *(check_name(p) for p in parts)])


def variant_prefix(variant: str) -> str:
    """The prefix for one run of an ablation: `/runs/<variant>`."""
    return f"/runs/{check_name(variant)}"


@dataclass(frozen=True)
class EntityPaths:
    """Entity paths of one run, under `prefix` ('' or '/runs/<variant>')."""

    prefix: str = ""

    def __post_init__(self) -> None:
        p = self.prefix.rstrip("/")
        if p and not p.startswith("/"):
            p = "/" + p
        for part in p.split("/")[1:]:
            check_name(part)
        object.__setattr__(self, "prefix", p)

    @classmethod
    def for_variant(cls, variant: str | None) -> EntityPaths:
        """Paths under `/runs/<variant>` (no prefix for None)."""
        return cls(variant_prefix(variant) if variant else "")

    def _p(self, *parts: str) -> str:
        return _join(self.prefix, parts)

    # camera
    @property
    def camera(self) -> str:
        """`<prefix>/camera`."""
        return self._p("camera")

    @property
    def camera_image(self) -> str:
        """`<prefix>/camera/image`."""
        return self._p("camera", "image")

    def attention(self, map_key: str) -> str:
        """`<prefix>/camera/attention/<map_key>`."""
        return self._p("camera", "attention", map_key)

    def camera_plan(self, method: str) -> str:
        """`<prefix>/camera/plan/<method>`."""
        return self._p("camera", "plan", method)

    @property
    def camera_human_future(self) -> str:
        """`<prefix>/camera/human_future`."""
        return self._p("camera", "human_future")

    # world (top-down)
    @property
    def world(self) -> str:
        """`<prefix>/world`."""
        return self._p("world")

    @property
    def robot(self) -> str:
        """`<prefix>/world/robot`."""
        return self._p("world", "robot")

    @property
    def robot_body(self) -> str:
        """`<prefix>/world/robot/body`."""
        return self._p("world", "robot", "body")

    @property
    def scan(self) -> str:
        """`<prefix>/world/robot/scan`."""
        return self._p("world", "robot", "scan")

    def world_plan(self, method: str) -> str:
        """`<prefix>/world/robot/plan/<method>`."""
        return self._p("world", "robot", "plan", method)

    @property
    def world_human_future(self) -> str:
        """`<prefix>/world/robot/human_future`."""
        return self._p("world", "robot", "human_future")

    def world_path(self, name: str) -> str:
        """`<prefix>/world/path/<name>`."""
        return self._p("world", "path", name)

    @property
    def people(self) -> str:
        """`<prefix>/world/people`."""
        return self._p("world", "people")

    @property
    def obstacles(self) -> str:
        """`<prefix>/world/obstacles`."""
        return self._p("world", "obstacles")

    @property
    def goal(self) -> str:
        """`<prefix>/world/goal`."""
        return self._p("world", "goal")

    # plots
    @property
    def plots(self) -> str:
        """`<prefix>/plots`."""
        return self._p("plots")

    def plot_v(self, series: str) -> str:
        """`<prefix>/plots/v/<series>`."""
        return self._p("plots", "v", series)

    def plot_w(self, series: str) -> str:
        """`<prefix>/plots/w/<series>`."""
        return self._p("plots", "w", series)

    def plot_cost(self, method: str, term: str) -> str:
        """`<prefix>/plots/cost/<method>/<term>`."""
        return self._p("plots", "cost", method, term)

    def plot_error(self, method: str, metric: str) -> str:
        """`<prefix>/plots/error/<method>/<metric>`."""
        return self._p("plots", "error", method, metric)

    def plot_agreement(self, pair: str, measure: str) -> str:
        """`<prefix>/plots/agreement/<pair>/<measure>`."""
        return self._p("plots", "agreement", pair, measure)

    def plot_latency(self, stage: str) -> str:
        """`<prefix>/plots/latency/<stage>`."""
        return self._p("plots", "latency", stage)

    def plot_probe(self, map_name: str, cls: str) -> str:
        """`<prefix>/plots/probe/<map>/<cls>`: the attention probe (mean map on people, ...)."""
        return self._p("plots", "probe", map_name, cls)

    # text
    @property
    def summary(self) -> str:
        """`<prefix>/summary`."""
        return self._p("summary")

    @property
    def bookmarks(self) -> str:
        """`<prefix>/bookmarks`."""
        return self._p("bookmarks")
