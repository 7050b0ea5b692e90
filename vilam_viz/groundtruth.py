"""The simulator's ground-truth record, written to recordings on `GROUND_TRUTH_TOPIC` as JSON.

Neutral ground between sim (writes it), recording (reads it into Frames) and the VLM oracle,
metrics and viz (consume it). Only synthetic recordings carry it.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from typing import Any, Literal

GROUND_TRUTH_TOPIC = "/vilam/ground_truth"
GROUND_TRUTH_MSGTYPE = "std_msgs/msg/String"

PersonState = Literal["walking", "standing", "sitting"]
ObstacleKind = Literal["box", "fence", "post", "pillar", "chair", "table", "curb", "wall"]


@dataclass(frozen=True)
class PersonGT:
    id: int
    x: float
    y: float
    vx: float
    vy: float
    radius: float
    state: PersonState = "walking"


@dataclass(frozen=True)
class ObstacleGT:
    id: int
    kind: ObstacleKind
    polygon: list[tuple[float, float]]  # footprint, world frame, counter-clockwise
    height: float


@dataclass(frozen=True)
class GroundTruth:
    stamp_ns: int
    scenario: str
    robot: tuple[float, float, float]  # x, y, yaw in the world frame
    robot_twist: tuple[float, float]  # v, w
    goal: tuple[float, float] | None
    people: list[PersonGT] = field(default_factory=list)
    obstacles: list[ObstacleGT] = field(default_factory=list)
    collision: str | None = None  # None, or "person" / "obstacle" / "curb"

    def to_json(self) -> str:
        return json.dumps(asdict(self), separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> GroundTruth:
        d: dict[str, Any] = json.loads(text)
        return cls(
            stamp_ns=int(d["stamp_ns"]),
            scenario=str(d["scenario"]),
            robot=tuple(d["robot"]),
            robot_twist=tuple(d["robot_twist"]),
            goal=tuple(d["goal"]) if d.get("goal") is not None else None,
            people=[PersonGT(**p) for p in d.get("people", [])],
            obstacles=[
                ObstacleGT(**{**o, "polygon": [tuple(v) for v in o["polygon"]]})
                for o in d.get("obstacles", [])
            ],
            collision=d.get("collision"),
        )
