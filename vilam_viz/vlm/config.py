"""Config models of the VLM stage: frontier geometry, A_vlm maps, the ground-truth oracle, the
OpenAI-compatible client, and the `annotate` run that ties them together."""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, Literal
from urllib.parse import urlsplit

from pydantic import Field, model_validator

from vilam_viz.config import StrictModel
from vilam_viz.recording.config import RecordingConfig

Backend = Literal["oracle", "openai"]

# The `openai` client's own convention for the endpoint; honoured over the preset, under
# --config and --set (a vLLM or llama.cpp user who set it must not send their key elsewhere).
BASE_URL_ENV = "OPENAI_BASE_URL"


class FrontierConfig(StrictModel):
    """Three ground rectangles ahead of the robot (robot frame, REP-103: x forward, y left).

    The centre frontier spans |y| <= center_width/2; the left and right ones lie beside it,
    each side_width wide; all three run from `near` to `far` metres ahead of the robot origin.
    """

    near: float = Field(1.5, gt=0, description="near edge of every frontier, m ahead of the robot")
    far: float = Field(5.0, gt=0, description="far edge of every frontier, m ahead of the robot")
    center_width: float = Field(1.2, gt=0, description="width of the centre frontier, m")
    side_width: float = Field(2.0, gt=0, description="width of the left and right frontiers, m")
    horizon_s: float = Field(
        3.0,
        gt=0,
        description="'becomes crowded within' this many seconds (told to the VLM, used by the oracle)",
    )

    @model_validator(mode="after")
    def _far_beyond_near(self) -> FrontierConfig:
        if self.far <= self.near:
            raise ValueError(f"far ({self.far}) must be greater than near ({self.near})")
        return self


class MapConfig(StrictModel):
    """How frontier scores become the A_vlm attention map."""

    sigma_frac: float = Field(
        0.03,
        ge=0,
        description="Gaussian smoothing sigma as a fraction of the image width (0 = no smoothing)",
    )


OracleModel = Literal["oracle-gt-v1", "oracle-scene-v1"]


class SceneOracleConfig(StrictModel):
    """`oracle-scene-v1`: term weights and geometry (the rule is in `vlm/scene_oracle.py`)."""

    w_people: float = Field(1.0, ge=0, le=1, description="weight of the people (crowding) term")
    w_hazard: float = Field(
        1.0, ge=0, le=1, description="weight of static hazards below the LiDAR plane (curbs, steps)"
    )
    w_obstacle: float = Field(
        1.0, ge=0, le=1, description="weight of obstacles inside or blocking the frontier"
    )
    w_dead_end: float = Field(
        0.7, ge=0, le=1, description="weight of a frontier leading into a visibly enclosed dead end"
    )
    hazard_height_m: float = Field(
        0.35, gt=0, description="obstacles lower than this are hazards (the LiDAR plane), m"
    )
    robot_width_m: float = Field(0.67, gt=0, description="robot width a lane must hold, m")
    comfort_m: float = Field(
        0.2, ge=0, description="free width wanted each side of the robot for a lane to score 0, m"
    )
    lookahead_m: float = Field(
        3.0,
        ge=0,
        description="dead end: how far beyond the frontier's far edge a route must lead, m",
    )
    lookahead_side_m: float = Field(
        1.0,
        ge=0,
        description="dead end: lateral extent of the look-ahead box beyond the frontier, m",
    )
    cell_m: float = Field(0.05, gt=0, le=0.5, description="ground grid cell, m")


class OracleConfig(StrictModel):
    """Ground-truth oracle standing in for the VLM on synthetic recordings."""

    model: OracleModel = Field(
        "oracle-gt-v1",
        description="which oracle, recorded as the 'model' of its annotations: oracle-gt-v1 "
        "(people only) or oracle-scene-v1 (people, curbs, obstacles, dead ends; what the camera sees)",
    )
    dt_s: float = Field(0.1, gt=0, description="prediction step, s")
    margin: float = Field(
        0.3,
        ge=0,
        description="personal-space margin beyond a person's radius over which occupancy fades to 0, m",
    )
    discount_at_horizon: float = Field(
        0.5,
        ge=0,
        le=1,
        description="weight of an occupancy predicted at the horizon (1 now, linear in between)",
    )
    scene: SceneOracleConfig = Field(
        default_factory=SceneOracleConfig, description="oracle-scene-v1 only"
    )

    def settings(self) -> dict[str, object]:
        """What an annotation depends on: `scene` only for the scene oracle, so the
        people-only oracle's cached annotations keep their settings id."""
        d = self.model_dump(mode="json")
        if self.model != "oracle-scene-v1":
            d.pop("scene")
        return d


