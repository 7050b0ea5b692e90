"""rosbags typestores every format decodes with: the stock stores, filling what a file's own
definitions lack, and telling whether differently named types share one wire layout."""

from __future__ import annotations

import functools
import re
import threading
from collections.abc import Collection, Iterator, Mapping
from typing import Any

from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from vilam_viz.recording.topics import normalize_msgtype

SERVICE_EVENT = re.compile(r"^[^/]+/srv/[^/]+_Event$")  # rosbag2 service-event topics


def default_typestore(ros1: bool) -> Typestore:
    """Stock types for filling definitions a file lacks; Noetic has no tf2_msgs, so add TFMessage."""
    if not ros1:
        return get_typestore(Stores.ROS2_HUMBLE)
    ts = get_typestore(Stores.ROS1_NOETIC)
    ts.register(
        get_types_from_msg(
            "geometry_msgs/TransformStamped[] transforms\n", "tf2_msgs/msg/TFMessage"
        )
    )
    return ts


class _StockDefs(Mapping[str, Any]):
    """The stock store's definitions, the store made on the first name the empty store (rosbags'
    base, always loaded) does not answer: `builtin_interfaces` Time and Duration, which every
    ROS 1 header refers to, are the same in both (checked in tests/recording/test_formats.py)."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.base = get_typestore(Stores.EMPTY).fielddefs
        self.store: Typestore | None = None

    def _all(self) -> dict[str, Any]:
        if self.store is None:
            self.store = default_typestore(self.ros1)
        return self.store.fielddefs

    def __getitem__(self, name: str) -> Any:
        if self.store is None and name in self.base:
            return self.base[name]
        return self._all()[name]

    def __contains__(self, name: object) -> bool:
        if self.store is None and name in self.base:
            return True
        return name in self._all()

    def __iter__(self) -> Iterator[str]:
        return iter(self._all())

    def __len__(self) -> int:
        return len(self._all())


class StockTypes:
    """The stock types of `default_typestore(ros1)` for filling what a file's definitions lack,
    the store made only when a name outside the empty store is asked for: rosbags' ROS 1 Noetic
    store is a module of 164 message classes (without it, opening the sample bag took a median
    42 ms of CPU instead of 168 ms), and a bag with complete definitions (the sample) asks only
    for `builtin_interfaces/msg/Time`."""

    def __init__(self, ros1: bool) -> None:
        self.ros1 = ros1
        self.fielddefs: Mapping[str, Any] = _StockDefs(ros1)


@functools.lru_cache(maxsize=512)
def parsed_msg(text: str, msgtype: str) -> dict[str, Any]:
    """`get_types_from_msg(text, msgtype)`, parsed once per process (rosbags' PEG parse of each
    connection's definition was about a third of opening a small bag, on every open). The
    result is shared: read it, do not change it."""
    return get_types_from_msg(text, msgtype)


@functools.lru_cache(maxsize=512)
def parsed_idl(text: str) -> dict[str, Any]:
    """`get_types_from_idl(text)`, parsed once per process (shared: read it, do not change it)."""
    return get_types_from_idl(text)


_STORES: dict[tuple[object, ...], Typestore] = {}
_STORES_LOCK = threading.Lock()
_STORES_KEPT = 32


def typestore_of(
    types: dict[str, Any], msgtypes: Collection[str], default: Typestore | StockTypes | None
) -> Typestore:
    """A typestore holding `types`, filled from `default` with what `msgtypes` use and it lacks
    (`fill_missing`): shared by every file whose definitions are the same, so rosbags generates
    its classes and compiles its deserializers once per process, not on every open. The key is
    everything the store is made of (the definitions, the message types, the default store's
    definitions: ~1 ms to spell out; for `StockTypes`, which stock store: the same in every call
    of a process, and naming it does not make it), so a shared store equals a fresh one; it is
    complete before another thread can see it."""
    if isinstance(default, StockTypes):
        stock: str | None = f"stock types, ros1={default.ros1}"
    else:
        stock = None if default is None else repr(sorted(default.fielddefs.items()))
    key = (repr(sorted(types.items())), tuple(sorted(set(msgtypes))), stock)
    with _STORES_LOCK:
        hit = _STORES.get(key)
    if hit is not None:
        return hit
    made = get_typestore(Stores.EMPTY)
    made.register(types)
    if default is not None:
        fill_missing(made, default, msgtypes)
    with _STORES_LOCK:
        while len(_STORES) >= _STORES_KEPT:
            del _STORES[next(iter(_STORES))]
        return _STORES.setdefault(key, made)


def fill_missing(ts: Typestore, default: Typestore | StockTypes, msgtypes: Collection[str]) -> None:
    """Register, from `default`, the types in `msgtypes` (and what they use) that `ts` lacks.

    File definitions win; only what is needed is registered (registering a whole store costs
    about 0.2 s of class generation)."""
    missing: dict[str, Any] = {}
    todo = [normalize_msgtype(t) for t in msgtypes]
    while todo:
        name = todo.pop()
        if name in missing or name in ts.fielddefs or name not in default.fielddefs:
            continue
        missing[name] = default.fielddefs[name]
        for _field, (kind, sub) in missing[name][1]:
            todo += referenced(kind, sub)
    if missing:
        ts.register(missing)


def referenced(kind: int, sub: Any) -> list[str]:
    """Type names a field refers to (NAME, or ARRAY/SEQUENCE of NAME)."""
    if kind == 2:  # Nodetype.NAME
        return [sub]
    if kind in (3, 4):  # ARRAY, SEQUENCE: ((kind, sub), length)
        (ekind, esub), _n = sub
        return referenced(ekind, esub)
    return []


def layout(ts: Typestore, name: str, seen: frozenset[str] = frozenset()) -> Any:
    """A type's wire layout, with type names left out: field names and kinds, nested types
    expanded (what decides how its bytes deserialize)."""
    if name in seen or name not in ts.fielddefs:
        return ("?", name)

    def field(kind: int, sub: Any) -> Any:
        if kind == 2:  # NAME
            return layout(ts, sub, seen | {name})
        if kind in (3, 4):  # ARRAY, SEQUENCE: ((kind, sub), length)
            (ekind, esub), n = sub
            return (kind, field(ekind, esub), n)
        return (kind, sub)

    return tuple((fname, field(kind, sub)) for fname, (kind, sub) in ts.fielddefs[name][1])


def common_msgtype(ts: Typestore, types: Collection[str], counts: dict[str, int]) -> str | None:
    """For a topic whose connections carry several types: the one to decode them all with when
    every type has the same wire layout (ROS 1 bags from before tf2 mix `tf/tfMessage` and
    `tf2_msgs/TFMessage` on /tf, both `geometry_msgs/TransformStamped[] transforms`); the type
    with the most messages, a tie going to the name that sorts last (`tf2_msgs/…` over `tf/…`).
    None when the layouts differ or a type is unknown."""
    names = sorted(types)
    if any(t not in ts.fielddefs for t in names):
        return None
    first = layout(ts, names[0])
    if any(layout(ts, t) != first for t in names[1:]):
        return None
    return max(names, key=lambda t: (counts.get(t, 0), t))
