"""The camera renderer: a real pinhole projection of the world into 640×480 RGB, vectorised with
numpy/OpenCV."""

# Ground: the top-down texture is mapped into the image by the ground-plane homography
# (`cv2.warpPerspective`, one call per band of rows, each band sampling the mip level that matches
# its distance so far ground does not alias), then hazed towards the horizon and darkened by cast
# and moving shadows. Objects: every part's faces are transformed, back-face culled, clipped at the
# near plane and drawn far-to-near as shaded convex polygons (`cv2.fillConvexPoly`); heads are
# discs. Last, the light: brightness, gamma, colour cast and low-light noise. Uses the shared
# `CameraModel`; there is no second camera model here.

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from vilam_viz.camera import CameraModel
from vilam_viz.geometry import clip_polygon
from vilam_viz.sim.figures import Head, PersonPose, figure_limbs
from vilam_viz.sim.ground import GroundTexture, ground_texture
from vilam_viz.sim.shapes import Part
from vilam_viz.sim.world import World
from vilam_viz.types import Pose2D

NEAR = 0.05  # near clipping plane, m
KMAX = 12  # vertices per face after padding
_SHIFT = 3  # fixed-point bits for sub-pixel polygon edges
_SCALE = float(1 << _SHIFT)
_CIRCLE6 = np.stack(
    [np.cos(np.arange(6) * math.pi / 3), np.sin(np.arange(6) * math.pi / 3)], axis=-1
)


@dataclass(frozen=True)
class SceneState:
    """A snapshot of everything that moves, taken when a frame is captured (rendered later, lazily)."""

    t: float
    pose: Pose2D
    people: tuple[PersonPose, ...]
    frame_index: int = 0


@dataclass(frozen=True)
class Faces:
    """Polygons ready to draw: vertices padded to KMAX, shaded colours, painter's keys."""

    verts: np.ndarray  # (F, KMAX, 3) world
    normal: np.ndarray  # (F, 3) outward unit normals
    double: np.ndarray  # (F,) double-sided (panels)
    colour: np.ndarray  # (F, 3) float32 shaded RGB
    centroid: np.ndarray  # (F, 3) centroid of the part the face belongs to

    @staticmethod
    def empty() -> Faces:
        """No faces."""
        return Faces(
            np.zeros((0, KMAX, 3)),
            np.zeros((0, 3)),
            np.zeros(0, bool),
            np.zeros((0, 3), np.float32),
            np.zeros((0, 3)),
        )

    @staticmethod
    def concat(items: list[Faces]) -> Faces:
        """The faces of all `items` in one set."""
        items = [f for f in items if len(f.verts)]
        if not items:
            return Faces.empty()
        return Faces(
            *(
                np.concatenate([getattr(f, k) for f in items])
                for k in ("verts", "normal", "double", "colour", "centroid")
            )
        )


def _pad(poly: np.ndarray) -> np.ndarray:
    """(N, k, 3) -> (N, KMAX, 3) by repeating the last vertex (degenerate edges draw nothing)."""
    _n, k, _ = poly.shape
    if k == KMAX:
        return poly
    return np.concatenate([poly, np.repeat(poly[:, -1:, :], KMAX - k, axis=1)], axis=1)


def _newell(poly: np.ndarray) -> np.ndarray:
    nxt = np.roll(poly, -1, axis=1)
    n = np.cross(poly, nxt).sum(axis=1)
    return n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)


def compile_faces(parts: list[Part], sun: np.ndarray, ambient: float) -> Faces:
    """Turn parts into shaded faces, grouping parts with the same ring size so the work is vectorised."""
    out: list[Faces] = []
    groups: dict[tuple[int, bool], list[Part]] = {}
    for p in parts:
        groups.setdefault((p.rings.shape[1], p.panel), []).append(p)
    for (k, is_panel), ps in groups.items():
        rings = np.stack([p.rings for p in ps])  # (N, 2, k, 3)
        cols = np.array([p.colour for p in ps], dtype=np.float32)  # (N, 3)
        keep_side = np.array(
            [p.sides if p.sides is not None else (True,) * k for p in ps], dtype=bool
        )
        caps = np.array([p.caps for p in ps], dtype=bool)  # (N, 2)
        out.append(_compile_group(rings, cols, is_panel, keep_side, caps, sun, ambient))
    return Faces.concat(out)