class OpenAIConfig(StrictModel):
    """An OpenAI-compatible chat-completions endpoint (OpenAI, vLLM, Ollama, llama.cpp server)."""

    base_url: str = Field("https://api.openai.com/v1", description="endpoint base URL (…/v1)")
    model: str = Field("gpt-4o", description="model name sent with each request")
    prompt: str = Field(
        "frontier_cot_v2",
        description="prompt version: a file vilam_viz/vlm/prompts/NAME.txt, or a path to a .txt file",
    )
    api_key_env: str = Field(
        "OPENAI_API_KEY", description="environment variable holding the API key (never written out)"
    )
    concurrency: int = Field(4, ge=1, le=256, description="requests in flight at once")
    rate_limit_per_s: float = Field(
        0.0, ge=0, description="at most this many requests per second (0 = unlimited)"
    )
    timeout_s: float = Field(
        60.0,
        gt=0,
        description="deadline for each HTTP request as a whole (connect to last body byte), s",
    )
    max_retries: int = Field(
        4, ge=0, description="retries of one request on 429, 5xx, timeouts and connection errors"
    )
    backoff_s: float = Field(1.0, ge=0, description="first retry delay, doubled on each retry, s")
    backoff_max_s: float = Field(
        30.0, ge=0, description="cap on one retry delay (and Retry-After), s"
    )
    max_answer_attempts: int = Field(
        3, ge=1, description="tries per frame when answers are malformed or refused"
    )
    abort_after_failures: int = Field(
        20,
        ge=1,
        description="stop the run after this many frames in a row fail on transport (endpoint down)",
    )
    max_tokens: int = Field(600, gt=0, description="completion token limit")
    temperature: float = Field(0.0, ge=0, le=2, description="sampling temperature")
    json_mode: bool = Field(
        False, description="send response_format=json_object (only for servers that support it)"
    )
    image_width: int = Field(
        640, gt=0, description="images wider than this are downscaled before sending, px"
    )
    jpeg_quality: int = Field(90, ge=10, le=100, description="JPEG quality of the image sent")
    detail: Literal["low", "high", "auto"] = Field("auto", description="image detail hint")


class VlmConfig(StrictModel):
    """Root config of `vilam-viz annotate` (presets in configs/vlm/)."""

    backend: Backend = Field(
        "oracle", description="oracle (ground truth, synthetic only) or openai"
    )
    every_s: float = Field(0.25, gt=0, description="annotate one frame every this many seconds")
    frontiers: FrontierConfig = Field(default_factory=FrontierConfig)
    map: MapConfig = Field(default_factory=MapConfig)
    oracle: OracleConfig = Field(default_factory=OracleConfig)
    openai: OpenAIConfig = Field(default_factory=OpenAIConfig)
    recording: RecordingConfig = Field(
        default_factory=RecordingConfig,
        description="how recordings are read (topics, and the camera used when there is no CameraInfo)",
    )


def environment_layer(environ: Mapping[str, str] | None = None) -> dict[str, Any]:
    """The config layer the environment gives: `openai.base_url` from OPENAI_BASE_URL, if set."""
    env = os.environ if environ is None else environ
    url = env.get(BASE_URL_ENV, "").strip()
    return {"openai": {"base_url": url}} if url else {}


def base_url_origin(
    config_layer: Mapping[str, Any] | None,
    config: Path | None,
    sets: Sequence[str],
    preset: Path | None,
    environ: Mapping[str, str] | None = None,
) -> str:
    """Which layer set `openai.base_url`: `--set`, the --config file, OPENAI_BASE_URL or the
    preset (the order they override each other in)."""
    if any(s.partition("=")[0].strip() == "openai.base_url" for s in sets):
        return "--set openai.base_url"
    openai = (config_layer or {}).get("openai")
    if isinstance(openai, Mapping) and "base_url" in openai:
        return f"--config {config}"
    if environment_layer(environ):
        return f"the environment variable {BASE_URL_ENV}"
    return f"the preset {preset}" if preset is not None else "the default"


def endpoint_host(base_url: str) -> str:
    """HOST[:PORT] of an endpoint URL (what is printed before the first request)."""
    parts = urlsplit(base_url)
    return parts.netloc or base_url


def settings_id(*sections: StrictModel, extra: str = "") -> str:
    """Short stable hash of config sections (and `extra`, e.g. a prompt's hash) whose change
    invalidates cached annotations."""
    dumps = [
        s.settings() if isinstance(s, OracleConfig) else s.model_dump(mode="json") for s in sections
    ]
    blob = json.dumps([dumps, extra], sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()[:12]
