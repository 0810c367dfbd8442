"""Procedural scenes: vertical prisms (cylinders and line segments) on a flat textured ground.

A scene is plain numpy arrays so that the renderer can intersect every camera ray with every
obstacle at once.  Boxes are stored as four one-sided segments (outward normals, CCW order),
walls as two-sided segments.  Surface appearance is a two-colour mix driven by a small
parametric pattern (see ``tex``), evaluated by the renderer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .config import WorldConfig

# Pattern parameter layout (one row per surface), consumed by render._pattern:
# period of the sine patterns, checker weight, stripes-along-u weight, stripes-along-v
# weight, noise cell 1, its weight, noise cell 2, its weight, contrast sharpness.
TEX_FIELDS = ("period", "checker", "stripe_u", "stripe_v", "cell1", "noise1", "cell2", "noise2", "sharp")


def tex(
    period=1.0, checker=0.0, stripe_u=0.0, stripe_v=0.0, cell1=0.5, noise1=0.0, cell2=0.2, noise2=0.0, sharp=3.0
) -> np.ndarray:
    """Pattern parameters as a float64 vector in TEX_FIELDS order."""
    return np.array([period, checker, stripe_u, stripe_v, cell1, noise1, cell2, noise2, sharp])


@dataclass
class Scene:
    """One world.  Units are metres, colours are linear RGB in [0, 1]."""

    style: str
    circ_c: np.ndarray  # [Nc, 2] centres
    circ_r: np.ndarray  # [Nc] radii
    circ_h: np.ndarray  # [Nc] heights
    circ_col: np.ndarray  # [Nc, 2, 3] the two pattern colours
    circ_tex: np.ndarray  # [Nc, 9] pattern parameters
    seg_a: np.ndarray  # [Ns, 2] endpoints
    seg_b: np.ndarray  # [Ns, 2]
    seg_h: np.ndarray  # [Ns]
    seg_cull: np.ndarray  # [Ns] bool: box face (outward normal right of a->b); box faces come
    #                       first, four consecutive CCW faces per box, then two-sided walls
    seg_col: np.ndarray  # [Ns, 2, 3]
    seg_tex: np.ndarray  # [Ns, 9]
    ground_col: np.ndarray  # [2, 3]
    ground_tex: np.ndarray  # [9]
    sky_col: np.ndarray  # [3, 3] horizon, zenith, cloud colour (outdoor)
    sky_tex: np.ndarray  # [9] cloud pattern on a virtual plane
    ceiling_m: float = np.inf  # ceiling height; finite means indoor (ceiling replaces sky)
    ceil_col: np.ndarray = field(default_factory=lambda: np.full((2, 3), 0.5))
    ceil_tex: np.ndarray = field(default_factory=tex)
    fog_m: float = 30.0
    fog_col: np.ndarray = field(default_factory=lambda: np.full(3, 0.7))
    light: np.ndarray = field(default_factory=lambda: np.array([0.6, 0.8, 0.55, 0.45]))  # sun xy, ambient, diffuse
    route: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))  # [P, 2] guide path, may be empty
    seed: int = 0

    @property
    def n_obstacles(self) -> int:
        return len(self.circ_r) + len(self.seg_h)


def box_segments(center, half, angle) -> tuple[np.ndarray, np.ndarray]:
    """Four CCW faces (a, b) of a rotated box; the outward normal lies right of a->b."""
    c, s = np.cos(angle), np.sin(angle)
    local = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * np.asarray(half, float)
    corners = np.asarray(center, float) + local @ np.array([[c, s], [-s, c]])
    return corners, np.roll(corners, -1, axis=0)


def build_scene(circles=(), segments=(), boxes=(), style="outdoor", fog_m=30.0, ceiling_m=np.inf, seed=0) -> Scene:
    """A hand-made scene with plain materials.

    circles: (x, y, r, h); segments (two-sided walls): (x0, y0, x1, y1, h);
    boxes: (x, y, half_x, half_y, angle, h).
    """
    b = _Builder()
    for x, y, r, h in circles:
        b.circle((x, y), r, h, np.array([[0.8, 0.3, 0.2], [0.4, 0.15, 0.1]]), tex(0.5, stripe_v=1.0))
    for x0, y0, x1, y1, h in segments:
        b.wall((x0, y0), (x1, y1), h, np.array([[0.7, 0.7, 0.6], [0.3, 0.3, 0.3]]), tex(0.5, checker=1.0))
    for x, y, hx, hy, ang, h in boxes:
        b.box((x, y), (hx, hy), ang, h, np.array([[0.3, 0.5, 0.8], [0.1, 0.2, 0.4]]), tex(0.4, noise1=1.0))
    return b.finish(
        style=style,
        ground_col=np.array([[0.45, 0.6, 0.3], [0.25, 0.35, 0.15]]),
        ground_tex=tex(1.0, cell1=0.6, noise1=1.0),
        fog_m=fog_m,
        ceiling_m=ceiling_m,
        seed=seed,
    )


class _Builder:
    """Accumulates obstacles, then packs them into a Scene."""

    def __init__(self):
        self.c, self.s, self.boxes = [], [], []  # box faces are kept apart: they go first

    def circle(self, center, r, h, col, tx):
        self.c.append((np.asarray(center, float), r, h, col, tx))

    def wall(self, a, b, h, col, tx, cull=False):
        self.s.append((np.asarray(a, float), np.asarray(b, float), h, cull, col, tx))

    def box(self, center, half, angle, h, col, tx):
        a, b = box_segments(center, half, angle)
        for i in range(4):
            self.boxes.append((a[i], b[i], h, True, col, tx))

    def finish(self, **kw) -> Scene:
        def stack(items, i, shape):
            return np.array([it[i] for it in items], float).reshape(shape)

        c, s = self.c, self.boxes + self.s
        kw.setdefault("sky_col", np.array([[0.75, 0.8, 0.85], [0.3, 0.45, 0.8], [0.95, 0.95, 0.95]]))
        kw.setdefault("sky_tex", tex(1.0, cell1=40.0, noise1=1.0, cell2=12.0, noise2=0.5, sharp=2.0))
        kw.setdefault("fog_col", kw["sky_col"][0].copy())
        return Scene(
            circ_c=stack(c, 0, (-1, 2)),
            circ_r=stack(c, 1, (-1,)),
            circ_h=stack(c, 2, (-1,)),
            circ_col=stack(c, 3, (-1, 2, 3)),
            circ_tex=stack(c, 4, (-1, 9)),
            seg_a=stack(s, 0, (-1, 2)),
            seg_b=stack(s, 1, (-1, 2)),
            seg_h=stack(s, 2, (-1,)),
            seg_cull=np.array([it[3] for it in s], bool).reshape(-1),
            seg_col=stack(s, 4, (-1, 2, 3)),
            seg_tex=stack(s, 5, (-1, 9)),
            **kw,
        )


# ----------------------------------------------------------------------------- generation


def _colour(rng, hue=None, sat=(0.3, 0.8), val=(0.35, 0.9)) -> np.ndarray:
    """Random RGB from HSV ranges."""
    h = rng.uniform(0, 1) if hue is None else (hue + rng.normal(0, 0.03)) % 1.0
    s, v = rng.uniform(*sat), rng.uniform(*val)
    k = (np.array([5.0, 3.0, 1.0]) + h * 6) % 6
    return v - v * s * np.clip(np.minimum(k, 4 - k), 0, 1)


def _pair(rng, base, contrast=(0.35, 0.6)) -> np.ndarray:
    """Two pattern colours: a base and a clearly darker (or tinted) partner."""
    other = base * rng.uniform(*contrast) if rng.uniform() < 0.75 else _colour(rng)
    return np.stack([base, other])


def _dist_to_polyline(p: np.ndarray, route: np.ndarray) -> np.ndarray:
    """Distance from points [P,2] to the nearest route vertex (route sampled every 0.1 m; using
    every third vertex errs by at most 0.15 m, well inside the corridor margins)."""
    if len(route) == 0:
        return np.full(len(p), np.inf)
    r = route[::3]
    d2 = (p * p).sum(1)[:, None] + (r * r).sum(1)[None] - 2.0 * p @ r.T
    return np.sqrt(np.maximum(d2.min(1), 0.0))


def _place(rng, n, lo, hi, route, clear, tries=16) -> np.ndarray:
    """Up to n points uniform in the box [lo, hi] whose route distance exceeds clear (per point)."""
    clear = np.broadcast_to(np.asarray(clear, float), (n,))
    cand = rng.uniform(lo, hi, size=(n, tries, 2))
    ok = _dist_to_polyline(cand.reshape(-1, 2), route).reshape(n, tries) > clear[:, None]
    first = np.argmax(ok, 1)
    return cand[np.arange(n), first][ok.any(1)]


def _place_near(rng, n, lo, hi, route, clear, band, frac=0.5) -> np.ndarray:
    """Like _place, but a fraction of the points lies within `band` metres beyond the clearance,
    so that the near field (where parallax is strong) is populated, not only the horizon."""
    clear = np.broadcast_to(np.asarray(clear, float), (n,))
    m = int(round(n * frac))
    far = _place(rng, n - m, lo, hi, route, clear[m:])
    if m == 0 or len(route) == 0:
        return far
    base = route[rng.integers(0, len(route), (m, 20))]
    ang = rng.uniform(0, 2 * np.pi, (m, 20))
    rad = clear[:m, None] + rng.uniform(0, band, (m, 20))
    cand = base + rad[..., None] * np.stack([np.cos(ang), np.sin(ang)], -1)
    ok = _dist_to_polyline(cand.reshape(-1, 2), route).reshape(m, 20) > clear[:m, None]
    near = cand[np.arange(m), np.argmax(ok, 1)][ok.any(1)]
    return np.concatenate([near, far])


def _route_posts(rng, b: _Builder, route, cfg: WorldConfig, height=None):
    """Thin posts beside the route: near landmarks whose parallax shows how far the robot moved."""
    seg = np.linalg.norm(np.diff(route, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = rng.uniform(0.2, 1.0) * cfg.post_spacing_m
    while s < arc[-1]:
        i = min(np.searchsorted(arc, s), len(route) - 2)
        t = route[i + 1] - route[i]
        n = np.array([-t[1], t[0]]) / (np.linalg.norm(t) + 1e-12)
        side = rng.choice([-1.0, 1.0])
        p = route[i] + side * rng.uniform(*cfg.post_lateral_m) * n
        r = rng.uniform(0.04, 0.12)
        if _dist_to_polyline(p[None], route)[0] > cfg.post_lateral_m[0] - 0.05:
            h = cfg.camera.height_m * rng.uniform(2.0, 5.0) if height is None else height
            col = _pair(rng, _colour(rng, sat=(0.5, 1.0), val=(0.6, 1.0)), (0.1, 0.35))
            b.circle(p, r, h, col, tex(rng.uniform(0.15, 0.5), stripe_v=1.0, noise1=0.2, cell1=0.1, sharp=4.0))
        s += cfg.post_spacing_m * rng.uniform(0.4, 1.6)


def make_scene(seed: int, config: WorldConfig = WorldConfig()) -> Scene:
    """Generate the world for one trajectory: a guide route with a clear corridor and obstacles."""
    from .robot import make_route  # local import: robot imports scene helpers

    rng = np.random.default_rng([int(seed), 0x5CE7E])
    route = make_route(rng, config)
    if config.scene_family == "open":
        return _open_scene(rng, route, config, seed)
    return _hall_scene(rng, route, config, seed)


def _open_scene(rng, route, cfg: WorldConfig, seed) -> Scene:
    b = _Builder()
    lo, hi = route.min(0) - cfg.area_margin_m, route.max(0) + cfg.area_margin_m
    # Trees: tall cylinders with bark (vertical stripes + noise); a few painted ones.
    r = rng.uniform(0.12, 0.4, cfg.n_trees)
    for p, ri in zip(_place_near(rng, cfg.n_trees, lo, hi, route, cfg.corridor_m + r, 6.0, frac=0.35), r):
        base = _colour(rng, hue=0.08, sat=(0.3, 0.6), val=(0.25, 0.55)) if rng.uniform() < 0.8 else _colour(rng)
        b.circle(
            p,
            ri,
            rng.uniform(*cfg.tree_height_m),
            _pair(rng, base),
            tex(rng.uniform(0.1, 0.3), stripe_u=1.0, cell1=0.25, noise1=0.7, sharp=2.5),
        )
    # Rocks: rotated boxes, some lower than the camera (the view passes over them).
    half = rng.uniform(0.2, 1.2, (cfg.n_rocks, 2))
    for p, hf in zip(
        _place_near(rng, cfg.n_rocks, lo, hi, route, cfg.corridor_m + np.linalg.norm(half, axis=1), 6.0), half
    ):
        base = _colour(rng, sat=(0.0, 0.35), val=(0.35, 0.8))
        b.box(
            p,
            hf,
            rng.uniform(0, np.pi),
            rng.uniform(0.3, 1.8),
            _pair(rng, base),
            tex(rng.uniform(0.3, 0.8), checker=rng.uniform(0, 0.5), cell1=rng.uniform(0.1, 0.3), noise1=1.0),
        )
    # Far posts and a few fences/walls for varied, high-contrast landmarks.
    for p in _place(rng, cfg.n_far_posts, lo, hi, route, cfg.corridor_m + 0.2):
        b.circle(
            p,
            rng.uniform(0.05, 0.15),
            rng.uniform(1.0, 3.5),
            _pair(rng, _colour(rng, sat=(0.5, 1), val=(0.6, 1)), (0.1, 0.3)),
            tex(rng.uniform(0.2, 0.6), stripe_v=1.0, sharp=4.0),
        )
    for p in _place(rng, cfg.n_walls, lo, hi, route, cfg.corridor_m + 4.0):
        ang = rng.uniform(0, np.pi)
        d = rng.uniform(1.5, 4.0) * np.array([np.cos(ang), np.sin(ang)])
        b.wall(
            p - d,
            p + d,
            rng.uniform(0.8, 2.5),
            _pair(rng, _colour(rng)),
            tex(rng.uniform(0.3, 1.0), checker=rng.uniform(0, 1), stripe_u=rng.uniform(0, 1), noise1=0.3),
        )
    _route_posts(rng, b, route, cfg)

    grass = _colour(rng, hue=rng.choice(list(cfg.ground_hues)), sat=cfg.ground_sat, val=cfg.ground_val)
    ground_col = np.stack([grass, grass * rng.uniform(0.25, 0.5)])
    ground_tex = tex(1.0, cell1=rng.uniform(0.4, 0.9), noise1=1.0, cell2=rng.uniform(0.15, 0.3), noise2=0.7, sharp=5.0)
    horizon = _colour(rng, hue=cfg.horizon_hue, sat=(0.05, 0.3), val=(0.75, 0.95))
    zenith = _colour(rng, hue=0.6, sat=(0.4, 0.8), val=(0.5, 0.9))
    sky_col = np.stack([horizon, zenith, np.full(3, rng.uniform(0.85, 1.0))])
    sun = rng.uniform(0, 2 * np.pi)
    return b.finish(
        style=cfg.style,
        ground_col=ground_col,
        ground_tex=ground_tex,
        sky_col=sky_col,
        sky_tex=tex(1.0, cell1=rng.uniform(20, 60), noise1=1.0, cell2=8.0, noise2=0.5, sharp=rng.uniform(1.0, 3.0)),
        fog_m=cfg.fog_m,
        fog_col=horizon.copy(),
        light=np.array([np.cos(sun), np.sin(sun), rng.uniform(0.45, 0.6), 0.45]),
        route=route,
        seed=int(seed),
    )


def _hall_scene(rng, route, cfg: WorldConfig, seed) -> Scene:
    """A rotated rectangular hall enclosing the route, with partitions, furniture and pillars."""
    b = _Builder()
    ang = rng.uniform(0, np.pi)
    rot = np.array([[np.cos(ang), -np.sin(ang)], [np.sin(ang), np.cos(ang)]])
    local = route @ rot  # route in hall coordinates
    lo = local.min(0) - rng.uniform(1.5, 3.5, 2)
    hi = local.max(0) + rng.uniform(1.5, 3.5, 2)
    ceiling = rng.uniform(*cfg.ceiling_m)
    to_world = lambda p: np.asarray(p) @ rot.T  # noqa: E731

    corners = to_world(np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]))
    wall_base = _colour(rng, sat=(0.05, 0.5), val=(0.55, 0.9))
    for i in range(4):
        # Wainscot band + vertical panels: strong horizontal and vertical structure.
        col = _pair(rng, wall_base * rng.uniform(0.8, 1.1), (0.3, 0.55))
        b.wall(
            corners[i],
            corners[(i + 1) % 4],
            ceiling,
            col,
            tex(
                rng.uniform(0.6, 1.5),
                stripe_u=rng.uniform(0.3, 1.0),
                stripe_v=rng.uniform(0.3, 1.0),
                cell1=0.3,
                noise1=0.2,
                sharp=3.0,
            ),
        )
    # Partitions: axis-aligned wall pieces off the route (doorways and alcoves).
    for _ in range(cfg.n_partitions):
        for _try in range(30):
            c = rng.uniform(lo, hi)
            L = rng.uniform(1.0, 4.0)
            d = np.array([L, 0.0]) if rng.uniform() < 0.5 else np.array([0.0, L])
            a, e = np.clip(c - d / 2, lo, hi), np.clip(c + d / 2, lo, hi)
            pts = a + np.linspace(0, 1, 12)[:, None] * (e - a)
            if _dist_to_polyline(pts, local).min() > cfg.corridor_m + 0.2:
                b.wall(
                    to_world(a),
                    to_world(e),
                    ceiling,
                    _pair(rng, _colour(rng, val=(0.4, 0.9))),
                    tex(rng.uniform(0.5, 1.2), checker=rng.uniform(0, 1), stripe_v=rng.uniform(0, 1), sharp=3.0),
                )
                break
    # Furniture: axis-aligned boxes (tables, cabinets, shelves).
    half = rng.uniform(0.2, 0.8, (cfg.n_furniture, 2))
    for p, hf in zip(_place(rng, cfg.n_furniture, lo, hi, local, cfg.corridor_m + np.linalg.norm(half, axis=1)), half):
        b.box(
            to_world(p),
            hf,
            ang + rng.choice([0, np.pi / 2]) + rng.normal(0, 0.05),
            rng.uniform(0.4, min(2.0, ceiling)),
            _pair(rng, _colour(rng, sat=(0.2, 0.9), val=(0.3, 0.9))),
            tex(
                rng.uniform(0.2, 0.6),
                stripe_u=rng.uniform(0, 1),
                stripe_v=rng.uniform(0, 1),
                cell1=0.15,
                noise1=0.4,
                sharp=3.0,
            ),
        )
    # Square pillars away from the path.
    for p in _place(rng, 6, lo, hi, local, cfg.corridor_m + 0.5):
        b.box(
            to_world(p),
            (0.2, 0.2),
            ang,
            ceiling,
            _pair(rng, _colour(rng, sat=(0, 0.3), val=(0.6, 0.9))),
            tex(0.5, stripe_v=0.6, noise1=0.3, sharp=2.0),
        )
    _route_posts(rng, b, route, cfg, ceiling)  # floor-to-ceiling poles beside the path

    tile = _colour(rng, sat=(0.0, 0.5), val=(0.55, 0.95))
    ground_col = np.stack(
        [tile, tile * rng.uniform(0.2, 0.45) if rng.uniform() < 0.7 else _colour(rng, val=(0.2, 0.5))]
    )
    ground_tex = tex(2 * rng.uniform(0.4, 1.0), checker=1.0, cell1=0.3, noise1=0.15, sharp=6.0)
    ceil_base = _colour(rng, sat=(0.0, 0.15), val=(0.15, 0.3))  # dark: no sky-like bright upper half
    return b.finish(
        style=cfg.style,
        ground_col=ground_col,
        ground_tex=ground_tex,
        ceiling_m=ceiling,
        ceil_col=np.stack([ceil_base, np.minimum(ceil_base * 1.8, 1.0)]),
        ceil_tex=tex(rng.uniform(1.5, 3.0), stripe_u=1.0, stripe_v=1.0, sharp=2.0),
        fog_m=cfg.fog_m * 1.3,
        fog_col=ceil_base * 0.6,
        light=np.array([np.cos(ang + 0.5), np.sin(ang + 0.5), 0.6, 0.35]),
        route=route,
        seed=int(seed),
    )
