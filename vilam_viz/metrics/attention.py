"""Agreement between attention maps: cosine similarity, SSIM and the signed difference map."""

# Maps are float h×w in [0, 1]; two maps of different resolutions are compared after bilinear
# resizing to the larger one (or to an explicit `shape`).

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from vilam_viz.geometry import Size
from vilam_viz.geometry import resize_map as resize_geometry_map

__all__ = [
    "AttentionAgreement",
    "agreement",
    "attention_cosine",
    "common_shape",
    "difference_map",
    "gaussian_filter",
    "missed_attention",
    "pair_key",
    "pairwise_agreement",
    "resize_map",
    "ssim",
]


def resize_map(a: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Bilinear resize of a 2-D map to `shape` (h, w) as float64 (no-op when already that size)."""
    a = np.asarray(a, dtype=np.float64)
    if a.ndim != 2:
        raise ValueError(f"attention maps must be 2-D (h, w); got shape {a.shape}")
    size = Size(width=int(shape[1]), height=int(shape[0]))
    return resize_geometry_map(a, size, method="linear", dtype=np.float64)


def common_shape(a: np.ndarray, b: np.ndarray) -> tuple[int, int]:
    """The larger of the two map shapes (by pixel count), where both are compared."""
    sa, sb = np.shape(a), np.shape(b)
    return (int(sa[0]), int(sa[1])) if sa[0] * sa[1] >= sb[0] * sb[1] else (int(sb[0]), int(sb[1]))


def _pair(
    a: np.ndarray, b: np.ndarray, shape: tuple[int, int] | None
) -> tuple[np.ndarray, np.ndarray]:
    shape = shape or common_shape(a, b)
    return resize_map(a, shape), resize_map(b, shape)


def attention_cosine(a: np.ndarray, b: np.ndarray, shape: tuple[int, int] | None = None) -> float:
    """Cosine similarity of the flattened maps (1 identical direction, 0 orthogonal).

    This is the similarity the paper's distillation loss uses (L_s = 1 - cos). Two all-zero maps
    count as identical (1.0); one all-zero map against a non-zero one as 0.0.
    """
    x, y = _pair(a, b, shape)
    x, y = x.ravel(), y.ravel()
    nx, ny = float(np.linalg.norm(x)), float(np.linalg.norm(y))
    if nx == 0.0 or ny == 0.0:
        return 1.0 if nx == ny else 0.0
    return float(np.dot(x, y) / (nx * ny))


def _gaussian_kernel(sigma: float, truncate: float) -> np.ndarray:
    radius = int(truncate * sigma + 0.5)
    x = np.arange(-radius, radius + 1, dtype=np.float64)
    k = np.exp(-0.5 * (x / sigma) ** 2)
    return k / k.sum()


@functools.lru_cache(maxsize=64)
def _blur_matrix(n: int, sigma: float, truncate: float) -> np.ndarray:
    """(n, n) matrix of the 1-D blur with symmetric borders: `B @ v` blurs v (read-only)."""
    k = _gaussian_kernel(sigma, truncate)
    r = len(k) // 2
    src = np.pad(np.arange(n), r, mode="symmetric")  # padded position -> source index
    b = np.zeros((n, n), dtype=np.float64)
    for i in range(n):
        np.add.at(b[i], src[i : i + len(k)], k)
    b.flags.writeable = False
    return b


def gaussian_filter(a: np.ndarray, sigma: float = 1.5, truncate: float = 3.5) -> np.ndarray:
    """Separable Gaussian blur with symmetric (edge-repeating) reflection at the borders.

    Same definition as `scipy.ndimage.gaussian_filter(mode="reflect")`; written in numpy because
    scipy is not a declared dependency and cv2's border handling is undefined for maps smaller
    than the kernel (attention maps can be a few pixels wide). With the defaults the kernel has
    11 taps, the window of Wang et al. (2004). The blur is linear, so it is two small matrix
    products with the reflected kernel folded in (`_blur_matrix`, cached per size); a stack of
    maps (..., h, w) is blurred map by map.
    """
    out = np.asarray(a, dtype=np.float64)
    h, w = out.shape[-2:]
    return _blur_matrix(h, sigma, truncate) @ out @ _blur_matrix(w, sigma, truncate).T


def ssim(
    a: np.ndarray,
    b: np.ndarray,
    *,
    data_range: float = 1.0,
    sigma: float = 1.5,
    k1: float = 0.01,
    k2: float = 0.03,
    shape: tuple[int, int] | None = None,
) -> float:
    """Mean structural similarity (Wang, Bovik, Sheikh & Simoncelli 2004) of two maps.

    Gaussian-weighted local statistics (σ = 1.5, 11×11 window), C1 = (k1·L)², C2 = (k2·L)²,
    L = `data_range`; covariances use the population normalisation of the paper. The SSIM map is
    averaged over every pixel (borders reflected rather than cropped, so maps smaller than the
    window still get a value).
    """
    x, y = _pair(a, b, shape)
    c1 = (k1 * data_range) ** 2
    c2 = (k2 * data_range) ** 2
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    mx, my, xx, yy, xy = gaussian_filter(np.stack([x, y, x * x, y * y, x * y]), sigma)
    sxx = xx - mx * mx
    syy = yy - my * my
    sxy = xy - mx * my
    num = (2 * mx * my + c1) * (2 * sxy + c2)
    den = (mx * mx + my * my + c1) * (sxx + syy + c2)
    return float(np.mean(num / den))


def difference_map(
    a: np.ndarray, b: np.ndarray, shape: tuple[int, int] | None = None
) -> np.ndarray:
    """Signed difference a - b (float32 in [-1, 1] for maps in [0, 1]) at the common shape."""
    x, y = _pair(a, b, shape)
    return (x - y).astype(np.float32)


def missed_attention(
    student: np.ndarray, target: np.ndarray, shape: tuple[int, int] | None = None
) -> float:
    """Share of the target's attention mass the student does not cover: Σ max(t - s, 0) / Σ t.

    0 when the student attends at least as strongly everywhere the target does, 1 when it sees
    none of it; 0 for an all-zero target. Used to bookmark frames where the student missed what
    the VLM target saw.
    """
    s, t = _pair(student, target, shape)
    total = float(np.sum(t))
    if total <= 0.0:
        return 0.0
    return float(np.sum(np.clip(t - s, 0.0, None)) / total)


@dataclass(frozen=True)
class AttentionAgreement:
    cosine: float
    ssim: float
    missed: float  # missed_attention(a -> b): how much of b's attention a lacks

    def to_dict(self) -> dict[str, float]:
        """The measures by name."""
        return asdict(self)


def agreement(
    a: np.ndarray, b: np.ndarray, shape: tuple[int, int] | None = None
) -> AttentionAgreement:
    """Cosine, SSIM and missed mass of map `a` (e.g. the student) against `b` (e.g. the target)."""
    shape = shape or common_shape(a, b)
    x, y = resize_map(a, shape), resize_map(b, shape)
    return AttentionAgreement(attention_cosine(x, y), ssim(x, y), missed_attention(x, y))


def pair_key(a: str, b: str) -> str:
    """The name of the pair of maps `a`, `b` in columns and entity paths: '<a>_vs_<b>'."""
    return f"{a}_vs_{b}"


def pairwise_agreement(
    maps: Mapping[str, np.ndarray | None],
    pairs: Sequence[tuple[str, str]] = (("vilam", "vlm"), ("vilam", "teacher"), ("teacher", "vlm")),
) -> dict[str, float | None]:
    """Agreement of each (a, b) pair of named maps, keyed '<a>_vs_<b>/<measure>' (cosine, ssim,
    missed) to match the recordings' /plots/agreement/<pair>/<measure>; None where a map is
    missing at this frame."""
    out: dict[str, float | None] = {}
    for a, b in pairs:
        ma, mb = maps.get(a), maps.get(b)
        ag = agreement(ma, mb) if ma is not None and mb is not None else None
        for measure in ("cosine", "ssim", "missed"):
            out[f"{pair_key(a, b)}/{measure}"] = None if ag is None else getattr(ag, measure)
    return out
