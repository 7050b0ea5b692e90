"""Read-back helpers for tests: what a `.rrd` holds per entity, through `rerun.chunk.RrdReader`."""

from __future__ import annotations

import functools
import subprocess
import sys
from pathlib import Path
from typing import Any

import pyarrow as pa
from rerun.chunk import RrdReader

RERUN = Path(sys.executable).parent / "rerun"


def verify(path: Path) -> subprocess.CompletedProcess[str]:
    """`rerun rrd verify FILE` (exit code 0 when the file is complete and valid)."""
    return subprocess.run(
        [str(RERUN), "rrd", "verify", str(path)], capture_output=True, text=True, timeout=120
    )


@functools.lru_cache(maxsize=8)
def _cached_store(path: str, _identity: tuple[int, int, int, int]) -> Any:
    return RrdReader(path).store()


def store(path: Path) -> Any:
    """The recording store of `path`, read once per file version: a test reads one file back
    per entity, and decoding the whole file each time was most of such a test's time. Keyed on
    the file's inode, size and modification time, so a rewritten file is read again."""
    st = Path(path).stat()
    return _cached_store(str(path), (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns))


def rows(path: Path, entity: str, *, static: bool = False) -> dict[str, list[Any]]:
    """Every row logged to `entity` (temporal, or static), sorted by frame: {'frame': [...],
    'ros_time': [...] (int ns), '<Archetype:field>': [...]}."""
    records: list[dict[str, Any]] = []
    for chunk in store(path).stream().filter(content=entity, is_static=static).to_chunks():
        rb = chunk.to_record_batch()
        if rb.schema.metadata[b"rerun:entity_path"].decode() != entity:
            continue
        cols = {}
        for name in rb.schema.names:
            if name.startswith("rerun.controls"):
                continue
            col = rb.column(name)
            if pa.types.is_timestamp(col.type):
                col = col.cast(pa.int64())
            cols[name] = col.to_pylist()
        records += [{k: v[i] for k, v in cols.items()} for i in range(rb.num_rows)]
    records.sort(key=lambda r: r.get("frame", 0))
    names = sorted({k for r in records for k in r})
    return {k: [r.get(k) for r in records] for k in names}


def contents(path: Path) -> dict[str, Any]:
    """Every entity's rows (temporal and static) and the file's timelines, to compare two files;
    of the latency plots and the summary (wall-clock figures) only their times."""
    out: dict[str, Any] = {"timelines": timelines(path)}
    for entity in sorted(entity_paths(path)):
        got = [rows(path, entity), rows(path, entity, static=True)]
        if "/plots/latency/" in entity or entity.endswith("/summary"):
            got = [{k: v for k, v in r.items() if k in ("frame", "ros_time")} for r in got]
        out[entity] = got
    return out


def entity_paths(path: Path) -> set[str]:
    return set(store(path).schema().entity_paths())


def timelines(path: Path) -> set[str]:
    return {c.name for c in store(path).schema().index_columns()}


def blueprint_views(path: Path) -> list[dict[str, dict[str, Any]]]:
    """The views of every blueprint embedded in `path` (in the order the reader lists them), each
    {view id: {'class': ..., 'name': ..., 'origin': ..., '<Archetype>:<field>': value, ...}},
    from the `/view/<id>` entities (ViewBlueprint) and their property entities
    (`/view/<id>/EyeControls3D`, `/PlotLegend`, `/ScalarAxis`, `/ViewContents`, ...)."""
    reader = RrdReader(str(path))
    out = []
    for entry in reader.blueprints():
        views: dict[str, dict[str, Any]] = {}
        for chunk in reader.store(store=entry).stream().to_chunks():
            rb = chunk.to_record_batch()
            parts = rb.schema.metadata[b"rerun:entity_path"].decode().strip("/").split("/")
            if len(parts) < 2 or parts[0] != "view":
                continue
            view = views.setdefault(parts[1], {})
            for name in rb.schema.names:
                if ":" not in name or name.startswith("rerun."):
                    continue
                values = rb.column(name).to_pylist()
                value = values[-1] if values else None
                if isinstance(value, list) and len(value) == 1:
                    value = value[0]
                view[name] = value
        for view in views.values():
            view["class"] = view.get("ViewBlueprint:class_identifier")
            view["name"] = view.get("ViewBlueprint:display_name")
            view["origin"] = view.get("ViewBlueprint:space_origin")
        out.append(views)
    return out
