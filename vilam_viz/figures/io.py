"""Atomic writing of figures and tables: a temporary name in the same folder, then a rename."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from vilam_viz.config import atomic_target, atomic_write_bytes, atomic_write_text

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["atomic_write_bytes", "atomic_write_text", "save_figure"]


def save_figure(
    fig: Figure, out_base: Path, formats: Sequence[str] = ("png", "pdf"), dpi: int = 150
) -> list[Path]:
    """Write `out_base.<fmt>` for each format, atomically; returns the paths written.

    PDF metadata carries no creation date, so the same figure gives the same bytes.
    """
    out_base = Path(out_base)
    out_base.parent.mkdir(parents=True, exist_ok=True)
    written = []
    for fmt in formats:
        path = out_base.with_name(f"{out_base.name}.{fmt}")
        metadata = {"CreationDate": None} if fmt == "pdf" else None
        with atomic_target(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=dpi, bbox_inches="tight", metadata=metadata)
        written.append(path)
    return written
