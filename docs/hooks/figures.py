"""Copy the figures `make docs-figures` made into docs/ as the manual's JPEGs (not an MkDocs hook).

Usage: python docs/hooks/figures.py SRC.png=DST.jpg [SRC.png?=DST.jpg ...]. A pair written `?=`
is optional (the viewer screenshot needs a Vulkan driver, the Spot grid the real recordings): when
its source was not made, the committed DST is kept and this says so. JPEG quality 80, which is
what the committed pictures were written with.
"""

from __future__ import annotations

import sys
from pathlib import Path

import cv2


def copy_figure(src: Path, dst: Path, optional: bool) -> bool:
    """Write `src` as the JPEG `dst`; False when a required `src` is missing."""
    image = cv2.imread(str(src)) if src.exists() else None
    if image is None:
        if optional:
            print(f"docs-figures: {src} not made; kept {dst}")
            return True
        print(f"docs-figures: error: {src}: missing or unreadable", file=sys.stderr)
        return False
    cv2.imwrite(str(dst), image, [cv2.IMWRITE_JPEG_QUALITY, 80])
    print(f"docs-figures: {src} -> {dst} ({image.shape[1]}x{image.shape[0]})")
    return True


def main(pairs: list[str]) -> int:
    """Copy every pair; exit code 2 when a required figure is missing."""
    ok = True
    for pair in pairs:
        optional = "?=" in pair
        src, dst = pair.split("?=" if optional else "=", 1)
        ok = copy_figure(Path(src), Path(dst), optional) and ok
    return 0 if ok else 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
