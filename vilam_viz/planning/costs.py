"""Per-candidate cost terms: goal progress, the ViLAM social cost, and DWA's clearance and speed."""

# Every term is an (N,) array, normalised to roughly [0, 1] with lower meaning better, so that the β
# weights of J = Σ β·cost compare like with like.

from __future__ import annotations

import threading
from collections.abc import Callable, Hashable

import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.errors import PlanningError
from vilam_viz.planning.config import SocialCostConfig

# Same depth threshold as CameraModel.project: points nearer the camera plane have no pixel.
MIN_DEPTH_M = 1e-2


def end_goal_costs(
    x_end: np.ndarray,
    y_end: np.ndarray,
    yaw_end: np.ndarray,
    goal: np.ndarray,
    reach_m: float,
    heading_weight: float,
) -> dict[str, np.ndarray]:
    """Progress to `goal` (robot frame) from the (N,) end poses: distance, heading and their mix.

    goal_distance = (d_end − d_now + reach) / (2·reach), so 0 is the most progress any sample could
    make in the horizon and 1 the most regress (reach = fastest speed × horizon, fixed by config so
    the scale does not drift with the window). goal_heading = |bearing to goal − yaw| / π at the
    end pose (0 once the end pose is on the goal). goal = (1 − h)·distance + h·heading.
    """
    gx, gy = float(goal[0]), float(goal[1])
    d_now = float(np.hypot(gx, gy))
    dx, dy = gx - x_end, gy - y_end
    d_end = np.hypot(dx, dy)
    dist = (d_end - d_now + reach_m) / (2.0 * reach_m)
    np.maximum(dist, 0.0, out=dist)  # clip to [0, 1], in place
    np.minimum(dist, 1.0, out=dist)
    err = np.arctan2(dy, dx)
    err -= yaw_end
    err += np.pi
    err %= 2.0 * np.pi
    err -= np.pi
    np.abs(err, out=err)
    err /= np.pi
    heading = err if d_end.min() > 1e-9 else np.where(d_end > 1e-9, err, 0.0)  # 0 on the goal
    goal_cost = (1.0 - heading_weight) * dist + heading_weight * heading
    return {"goal": goal_cost, "goal_distance": dist, "goal_heading": heading}


def velocity_cost(samples: np.ndarray, v_max: float) -> np.ndarray:
    """Classical DWA speed term as a cost: 1 − v/v_max (reversing costs more than standing)."""
    out: np.ndarray = 1.0 - samples[:, 0] / v_max
    return out


def clearance_cost(clearance_m: np.ndarray, cap_m: float) -> np.ndarray:
    """Classical DWA clearance term as a cost: 1 − min(clearance, cap)/cap."""
    out: np.ndarray = 1.0 - np.minimum(clearance_m, cap_m) / cap_m
    return out


