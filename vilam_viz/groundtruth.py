"""The simulator's ground-truth record, written to recordings on `GROUND_TRUTH_TOPIC` as JSON."""

# Neutral ground between sim (writes it), recording (reads it into Frames) and the VLM oracle,
# metrics and viz (consume it). Only synthetic recordings carry it.

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field
from typing import Any, Literal, get_args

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
        """The record as compact JSON (the ground-truth topic's payload)."""
        return json.dumps(asdict(self), separators=(",", ":"))

    @classmethod
    def from_json(cls, text: str) -> GroundTruth:
        """Parse a record strictly: a damaged one (a flipped byte in a key or value) raises
        GroundTruthError naming what is wrong, never a TypeError or KeyError."""
        try:
            d = json.loads(text)
        except (ValueError, RecursionError) as err:  # JSONDecodeError, UnicodeDecodeError
            raise GroundTruthError(f"ground-truth record is not JSON ({err})") from None
        d = _fields(d, "ground-truth record", _REQUIRED, _OPTIONAL)
        goal = d["goal"]
        return cls(
            stamp_ns=_int(d["stamp_ns"], "stamp_ns"),
            scenario=_str(d["scenario"], "scenario"),
            robot=_numbers(d["robot"], 3, "robot"),  # type: ignore[arg-type]
            robot_twist=_numbers(d["robot_twist"], 2, "robot_twist"),  # type: ignore[arg-type]
            goal=None if goal is None else _numbers(goal, 2, "goal"),  # type: ignore[arg-type]
            people=[_person(p, i) for i, p in enumerate(_list(d.get("people", []), "people"))],
            obstacles=_obstacles(_list(d.get("obstacles", []), "obstacles")),
            collision=_opt_str(d.get("collision"), "collision"),
        )


class GroundTruthError(ValueError):
    """A ground-truth record that does not parse; the recording reader turns it into a
    RecordingError naming the file, topic and time (this module does not know them)."""


_REQUIRED = ("stamp_ns", "scenario", "robot", "robot_twist", "goal")
_OPTIONAL = ("people", "obstacles", "collision")  # absent in older recordings
_PERSON_STATES = frozenset(get_args(PersonState))
_OBSTACLE_KINDS = frozenset(get_args(ObstacleKind))


def _fields(
    d: object, what: str, required: tuple[str, ...], optional: tuple[str, ...] = ()
) -> dict[str, Any]:
    if not isinstance(d, dict):
        raise GroundTruthError(f"{what} is {type(d).__name__}, not an object")
    missing = [k for k in required if k not in d]
    unknown = sorted(str(k) for k in d if k not in required and k not in optional)
    if missing or unknown:
        parts = ([f"missing {missing}"] if missing else []) + (
            [f"unknown {unknown}"] if unknown else []
        )
        raise GroundTruthError(f"{what} has damaged keys: {', '.join(parts)}")
    return d


def _num(v: object, what: str) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise GroundTruthError(f"ground truth {what} is {v!r:.40}, not a finite number")
    return float(v)


def _int(v: object, what: str) -> int:
    if isinstance(v, bool) or not isinstance(v, int):
        raise GroundTruthError(f"ground truth {what} is {v!r:.40}, not an integer")
    return v


def _str(v: object, what: str) -> str:
    if not isinstance(v, str):
        raise GroundTruthError(f"ground truth {what} is {v!r:.40}, not a string")
    return v


def _opt_str(v: object, what: str) -> str | None:
    return None if v is None else _str(v, what)


def _list(v: object, what: str) -> list[Any]:
    if not isinstance(v, list):
        raise GroundTruthError(f"ground truth {what} is {type(v).__name__}, not a list")
    return v


def _numbers(v: object, n: int, what: str) -> tuple[float, ...]:
    items = _list(v, what)
    if len(items) != n:
        raise GroundTruthError(f"ground truth {what} has {len(items)} values, not {n}")
    return tuple(_num(x, what) for x in items)


def _person(p: object, i: int) -> PersonGT:
    what = f"people[{i}]"
    d = _fields(p, f"ground truth {what}", ("id", "x", "y", "vx", "vy", "radius"), ("state",))
    state = d.get("state", "walking")
    if state not in _PERSON_STATES:
        raise GroundTruthError(f"ground truth {what}.state is {state!r:.40}")
    x, y, vx, vy, radius = (_num(d[k], f"{what}.{k}") for k in ("x", "y", "vx", "vy", "radius"))
    return PersonGT(_int(d["id"], f"{what}.id"), x, y, vx, vy, radius, state=state)


# The last record's obstacles, as parsed and as read: a recording's static obstacles repeat in
# every frame's record, so an equal list (compared as parsed JSON, before any check) reuses the
# frozen ObstacleGTs instead of checking every corner again (~0.2 ms a frame of 16 obstacles).
_last_obstacles: tuple[list[Any], list[ObstacleGT]] = ([], [])


def _obstacles(raw: list[Any]) -> list[ObstacleGT]:
    global _last_obstacles
    seen, parsed = _last_obstacles  # (one read: another thread may replace the pair)
    if raw and raw == seen:
        return list(parsed)
    parsed = [_obstacle(o, i) for i, o in enumerate(raw)]
    _last_obstacles = (raw, parsed)
    return list(parsed)


def _obstacle(o: object, i: int) -> ObstacleGT:
    what = f"obstacles[{i}]"
    d = _fields(o, f"ground truth {what}", ("id", "kind", "polygon", "height"))
    if d["kind"] not in _OBSTACLE_KINDS:
        raise GroundTruthError(f"ground truth {what}.kind is {d['kind']!r:.40}")
    polygon = [_numbers(v, 2, f"{what}.polygon") for v in _list(d["polygon"], f"{what}.polygon")]
    return ObstacleGT(
        _int(d["id"], f"{what}.id"),
        d["kind"],
        polygon,  # type: ignore[arg-type]
        _num(d["height"], f"{what}.height"),
    )