def _compile_group(
    rings: np.ndarray,
    cols: np.ndarray,
    is_panel: bool,
    keep_side: np.ndarray,
    caps: np.ndarray,
    sun: np.ndarray,
    ambient: float,
) -> Faces:
    """The faces of parts of one ring size (N, 2, k, 3) and kind: `compile_faces`' work per group."""
    n_parts, _, k, _ = rings.shape
    cen = rings.reshape(n_parts, -1, 3).mean(axis=1)  # (N, 3)
    if is_panel:
        quads = np.stack([rings[:, 0, 0], rings[:, 0, 1], rings[:, 1, 1], rings[:, 1, 0]], axis=1)
        polys, owner, dbl = quads, np.arange(n_parts), np.ones(n_parts, bool)
    else:
        i = np.arange(k)
        j = (i + 1) % k
        sides = np.stack(
            [rings[:, 0, i], rings[:, 0, j], rings[:, 1, j], rings[:, 1, i]], axis=2
        )  # (N, k, 4, 3)
        side_polys = _pad(sides.reshape(-1, 4, 3))
        cap_polys = _pad(rings.reshape(-1, k, 3)) if k <= KMAX else None
        assert cap_polys is not None, "rings larger than KMAX"
        polys = np.concatenate([side_polys, cap_polys])
        owner = np.concatenate([np.repeat(np.arange(n_parts), k), np.repeat(np.arange(n_parts), 2)])
        keep = np.concatenate([keep_side.ravel(), caps.ravel()])
        polys, owner = polys[keep], owner[keep]
        dbl = np.zeros(len(polys), bool)
    polys = _pad(polys)
    n = _newell(polys)
    fc = polys.mean(axis=1)
    flip = np.einsum("fk,fk->f", n, fc - cen[owner]) < 0
    n = np.where(flip[:, None], -n, n)
    lam = n @ sun
    lam = np.where(dbl, np.abs(lam), np.maximum(lam, 0.0))
    shade = ambient + (1 - ambient) * lam - 0.06 * (np.abs(n[:, 2]) < 0.5)
    colour = cols[owner] * shade[:, None].astype(np.float32)
    return Faces(polys, n, dbl, colour.astype(np.float32), cen[owner])


def _shadow_points(verts: np.ndarray, sun: np.ndarray) -> np.ndarray:
    """Where 3D points (..., 3) lit by a sun direction cast their shadow on the ground, float32."""
    off = sun[:2] / max(sun[2], 0.05)
    return (verts[..., :2] - verts[..., 2:3] * off).astype(np.float32)


def _hull(points: np.ndarray) -> np.ndarray:
    """The convex hull of float32 (P, 2) points as a float64 polygon."""
    return cv2.convexHull(points).reshape(-1, 2).astype(np.float64)


def _shadow_polygon(verts: np.ndarray, sun: np.ndarray) -> np.ndarray:
    """Ground shadow (convex hull) of a set of 3D points lit by a sun direction."""
    return _hull(_shadow_points(verts, sun))


def _periodic_noise(rng: np.random.Generator, size: int, cell: float) -> np.ndarray:
    """Tileable smooth noise in [0, 1] (low-passed white noise in Fourier space)."""
    white = rng.standard_normal((size, size))
    f = np.fft.fftfreq(size)
    r2 = f[:, None] ** 2 + f[None, :] ** 2
    spec = np.fft.fft2(white) * np.exp(-r2 * (cell**2) * 2.0)
    out = np.real(np.fft.ifft2(spec))
    out = (out - out.min()) / max(np.ptp(out), 1e-9)
    return out


def render_size_noise(camera: CameraModel, rendered: CameraModel) -> float:
    """The factor on per-pixel sensor noise for rendering `camera`'s view at `rendered`'s smaller
    size: area-averaging n independent pixels into one divides their noise by sqrt(n)."""
    ratio = (rendered.width * rendered.height) / (camera.width * camera.height)
    return float(np.sqrt(ratio)) if ratio < 1.0 else 1.0


