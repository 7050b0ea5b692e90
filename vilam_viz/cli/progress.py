"""Progress display shared by the commands that read whole recordings before they start work."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    from rich.console import Console

T = TypeVar("T")


def load_each_with_progress(
    paths: Sequence[Path],
    verb: str,
    load: Callable[[Path, Callable[[], None]], T],
    console: Console,
) -> list[T]:
    """Call `load(path, tick)` for each recording under a rich bar counting the frames ticked."""
    from rich.progress import BarColumn, Progress, TaskID, TextColumn, TimeElapsedColumn

    out: list[T] = []
    with Progress(
        TextColumn(f"[bold]{verb}[/] {{task.fields[name]}}"),
        BarColumn(),
        TextColumn("{task.completed} frames"),
        TimeElapsedColumn(),
        console=console,
    ) as bar:
        for path in paths:
            task = bar.add_task(verb, total=None, name=path.name)

            def tick(task: TaskID = task) -> None:
                bar.advance(task)

            out.append(load(path, tick))
    return out