def project_rollouts(
    x: np.ndarray, y: np.ndarray, camera: CameraModel
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Ground points (robot frame, any equal shapes) to image pixels via `camera`'s homography.

    Returns u, v and the in_front and in_image masks; in_image equals `camera.project_ground`'s
    validity. The homography's third row is the optical depth, which tells points behind the
    camera apart; those get u = v = 0 here (mask them, or see `PlanResult.pixels` for NaN).
    """
    H = camera.ground_homography
    z = H[2, 0] * x + H[2, 1] * y + H[2, 2]
    in_front = z > MIN_DEPTH_M
    inv_z = np.divide(1.0, z, out=np.zeros_like(z), where=in_front)
    u = (H[0, 0] * x + H[0, 1] * y + H[0, 2]) * inv_z
    v = (H[1, 0] * x + H[1, 1] * y + H[1, 2]) * inv_z
    in_image = in_front & (u >= 0) & (u <= camera.width - 1) & (v >= 0) & (v <= camera.height - 1)
    return u, v, in_front, in_image


def sample_bilinear(image: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Bilinear values of an (h, w) map at pixel coordinates u (column), v (row), pixel centres at
    integers, clamped to the border (edge replication, as an upsampled map would show)."""
    return sample_bilinear_many((image,), u, v)[0]


def sample_bilinear_many(
    images: tuple[np.ndarray, ...], u: np.ndarray, v: np.ndarray
) -> list[np.ndarray]:
    """`sample_bilinear` of several maps of one shape at the same coordinates (the index and
    weight arithmetic done once)."""
    if min(images[0].shape) < 2:  # one row or column: replicate it so every cell has a neighbour
        pad = ((0, images[0].shape[0] < 2), (0, images[0].shape[1] < 2))
        images = tuple(np.pad(im, pad, mode="edge") for im in images)
    weights = bilinear_weights(images[0].shape, u, v)
    return [sample_with(im, weights) for im in images]


# (4, ...) flat indices of the four neighbours (top-left, top-right, bottom-left, bottom-right)
# and the fractional offsets along u and v
BilinearWeights = tuple[np.ndarray, np.ndarray, np.ndarray]


def bilinear_weights(shape: tuple[int, ...], u: np.ndarray, v: np.ndarray) -> BilinearWeights:
    """Flat neighbour indices and weights of `sample_bilinear` on an (h, w) map (h, w >= 2) at
    pixel coordinates u, v, to sample several maps (or one map many times) at the same places."""
    h, w = shape
    u = np.minimum(np.maximum(u, 0.0), w - 1.0)  # np.clip, without its call overhead
    v = np.minimum(np.maximum(v, 0.0), h - 1.0)
    j0 = np.minimum(u.astype(np.int64), w - 2)  # floor, as u >= 0; keep a right neighbour
    i0 = np.minimum(v.astype(np.int64), h - 2)
    au, av = u - j0, v - i0
    k4 = np.empty((4, *np.shape(j0)), dtype=np.int64)  # one gather reads all four neighbours
    np.multiply(i0, w, out=k4[0])
    k4[0] += j0
    np.add(k4[0], 1, out=k4[1])
    np.add(k4[0], w, out=k4[2])
    np.add(k4[2], 1, out=k4[3])
    return k4, au, av


class SharedWeights:
    """`bilinear_weights` (and what else `make` returns) for read-only coordinate arrays, kept
    while the same array objects come again. A candidate grid holds one (`dwa._Candidates`): a
    replay frame's social planners share the grid (`RolloutCache`) and read their maps and
    ground memories along its rollouts, so the index and weight arithmetic is done once for all
    of them instead of once per planner."""

    # Keyed by the arrays' identity; each entry holds the arrays themselves, so an id cannot be
    # reused while it is kept, and read-only arrays cannot change: a hit is the same values.
    # Writeable arrays are never kept. Safe under threads (one lock around the small table).

    def __init__(self, size: int = 4) -> None:
        self.size = size  # a grid's entries: its arcs' ground points, its pixels per map shape
        self._kept: dict[Hashable, tuple[np.ndarray, np.ndarray, tuple[np.ndarray, ...]]] = {}
        self._lock = threading.Lock()

    def get(
        self,
        u: np.ndarray,
        v: np.ndarray,
        key: Hashable,
        make: Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, ...]],
    ) -> tuple[np.ndarray, ...]:
        """`make(u, v)`, from the table when these very arrays were given with `key` before."""
        if u.flags.writeable or v.flags.writeable:
            return make(u, v)
        k = (id(u), id(v), key)
        with self._lock:
            hit = self._kept.get(k)
        if hit is not None and hit[0] is u and hit[1] is v:
            return hit[2]
        out = make(u, v)
        for a in out:
            a.setflags(write=False)
        with self._lock:
            if len(self._kept) >= self.size:
                self._kept.pop(next(iter(self._kept)))
            self._kept[k] = (u, v, out)
        return out


def sample_with(image: np.ndarray, weights: BilinearWeights) -> np.ndarray:
    """`sample_bilinear` of `image` with precomputed `bilinear_weights`."""
    # the top and bottom lerps as one (2, ...) operation: the same arithmetic, element for
    # element, in fewer numpy calls (each a GIL hand-over beside the replay's other threads)
    k4, au, av = weights
    g = image.ravel()[k4]  # (4, ...): v00, v01, v10, v11
    tb = g[::2] + au * (g[1::2] - g[::2])  # lerp: equal neighbours give their value exactly
    out: np.ndarray = tb[0] + av * (tb[1] - tb[0])
    return out


def social_cost(
    attention: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    in_front: np.ndarray,
    in_image: np.ndarray,
    image_size: tuple[int, int],
    cfg: SocialCostConfig,
    *,
    times: np.ndarray | None = None,
    speeds: np.ndarray | None = None,
    reach_m: float | None = None,
) -> np.ndarray:
    """soc(v, ω): the attention map along each projected (N, T) rollout, reduced per `cfg.reduce`.

    u, v are finite pixels of an image of (width, height) = `image_size` (any value where the
    point is behind the camera); the map may be at the model's
    native resolution and is addressed with the same pixel-centre scaling as
    `CameraModel.scaled`. Points outside the image or behind the camera follow `cfg`. Over the
    looked-up poses k (times t_k, horizon H = t_T): `max` = max A_k (the paper's soc);
    `discounted_max` = max A_k·(1 − (1 − d)·t_k/H), d = `discount_at_horizon`; `mean` = mean A_k;
    `path_integral` = Σ A_k·|v|·Δt / reach (Δt the pose spacing, reach = `reach_m`, the fastest
    speed × H); `first_crossing` = 1 − t_k/H at the first k with A_k >= `threshold`, else 0.
    The variants after `max` need `times`, and `path_integral` also `speeds` (N,) and `reach_m`.
    """
    values, use = lookup_social(attention, u, v, in_front, in_image, image_size, cfg)
    return reduce_social(values, use, cfg, times=times, speeds=speeds, reach_m=reach_m)