def _clip_near(faces: np.ndarray, k: np.ndarray, w: int) -> list[np.ndarray]:
    """The fixed-point pixels of the part at z >= NEAR of each camera-frame face (N, KMAX, 3):
    `geometry.clip_polygon` (Sutherland-Hodgman against one plane) for all faces at once, with the
    same operations per vertex, so the same vertices bit for bit; then projected through `k`."""
    if not len(faces):
        return []
    z = faces[..., 2]
    nxt, zn = np.roll(faces, -1, axis=1), np.roll(z, -1, axis=1)
    ins = z >= NEAR
    cross = ins != (zn >= NEAR)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (NEAR - z) / (zn - z)
        inter = faces + t[..., None] * (nxt - faces)
        # per edge: its first vertex when in front, then the crossing point when it crosses
        cand = np.stack([faces, inter], axis=2).reshape(len(faces), -1, 3)
        valid = np.stack([ins, cross], axis=2).reshape(len(faces), -1)
        fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
        uv = np.stack(
            [fx * cand[..., 0] / cand[..., 2] + cx, fy * cand[..., 1] / cand[..., 2] + cy], axis=-1
        )
    uv = np.where(valid[..., None], uv, 0.0)
    pts = np.round(np.clip(uv, -4 * w, 5 * w) * _SCALE).astype(np.int32)
    return [p[v] for p, v in zip(pts, valid, strict=True)]


def world_ground(world: World) -> GroundTexture:
    """The ground texture a `Renderer` of `world` draws: its bands over the scenario's bounds with
    margins (20 m behind, 45 m ahead, 30 m to each side), at the render config's texel size."""
    cfg = world.config
    bx0, bx1, by0, by1 = cfg.bounds
    extent = (bx0 - 20.0, bx1 + 45.0, by0 - 30.0, by1 + 30.0)
    return ground_texture(world.bands, cfg.ground_default, extent, cfg.render.texture_m_per_px)


