"""Turn the many exceptions rosbags, mcap and sqlite raise on bad files into one-line
RecordingErrors, and walk a file's records for damage the readers never look at."""

# The errors themselves are classified in formats/base.py; each format's walk lives in its
# module (formats/ros1.py, formats/mcap.py). This front picks the walk that fits a file.

from __future__ import annotations

from pathlib import Path

import vilam_viz.recording.formats as formats
from vilam_viz.errors import RecordingError
from vilam_viz.recording.formats import base
from vilam_viz.recording.formats.base import LIBRARY_ERRORS, SALVAGE_HINT, classify


def structure_problems(path: Path, deep: bool = False) -> list[str]:
    """Impossible record lengths, chunks the index does not list (data appended after the
    index), chunks whose uncompressed-size field is wrong, and trailing bytes, from the walk of
    the format whose file this is (.bag or .mcap; [] for others). `deep` (`inspect --verify`)
    also decompresses chunks to check their size fields."""
    for fmt in formats.REGISTRY:
        if fmt.structure_problems is not None:
            found = fmt.structure_problems(path, deep)
            if found:
                return found
    return []


def to_recording_error(path: Path | str, err: BaseException, when: str = "") -> RecordingError:
    """RecordingError naming the file, what went wrong and, for damaged files, where the file
    is broken and how to salvage it."""
    return base.to_recording_error(path, err, when, walk=structure_problems)


__all__ = ["LIBRARY_ERRORS", "SALVAGE_HINT", "classify", "structure_problems", "to_recording_error"]
