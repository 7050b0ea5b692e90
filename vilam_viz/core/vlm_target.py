"""The VLM target at each frame: the ground-truth ORACLE (a stand-in, not a VLM) or an annotation
cache, held between annotated frames and marked stale when older than `max_age_s`."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Literal

import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.core.config import VlmTargetConfig
from vilam_viz.core.observation import Observation
from vilam_viz.errors import VlmError
from vilam_viz.geometry import Size
from vilam_viz.vlm.frontiers import FrontierScores
from vilam_viz.vlm.maps import resample_map, vlm_map

if TYPE_CHECKING:
    from vilam_viz.vlm.cache import AnnotationStore

__all__ = ["VlmSource", "VlmTarget", "VlmTargetProvider", "resolve_vlm_source"]

VlmSource = Literal["oracle", "cache", "none"]  # where a run's VLM target comes from


@dataclass(frozen=True)
class VlmTarget:
    """The VLM target held at one frame: P(f) of each frontier and A_vlm at image size."""

    scores: FrontierScores
    map: np.ndarray  # (H', W') float32 in [0, 1]: the camera's resolution × vlm.map_scale
    annotated_ns: int  # time of the frame the annotation was made for
    age_s: float  # how old the held annotation is at this frame
    stale: bool  # older than max_age_s
    fresh: bool  # a new annotation arrived at this frame
    source: Literal["oracle", "cache"]
    model: str  # e.g. "oracle-gt-v1" (the ground-truth oracle, not a VLM) or "gpt-4o"
    reasoning: str = ""

    def at(self, size: Size) -> np.ndarray:
        """A_vlm resampled to `size` by area averaging (the models' native resolution)."""
        return resample_map(self.map, size.hw)


class VlmTargetProvider:
    """Gives the VLM target at each frame from the oracle or an annotation cache, held in
    between."""

    # Oracle: one frame per `every_s` (on a grid from the first frame, as `vilam-viz annotate` picks
    # them) is scored from ground truth; with `latency_s` > 0 its answer becomes usable only that
    # much later (an online VLM's delay, for closed-loop runs). Cache: the newest successful
    # annotation at or before the frame (`AnnotationStore.lookup`).

    def __init__(
        self,
        cfg: VlmTargetConfig,
        source: Literal["oracle", "cache"],
        store: AnnotationStore | None = None,
        *,
        latency_s: float = 0.0,
    ) -> None:
        if source == "cache" and store is None:
            raise VlmError("a cache VLM target needs an annotation store")
        self.cfg = cfg
        self.source: Literal["oracle", "cache"] = source
        self.store = store
        self.latency_ns = round(latency_s * 1e9)
        self.model = cfg.oracle.model if source == "oracle" else (cfg.model or "")
        self._t0: int | None = None
        self._last_bin = -1
        self._pending: list[
            tuple[int, int, FrontierScores, str]
        ] = []  # (usable, made, scores, why)
        self._held: tuple[int, FrontierScores, str] | None = None
        self._cam_src: CameraModel | None = None
        self._cam: CameraModel | None = None
        # the last A_vlm and what it was made from: an annotation is held over several frames,
        # and the map (read-only) is the same while camera, scores and config are
        self._last_map: tuple[CameraModel, FrontierScores, str, np.ndarray] | None = None

    def reset(self) -> None:
        """Forget the held annotation and the query grid (a new episode or recording)."""
        self._t0, self._last_bin, self._pending, self._held = None, -1, [], None

    def map_camera(self, camera: CameraModel) -> CameraModel:
        """The camera A_vlm is computed for: `camera` scaled by `map_scale`."""
        s = self.cfg.map_scale
        if s >= 1.0:
            return camera
        return camera.scaled(max(1, round(camera.width * s)), max(1, round(camera.height * s)))

    def _map(self, camera: CameraModel, scores: FrontierScores) -> np.ndarray:
        cfg = self.cfg.frontiers.model_dump_json() + self.cfg.map.model_dump_json()
        last = self._last_map
        if last is not None and last[0] is camera and last[1] == scores and last[2] == cfg:
            return last[3]
        a = vlm_map(camera, scores, self.cfg.frontiers, self.cfg.map)
        self._last_map = (camera, scores, cfg, a)
        return a

    def _camera(self, camera: CameraModel) -> CameraModel:
        if self._cam_src is not camera:
            self._cam_src, self._cam = camera, self.map_camera(camera)
        assert self._cam is not None
        return self._cam

    def _oracle(self, obs: Observation) -> tuple[int, FrontierScores, str, bool] | None:
        from vilam_viz.vlm.oracle import oracle_scores

        t = obs.stamp_ns
        if self._t0 is None or t < self._t0:
            self.reset()
            self._t0 = t
        b = (t - self._t0) // max(1, round(self.cfg.every_s * 1e9))
        if b > self._last_bin:
            self._last_bin = int(b)
            if obs.ground_truth is None:
                raise VlmError(
                    f"recording {obs.recording_id!r}: frame at {t} ns has no ground truth; the "
                    "oracle works only on synthetic recordings (set vlm.source=cache and "
                    "vlm.annotations=FILE from `vilam-viz annotate --vlm openai`)"
                )
            scores = oracle_scores(obs.ground_truth, self.cfg.frontiers, self.cfg.oracle)
            n = len(obs.ground_truth.people)
            why = f"ground-truth oracle (not a VLM): {n} {'person' if n == 1 else 'people'}"
            self._pending.append((t + self.latency_ns, t, scores, why))
        fresh = False
        while self._pending and self._pending[0][0] <= t:
            _, made, scores, why = self._pending.pop(0)
            self._held, fresh = (made, scores, why), True
        if self._held is None:
            return None
        return (*self._held, fresh)

    def _cache(self, obs: Observation) -> tuple[int, FrontierScores, str, bool] | None:
        assert self.store is not None
        held = self.store.lookup(
            obs.recording_id, obs.stamp_ns, self.cfg.model, self.cfg.prompt_version
        )
        if held is None or held.annotation.scores is None:
            return None
        made = held.annotation.stamp_ns
        fresh = self._held is None or self._held[0] != made
        self._held = (made, held.annotation.scores, held.annotation.reasoning)
        self.model = held.annotation.model
        return (made, held.annotation.scores, held.annotation.reasoning, fresh)

    def at(self, obs: Observation) -> VlmTarget | None:
        """The target held at `obs` (None before the first annotation is usable)."""
        got = self._oracle(obs) if self.source == "oracle" else self._cache(obs)
        if got is None:
            return None
        made, scores, why, fresh = got
        age = max(0, obs.stamp_ns - made) * 1e-9
        return VlmTarget(
            scores=scores,
            map=self._map(self._camera(obs.camera), scores),
            annotated_ns=made,
            age_s=age,
            stale=age > self.cfg.max_age_s,
            fresh=fresh,
            source=self.source,
            model=self.model,
            reasoning=why,
        )


def resolve_vlm_source(cfg: VlmTargetConfig, has_ground_truth: bool) -> VlmSource:
    """'auto' -> the cache when annotations are configured, else the oracle on synthetic frames
    (with ground truth), else none."""
    if cfg.source != "auto":
        return cfg.source
    if cfg.annotations is not None:
        return "cache"
    return "oracle" if has_ground_truth else "none"