class Renderer:
    """Renders `SceneState`s of one world through one camera; set-up work is done once here."""

    def __init__(
        self,
        world: World,
        camera: CameraModel | None = None,
        texture: GroundTexture | None = None,
        *,
        size: tuple[int, int] | None = None,
    ) -> None:
        cfg = world.config
        self.world = world
        full = camera or CameraModel.from_config(cfg.camera)
        # `size` (w, h): render the same view at another resolution (the camera's intrinsics
        # scaled, `CameraModel.scaled`), as the camera image resized would show it; the sensor
        # noise is scaled by the pixel-area ratio's square root, as area-averaging a resize
        # would shrink it (`render_size_noise`)
        self.cam = full if size is None else full.scaled(*size)
        self.noise_scale = render_size_noise(full, self.cam)
        self.rcfg = cfg.render
        light = world.lighting
        self.light = light
        w, h = self.cam.width, self.cam.height
        self.size = (w, h)
        self.texture = texture or world_ground(world)
        self._setup_rows()
        self._setup_sky()
        self.static = compile_faces(
            [p for o in world.obstacles for p in o.parts], light.sun, light.ambient
        )
        # each static face's bounding sphere (its vertices' box centre, radius with a little
        # slack), for `_out_of_view`
        lo, hi = self.static.verts.min(axis=1), self.static.verts.max(axis=1)
        centre = 0.5 * (lo + hi)
        radius = np.linalg.norm(self.static.verts - centre[:, None, :], axis=2).max(axis=1)
        self._static_spheres = (centre, radius * (1 + 1e-9) + 1e-9)
        self._setup_shadows()
        self.noise_rng_seed = (world.seed, 7)
        self._noise: tuple[np.ndarray, np.ndarray] | None = None
        if light.noise_std > 0:
            rng = np.random.default_rng([world.seed, 99])
            std = light.noise_std * self.noise_scale
            n = rng.normal(0.0, std, (h + 32, w + 32, 1)) + rng.normal(
                0.0, 0.4 * std, (h + 32, w + 32, 3)
            )
            n = np.clip(np.round(n), -127, 127)
            self._noise = (np.maximum(n, 0).astype(np.uint8), np.maximum(-n, 0).astype(np.uint8))

    # -- set-up -----------------------------------------------------------------------------

    def _setup_rows(self) -> None:
        """Per image row: ground distance, mip level and haze (the camera never rolls)."""
        _w, h = self.size
        cx = self.cam.K[0, 2]
        rows = np.arange(h, dtype=np.float64)
        xy, below = self.cam.pixels_to_ground(np.stack([np.full(h, cx), rows], axis=-1))
        dist = np.where(below, np.hypot(xy[:, 0] - self.cam.t[0], xy[:, 1] - self.cam.t[1]), np.inf)
        far = dist > 400.0
        self.ground_row = int(np.argmin(far)) if (~far).any() else h
        self.row_dist = dist
        res = self.texture.res
        fx = self.cam.K[0, 0]
        d = np.where(np.isfinite(dist), dist, 1e3)
        step = np.abs(np.gradient(d))
        footprint = np.sqrt(step * d / fx)
        level = np.clip(
            np.floor(np.log2(np.maximum(footprint / (1.4 * res), 1e-9))) + 1,
            0,
            len(self.texture.levels) - 1,
        )
        level = level.astype(np.int64)
        self.bands: list[tuple[int, int, int]] = []
        r = self.ground_row
        while r < h:
            e = r
            while e < h and level[e] == level[r]:
                e += 1
            self.bands.append((r, e, int(level[r])))
            r = e
        # per band, what `render` multiplies the ground homography by: the row shift before it
        # and the texel -> world map of its mip level after it (the same matrices every frame)
        self._band_maps = [
            (
                np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -r0], [0.0, 0.0, 1.0]]),
                np.linalg.inv(self.texture.tex_from_world(lvl)),
            )
            for r0, _r1, lvl in self.bands
        ]
        rc = self.rcfg
        fog = (
            np.clip((d - rc.fog_start_m) / max(rc.fog_end_m - rc.fog_start_m, 1e-6), 0.0, 1.0)
            ** 0.7
        )
        self.row_fog = fog.astype(np.float32)
        fog_rows = np.flatnonzero((fog > 0.003) & (rows >= self.ground_row))
        self.fog_rows = (int(fog_rows.min()), int(fog_rows.max()) + 1) if len(fog_rows) else (h, h)
        self.haze = np.array(self.world.config.lighting.sky_horizon, dtype=np.float32)

    def _setup_sky(self) -> None:
        w, _h = self.size
        lc = self.world.config.lighting
        top, hor = np.array(lc.sky_top, np.float32), np.array(lc.sky_horizon, np.float32)
        horizon = self.cam.K[1, 2] - self.cam.K[1, 1] * math.tan(self._pitch())
        rows = np.arange(max(self.ground_row, 1), dtype=np.float32)
        t = np.clip(1.0 - (horizon - rows) / max(horizon + 240.0, 1.0), 0.0, 1.0) ** 1.6
        sky = top[None, :] * (1 - t[:, None]) + hor[None, :] * t[:, None]
        sky = np.repeat(sky[:, None, :], w, axis=1)
        rng = np.random.default_rng([self.world.seed, 3])
        clouds = cv2.resize(
            rng.random((6, 18)).astype(np.float32), (w, len(rows)), interpolation=cv2.INTER_CUBIC
        )
        clouds = np.clip((clouds - 0.55) * 2.5, 0, 1) * (1 - t)[:, None] * 0.6
        sky = sky * (1 - clouds[..., None]) + 245.0 * clouds[..., None]
        self.sky = np.clip(sky, 0, 255).astype(np.uint8)

    def _pitch(self) -> float:
        # optical axis z in the robot frame is R[:, 2]; its downward tilt is the pitch
        zc = self.cam.R[:, 2]
        return float(math.atan2(-zc[2], math.hypot(zc[0], zc[1])))

    def _setup_shadows(self) -> None:
        light = self.light
        polys = []
        for o in self.world.obstacles:
            for p in o.parts:
                if p.panel:
                    continue
                polys.append(_shadow_polygon(p.rings.reshape(-1, 3), light.sun))
        self.static_shadows = polys
        self._static_shadow_pts = np.concatenate(polys) if polys else np.zeros((0, 2))
        self._static_shadow_counts = np.array([len(p) for p in polys], dtype=np.int64)
        self.shadow_value = round(255 * (1.0 - 0.75 * (1.0 - light.ambient)))
        sc = self.world.config.lighting.shadows
        self.moving: tuple[np.ndarray, float] | None = None
        if sc.enabled:
            rng = np.random.default_rng([self.world.seed, 5])
            res = 0.1
            size = 512
            n = _periodic_noise(rng, size, sc.scale_m / res)
            thr = np.quantile(n, 1.0 - sc.coverage)
            soft = np.clip((n - thr) / 0.06 + 0.5, 0.0, 1.0)
            tex = (255.0 * (1.0 - sc.strength * soft)).astype(np.uint8)
            self.moving = (tex, res)

    # -- per frame --------------------------------------------------------------------------

    def camera_pose(self, pose: Pose2D) -> tuple[np.ndarray, np.ndarray]:
        """(M, c): camera axes in the world (columns) and camera centre; world->camera is (p - c) @ M."""
        cy, sy = math.cos(pose.yaw), math.sin(pose.yaw)
        rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
        m = rz @ self.cam.R
        c = np.array([pose.x, pose.y, 0.0]) + rz @ self.cam.t
        return m, c

    def ground_homography(self, pose: Pose2D) -> np.ndarray:
        """3×3 H taking homogeneous world ground points (x, y, 1) to pixels for a robot at `pose`."""
        m, c = self.camera_pose(pose)
        g = np.array([[1.0, 0.0, -c[0]], [0.0, 1.0, -c[1]], [0.0, 0.0, -c[2]]])
        return self.cam.K @ m.T @ g

    def render(self, scene: SceneState) -> np.ndarray:
        """The RGB uint8 (H, W, 3) image the camera sees in `scene`."""
        w, h = self.size
        img = np.empty((h, w, 3), dtype=np.uint8)
        img[: self.ground_row] = self.sky[: self.ground_row]
        hw = self.ground_homography(scene.pose)
        for (r0, r1, lvl), (band, world_from_tex) in zip(self.bands, self._band_maps, strict=True):
            hb = band @ hw @ world_from_tex
            cv2.warpPerspective(
                self.texture.levels[lvl],
                hb,
                (w, r1 - r0),
                dst=img[r0:r1],
                flags=cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
        self._shade_ground(img, scene, hw)
        f0, f1 = self.fog_rows
        if f1 > f0:
            f = self.row_fog[f0:f1, None, None]
            img[f0:f1] = (img[f0:f1].astype(np.float32) * (1 - f) + self.haze * f).astype(np.uint8)
        self._draw_objects(img, scene)
        return self._post(img, scene)

    def _moving_shadow_homography(self, scene: SceneState) -> np.ndarray:
        assert self.moving is not None
        _, res = self.moving
        vx, vy = self.world.config.lighting.shadows.velocity
        return np.array(
            [
                [1 / res, 0.0, -vx * scene.t / res],
                [0.0, 1 / res, -vy * scene.t / res],
                [0.0, 0.0, 1.0],
            ]
        )

    def _shade_ground(self, img: np.ndarray, scene: SceneState, hw: np.ndarray) -> None:
        """Darken the ground under cast shadows (static parts, people) and drifting cloud shadows."""
        w, h = self.size
        r0 = self.ground_row
        mask = np.full((h - r0, w), 255, dtype=np.uint8)
        m, c = self.camera_pose(scene.pose)
        fwd = m[:2, 2] / max(float(np.linalg.norm(m[:2, 2])), 1e-9)
        off = float(fwd @ c[:2]) + 0.3
        sun = self.light.sun
        polys = [self._static_shadow_pts, *_people_shadows(scene, sun)]
        counts = [self._static_shadow_counts, *(np.array([len(hull)]) for hull in polys[1:])]
        pts = np.concatenate(polys)
        cnt = np.concatenate(counts).astype(np.int64)
        if not len(cnt):
            return
        starts = np.concatenate([[0], np.cumsum(cnt)[:-1]])
        shift = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -r0], [0.0, 0.0, 1.0]]) @ hw
        dpt = pts @ fwd
        dmin, dmax = np.minimum.reduceat(dpt, starts), np.maximum.reduceat(dpt, starts)
        maxd = self.rcfg.max_distance_m
        keep = np.flatnonzero((dmax >= off) & (dmin - off <= maxd))
        q = np.column_stack([pts, np.ones(len(pts))]) @ shift.T
        front = q[:, 2] > 1e-9
        uv = q[:, :2] / np.where(front, q[:, 2], 1.0)[:, None]
        ipts = np.round(np.clip(uv, -8 * w, 8 * w) * _SCALE).astype(np.int32)
        # Polygons wholly in front whose vertices all lie 2 px or more beyond the mask's left,
        # right, top or bottom edge draw nothing in it (an anti-aliased edge reaches one pixel
        # out; `np.clip` keeps such a vertex beyond that edge): they are not drawn.
        x, y = ipts[:, 0], ipts[:, 1]
        lo = -2 * int(_SCALE)
        beyond = (
            (np.maximum.reduceat(x, starts) < lo)
            | (np.minimum.reduceat(x, starts) > (w + 2) * int(_SCALE))
            | (np.maximum.reduceat(y, starts) < lo)
            | (np.minimum.reduceat(y, starts) > (h - r0 + 2) * int(_SCALE))
        )
        beyond |= self._beside_view(pts, starts, m, c)
        starts_l, cnt_l, dmin_l = starts.tolist(), cnt.tolist(), dmin.tolist()
        beyond_l = beyond.tolist()
        for k in keep.tolist():
            a, n = starts_l[k], cnt_l[k]
            if beyond_l[k]:
                continue
            if dmin_l[k] >= off:
                poly_i = ipts[a : a + n]
            else:
                ring = pts[a : a + n]  # its part where fwd·p >= off
                clipped = clip_polygon(ring, ring @ fwd - off, 0.0)
                if len(clipped) < 3:
                    continue
                qc = np.column_stack([clipped, np.ones(len(clipped))]) @ shift.T
                poly_i = np.round(np.clip(qc[:, :2] / qc[:, 2:3], -8 * w, 8 * w) * _SCALE).astype(
                    np.int32
                )
            cv2.fillConvexPoly(mask, poly_i, self.shadow_value, cv2.LINE_AA, _SHIFT)
        self._apply_shadows(img, scene, mask, shift)

    def _apply_shadows(
        self, img: np.ndarray, scene: SceneState, mask: np.ndarray, shift: np.ndarray
    ) -> None:
        """Multiply the ground rows of `img` by the shadow `mask` (255 = lit), the drifting
        cloud shadows' texture folded in where the light has them."""
        w, h = self.size
        r0 = self.ground_row
        ground = img[r0:]
        if self.moving is not None:
            tex, _ = self.moving
            hs = shift @ np.linalg.inv(self._moving_shadow_homography(scene))
            cloud = cv2.warpPerspective(
                tex,
                np.linalg.inv(hs),
                (w, h - r0),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_WRAP,
            )
            mask = np.minimum(mask, cloud)
        else:
            # only the box of the shadowed pixels: a pixel times 255 / 255 is itself
            bx, by, bw, bh = cv2.boundingRect(cv2.bitwise_not(mask))
            if not bw:
                return
            mask = mask[by : by + bh, bx : bx + bw]
            ground = ground[by : by + bh, bx : bx + bw]
        ground[...] = cv2.multiply(ground, cv2.merge([mask, mask, mask]), scale=1.0 / 255.0)

    def _beside_view(
        self, pts: np.ndarray, starts: np.ndarray, m: np.ndarray, c: np.ndarray
    ) -> np.ndarray:
        """Per ground polygon (its vertices `pts` from `starts`): whether all of it lies 3 px or
        more left of, right of or below the image wherever it is in front of the camera."""
        # For a ground point in front of the camera (z_c > 0), u < -3 holds iff
        # fx·x_c + (cx + 3)·z_c < 0, a linear function of the point: true at every vertex, it is
        # true on all of the polygon and on any part of it clipped to where it is in front. So
        # a shadow polygon crossing the near line need not be clipped to know it draws nothing
        # (3 px: the AA reach, 2 px, and room for rounding). Only when the camera looks level or
        # down: then every point 0.3 m ahead along `fwd` is in front (z_c > 0).
        if m[2, 2] > 0 or not len(pts):
            return np.zeros(len(starts), bool)
        k = self.cam.K
        fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
        w, h = self.size
        normals = np.stack(
            [
                fx * m[:, 0] + (cx + 3.0) * m[:, 2],  # < 0: left of u = -3
                -(fx * m[:, 0] + (cx - w - 3.0) * m[:, 2]),  # < 0: right of u = w + 3
                -(fy * m[:, 1] + (cy - h - 3.0) * m[:, 2]),  # < 0: below v = h + 3
            ],
            axis=1,
        )
        level = (pts - c[:2]) @ normals[:2] - c[2] * normals[2]
        return np.asarray((np.maximum.reduceat(level, starts, axis=0) < 0).any(axis=1))

    def _cloud_factor(self, pts: np.ndarray, scene: SceneState) -> np.ndarray:
        """Light factor in [0, 1] of the drifting shadows at world points (N, 2)."""
        if self.moving is None or not len(pts):
            return np.ones(len(pts), np.float32)
        tex, _ = self.moving
        hm = self._moving_shadow_homography(scene)
        q = np.column_stack([pts, np.ones(len(pts))]) @ hm.T
        i = np.floor(q[:, 0]).astype(np.int64) % tex.shape[1]
        j = np.floor(q[:, 1]).astype(np.int64) % tex.shape[0]
        return tex[j, i].astype(np.float32) / 255.0

    def _people_faces(self, scene: SceneState) -> tuple[Faces, list[Head]]:
        """The people's faces and heads: `compile_faces` of their `figure_parts`, built at once
        (`figure_limbs`, `_compile_group`: every limb is a 4-ring box with all its faces)."""
        rings, colours, heads = figure_limbs(scene.people)
        if not len(rings):
            return Faces.empty(), heads
        n = len(rings)
        cols = np.array(colours, dtype=np.float32)
        every = np.ones((n, 4), bool), np.ones((n, 2), bool)
        faces = _compile_group(rings, cols, False, *every, self.light.sun, self.light.ambient)
        return faces, heads

    def _draw_objects(self, img: np.ndarray, scene: SceneState) -> None:
        m, c = self.camera_pose(scene.pose)
        dyn, heads = self._people_faces(scene)
        # Faces beyond max_distance_m and back faces are dropped before the per-vertex work (the
        # test below dropped them after it); the others keep their order and every per-face
        # value is computed by the same operations, so the image is the same.
        maxd = self.rcfg.max_distance_m
        parts = []
        for f in (self.static, dyn):
            d = np.linalg.norm(f.centroid - c, axis=1)
            facing = np.einsum("fk,fk->f", f.normal, c - f.verts[:, 0, :]) > 0
            near = (f.double | facing) & (d < maxd)
            if f is self.static:
                near &= ~self._out_of_view(m, c)
            sel = np.flatnonzero(near)
            parts.append((f.verts[sel], f.colour[sel], f.centroid[sel], d[sel]))
        if not len(parts[0][0]) + len(parts[1][0]) and not heads:
            return
        verts, colour, centroid, dist = (
            np.concatenate([parts[0][i], parts[1][i]]) for i in range(4)
        )
        k = self.cam.K
        fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
        w, h = self.size
        pc = (verts - c) @ m  # (F, KMAX, 3) camera frame
        z = pc[..., 2]
        keep = z.max(axis=1) > NEAR
        inside = z.min(axis=1) > NEAR
        zs = np.where(z > NEAR, z, 1.0)
        u = fx * pc[..., 0] / zs + cx
        v = fy * pc[..., 1] / zs + cy
        out = inside & ((u.max(1) < 0) | (u.min(1) > w) | (v.max(1) < 0) | (v.min(1) > h))
        keep &= ~out
        idx = np.flatnonzero(keep)
        fog = (
            np.clip(
                (dist[idx] - self.rcfg.fog_start_m)
                / max(self.rcfg.fog_end_m - self.rcfg.fog_start_m, 1e-6),
                0,
                1,
            )
            ** 0.7
        )
        light = self._cloud_factor(centroid[idx, :2], scene)
        col = colour[idx] * light[:, None]
        col = col * (1 - fog[:, None]) + self.haze * fog[:, None]
        col = np.clip(col, 0, 255)
        hd = np.array([np.linalg.norm(hh.centre - c) for hh in heads]) if heads else np.zeros(0)
        keys = np.concatenate([dist[idx], hd])
        order = np.argsort(-keys, kind="stable")
        lt = cv2.LINE_AA if self.rcfg.antialias else cv2.LINE_8
        nf = len(idx)
        cols = col.tolist()
        # the fixed-point polygon of each drawn face: all of it, or for faces partly behind the
        # near plane their part in front (None when less than a triangle is left)
        polys: list[np.ndarray | None] = list(
            np.round(np.stack([u[idx], v[idx]], axis=-1) * _SCALE).astype(np.int32)
        )
        cross = np.flatnonzero(~inside[idx])
        for j, pts in zip(cross.tolist(), _clip_near(pc[idx[cross]], k, w), strict=True):
            polys[j] = pts if len(pts) >= 3 else None
        for o in order.tolist():
            if o >= nf:
                self._draw_head(img, heads[o - nf], m, c, float(hd[o - nf]), scene)
                continue
            poly = polys[o]
            if poly is not None:
                cv2.fillConvexPoly(img, poly, cols[o], lt, _SHIFT)

    def _out_of_view(self, m: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Per static face: whether its bounding sphere is wholly in front of the near plane and
        wholly beyond one side of the image, so the per-vertex test would drop it too."""
        # u < 0 at a point in front iff fx·x + cx·z < 0, linear in the point: below zero over
        # the whole sphere when fx·x0 + cx·z0 + r·|(fx, cx)| is. The planes are put 0.01 px
        # outside the image, far beyond the rounding of either test, so a face is dropped here
        # only when every vertex's computed u (v) is beyond the edge: `_draw_objects` dropped
        # exactly those after projecting all twelve vertices.
        centre, r = self._static_spheres
        k = self.cam.K
        fx, fy, cx, cy = k[0, 0], k[1, 1], k[0, 2], k[1, 2]
        w, h = self.size
        x, y, z = ((centre - c) @ m).T
        e = 0.01
        return (z - r > NEAR + 1e-6) & (
            (fx * x + (cx + e) * z + r * math.hypot(fx, cx + e) < 0)
            | (fx * x + (cx - w - e) * z - r * math.hypot(fx, cx - w - e) > 0)
            | (fy * y + (cy + e) * z + r * math.hypot(fy, cy + e) < 0)
            | (fy * y + (cy - h - e) * z - r * math.hypot(fy, cy - h - e) > 0)
        )

    def _draw_head(
        self,
        img: np.ndarray,
        head: Head,
        m: np.ndarray,
        c: np.ndarray,
        dist: float,
        scene: SceneState,
    ) -> None:
        pc = (head.centre - c) @ m
        if pc[2] < NEAR + head.radius:
            return
        k = self.cam.K
        u = k[0, 0] * pc[0] / pc[2] + k[0, 2]
        v = k[1, 1] * pc[1] / pc[2] + k[1, 2]
        r = k[0, 0] * head.radius / pc[2]
        if u < -r or u > self.size[0] + r or v < -r or v > self.size[1] + r:
            return
        fog = (
            min(
                1.0,
                max(
                    0.0,
                    (dist - self.rcfg.fog_start_m)
                    / max(self.rcfg.fog_end_m - self.rcfg.fog_start_m, 1e-6),
                ),
            )
            ** 0.7
        )
        lightf = float(self._cloud_factor(head.centre[None, :2], scene)[0])

        def colour(rgb: tuple[int, int, int], f: float) -> tuple[float, float, float]:
            base = np.array(rgb, np.float32) * f * lightf
            mixed = base * (1 - fog) + self.haze * fog
            return (float(mixed[0]), float(mixed[1]), float(mixed[2]))

        lt = cv2.LINE_AA if self.rcfg.antialias else cv2.LINE_8
        # facing: the head's forward axis in the camera frame (x right, z away)
        fwd = np.array([math.cos(head.heading), math.sin(head.heading), 0.0]) @ m
        s = _SCALE
        rr = max(1, round(r * s))
        cv2.circle(
            img,
            (round(u * s), round((v - 0.12 * r) * s)),
            rr,
            colour(head.hair, 0.9),
            -1,
            lt,
            _SHIFT,
        )
        if fwd[2] < 0.35:  # not facing away: the face, shifted towards where the person looks
            fu = u + 0.3 * r * fwd[0]
            cv2.circle(
                img,
                (round(fu * s), round((v + 0.1 * r) * s)),
                max(1, round(0.86 * r * s)),
                colour(head.skin, 1.0),
                -1,
                lt,
                _SHIFT,
            )

    def _post(self, img: np.ndarray, scene: SceneState) -> np.ndarray:
        """Global light: brightness (with its slow swing), gamma, colour cast, then sensor noise."""
        lt = self.light
        b = lt.brightness_at(scene.t)
        x = np.arange(256, dtype=np.float32) / 255.0
        if (
            abs(b - 1) > 1e-6
            or abs(lt.gamma - 1) > 1e-6
            or any(abs(cc - 1) > 1e-6 for cc in lt.cast)
        ):
            lut = np.stack([np.clip(x * b * cc, 0, 1) ** lt.gamma for cc in lt.cast], axis=-1)
            lut8 = np.round(lut * 255).astype(np.uint8).reshape(256, 1, 3)
            img = cv2.LUT(img, lut8)
        if self._noise is not None:
            rng = np.random.default_rng([self.world.seed, 11, scene.frame_index])
            ox, oy = (int(v) for v in rng.integers(0, 32, 2))
            pos, neg = self._noise
            h, w = img.shape[:2]
            img = cv2.subtract(
                cv2.add(img, pos[oy : oy + h, ox : ox + w]), neg[oy : oy + h, ox : ox + w]
            )
        return img


def _people_shadows(scene: SceneState, sun: np.ndarray) -> list[np.ndarray]:
    """Each person's shadow polygon on the ground: `_shadow_polygon` of a 0.2 m hexagonal prism
    up to 0.85 of their height, its projection done for all people at once (the same float ops)."""
    if not scene.people:
        return []
    people = np.array([(p.x, p.y, 0.85 * p.height) for p in scene.people])
    verts = np.zeros((len(people), 12, 3))
    verts[:, :6, 0] = people[:, 0:1] + 0.2 * _CIRCLE6[:, 0]
    verts[:, :6, 1] = people[:, 1:2] + 0.2 * _CIRCLE6[:, 1]
    verts[:, 6:, :2] = verts[:, :6, :2]
    verts[:, 6:, 2] = people[:, 2:3]
    return [_hull(one) for one in _shadow_points(verts, sun)]