def lookup_social(
    attention: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    in_front: np.ndarray,
    in_image: np.ndarray,
    image_size: tuple[int, int],
    cfg: SocialCostConfig,
    *,
    shared: SharedWeights | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """(N, T) map values at the projected points and which of them count, per `cfg`'s
    outside-image and behind-camera policies (see `social_cost`). `shared`: where the bilinear
    weights of read-only u, v are kept for other maps of the same shape (the same values)."""
    if attention.ndim != 2 or attention.size == 0:
        raise PlanningError(
            f"attention map must be a non-empty 2-D array, got shape {attention.shape}"
        )
    if not np.issubdtype(attention.dtype, np.floating):  # uint8/bool maps: no wrap-around in lerp
        attention = attention.astype(np.float32)
    h, w = attention.shape
    width, height = image_size
    sx, sy = w / width, h / height

    def on_map(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return u * sx + (0.5 * sx - 0.5), v * sy + (0.5 * sy - 0.5)  # image px -> map px

    if shared is not None and h >= 2 and w >= 2:  # weights shared by maps of one shape

        def make(u: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, ...]:
            return bilinear_weights((h, w), *on_map(u, v))

        weights = shared.get(u, v, (h, w, width, height), make)
        values = sample_with(attention, weights)  # type: ignore[arg-type]
    else:
        values = sample_bilinear(attention, *on_map(u, v))
    use = in_front & in_image
    outside = in_front & ~in_image
    if cfg.outside_image == "clamp":
        use = in_front
    elif cfg.outside_image == "fill":
        values = np.where(outside, cfg.fill_value, values)
        use = in_front
    if cfg.behind_camera == "fill":
        values = np.where(in_front, values, cfg.fill_value)
        use = use | ~in_front
    return values, use


def reduce_social(
    values: np.ndarray,
    use: np.ndarray,
    cfg: SocialCostConfig,
    *,
    times: np.ndarray | None = None,
    speeds: np.ndarray | None = None,
    reach_m: float | None = None,
) -> np.ndarray:
    """(N,) soc from the (N, T) map values along each path and which of them count (`use`),
    per `cfg.reduce` (definitions in `social_cost`)."""
    if cfg.reduce == "max":  # the paper's soc
        masked = np.where(use, values, -np.inf)
        soc = masked.max(axis=1)
        if np.isnan(soc).any() or np.isposinf(soc).any():
            raise PlanningError("attention map holds NaN or infinite values along the rollouts")
        out: np.ndarray = np.where(soc > -np.inf, soc, cfg.unseen_soc)
        return out
    if not np.all(np.isfinite(np.where(use, values, 0.0))):
        raise PlanningError("attention map holds NaN or infinite values along the rollouts")
    if times is None:
        raise PlanningError(f"social.reduce={cfg.reduce!r} needs the rollout times")
    seen = use.any(axis=1)
    frac = np.asarray(times, dtype=np.float64) / float(times[-1])  # t_k / H, (T,)
    if cfg.reduce == "discounted_max":
        weight = 1.0 - (1.0 - cfg.discount_at_horizon) * frac
        soc = np.where(use, values * weight, -np.inf).max(axis=1)
    elif cfg.reduce == "mean":
        count = use.sum(axis=1)
        soc = np.where(use, values, 0.0).sum(axis=1) / np.maximum(count, 1)
    elif cfg.reduce == "path_integral":
        if speeds is None or reach_m is None or reach_m <= 0:
            raise PlanningError("social.reduce='path_integral' needs the speeds and the reach")
        dt = float(times[-1]) / len(times)
        exposure = np.where(use, values, 0.0).sum(axis=1) * np.abs(speeds) * dt / reach_m
        soc = np.minimum(exposure, 1.0)
    else:  # first_crossing
        hot = use & (values >= cfg.threshold)
        first = hot.argmax(axis=1)
        soc = np.where(hot.any(axis=1), 1.0 - frac[first], 0.0)
    out = np.where(seen, soc, cfg.unseen_soc)
    return out
