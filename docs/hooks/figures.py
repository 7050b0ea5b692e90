"""Copy the figures `make docs-figures` made into docs/ as the manual's JPEGs (not an MkDocs hook).

Usage: python docs/hooks/figures.py FIGURE_DIR DOCS_DIR. The attention grid is always there
(`vilam-viz export` writes it); the viewer screenshot only where a Vulkan driver was present,
otherwise the committed `replay_demo.jpg` is kept and this says so.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2

FIGURES = {
    "attention_grid.png": "demo_attention_grid.jpg",
    "viewer_frame_55.png": "replay_demo.jpg",
}
OPTIONAL = {"viewer_frame_55.png"}


def main(figures: Path, docs: Path) -> int:
    """Convert each figure to a JPEG in `docs`; 2 when a required one is missing."""
    for src, dst in FIGURES.items():
        image = cv2.imread(str(figures / src)) if (figures / src).exists() else None
        if image is None:
            if src in OPTIONAL:
                print(
                    f"docs-figures: {figures / src} not made (no Vulkan driver?); kept docs/{dst}"
                )
                continue
            print(f"docs-figures: error: {figures / src}: missing or unreadable", file=sys.stderr)
            return 2
        cv2.imwrite(str(docs / dst), image, [cv2.IMWRITE_JPEG_QUALITY, 80])
        print(f"docs-figures: {figures / src} -> {docs / dst} ({image.shape[1]}x{image.shape[0]})")
    return 0


if __name__ == "__main__":
    sys.exit(main(Path(sys.argv[1]), Path(sys.argv[2])))
