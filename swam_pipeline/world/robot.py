"""Guide routes and a unicycle robot that follows them while keeping clear of obstacles."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .config import WorldConfig
from .effects import ou_process
from .scene import Scene

ROUTE_STEP_M = 0.1


@dataclass
class Trajectory:
    """Robot poses at the frame rate: position [T, 2] (m, world frame), yaw [T] (rad, CCW from +x)."""

    position: np.ndarray
    yaw: np.ndarray
    speed: np.ndarray  # [T] commanded forward speed (m/s) on the step leaving each frame


def make_route(rng: np.random.Generator, config: WorldConfig) -> np.ndarray:
    """A smooth guide path [P, 2] from the origin, long enough for one trajectory plus look-ahead.

    Curvature is an Ornstein-Uhlenbeck process in arc length, scaled per route so that some
    routes are nearly straight and some wind; this sets the turn statistics of the task.
    """
    dt = 1.0 / config.rate_hz
    length = config.frames_per_trajectory * dt * config.speed_max + 6.0
    n = int(np.ceil(length / ROUTE_STEP_M)) + 1
    a = np.exp(-ROUTE_STEP_M / config.curvature_corr_m)
    sigma = config.curvature_std * rng.uniform(0.4, 1.4)
    noise = rng.normal(0, sigma * np.sqrt(1 - a * a), n)
    kappa = np.empty(n)
    kappa[0] = rng.normal(0, sigma)
    for i in range(1, n):
        kappa[i] = a * kappa[i - 1] + noise[i]
    heading = rng.uniform(-np.pi, np.pi) + np.concatenate([[0.0], np.cumsum(kappa[:-1] * ROUTE_STEP_M)])
    steps = ROUTE_STEP_M * np.stack([np.cos(heading), np.sin(heading)], 1)
    return np.concatenate([np.zeros((1, 2)), np.cumsum(steps[:-1], 0)])


def clearance(points: np.ndarray, scene: Scene, near: tuple | None = None) -> np.ndarray:
    """Distance from each point [P, 2] to the nearest obstacle surface (inf if none).

    near: optional (circ_c, circ_r, seg_a, seg_b) subset from _near_obstacles, for speed."""
    cc, cr, sa, sb = near if near is not None else (scene.circ_c, scene.circ_r, scene.seg_a, scene.seg_b)
    p = np.asarray(points, float).reshape(-1, 2)
    d = np.full(len(p), np.inf)
    if len(cr):
        dc = np.linalg.norm(p[:, None] - cc[None], axis=-1) - cr
        d = np.minimum(d, dc.min(1))
    if len(sa):
        e = sb - sa
        ap = p[:, None] - sa[None]
        t = np.clip((ap * e).sum(-1) / np.maximum((e * e).sum(-1), 1e-12), 0, 1)
        ds = np.linalg.norm(ap - t[..., None] * e, axis=-1)
        d = np.minimum(d, ds.min(1))
    return d


def _near_obstacles(scene: Scene, p, radius) -> tuple:
    """Obstacles whose surface may lie within radius of point p."""
    keep_c = np.linalg.norm(scene.circ_c - p, axis=-1) - scene.circ_r < radius
    e = scene.seg_b - scene.seg_a
    t = np.clip(((p - scene.seg_a) * e).sum(-1) / np.maximum((e * e).sum(-1), 1e-12), 0, 1)
    keep_s = np.linalg.norm(scene.seg_a + t[:, None] * e - p, axis=-1) < radius
    return scene.circ_c[keep_c], scene.circ_r[keep_c], scene.seg_a[keep_s], scene.seg_b[keep_s]


def _rollout(x, y, th, v, w, dt, n):
    """Unicycle poses after k*dt, k = 1..n, for arrays of constant (v, w) commands."""
    t = dt * np.arange(1, n + 1)[:, None]
    w_safe = np.where(np.abs(w) < 1e-6, 1e-6, w)
    th_t = th + w * t
    px = x + v / w_safe * (np.sin(th_t) - np.sin(th))
    py = y - v / w_safe * (np.cos(th_t) - np.cos(th))
    return px, py, th_t


def drive(scene: Scene, seed: int, config: WorldConfig = WorldConfig()) -> Trajectory:
    """Drive one trajectory: pure pursuit along the scene's route with smooth speed and lateral
    wander, overridden by a sampled safe arc whenever the preferred arc comes too close to an
    obstacle.  The robot centre (the camera) keeps at least robot_radius from every surface.
    """
    rng = np.random.default_rng([int(seed), 0xD21E])
    cfg, T = config, config.frames_per_trajectory
    dt = 1.0 / cfg.rate_hz
    route = scene.route if len(scene.route) > 1 else make_route(rng, cfg)
    tangent = np.gradient(route, axis=0)
    normal = np.stack([-tangent[:, 1], tangent[:, 0]], 1) / (np.linalg.norm(tangent, axis=1, keepdims=True) + 1e-12)

    v0 = rng.uniform(cfg.speed_min, cfg.speed_max)
    speed = np.clip(v0 + ou_process(rng, T, dt, 3.0, cfg.speed_drift), cfg.speed_min, cfg.speed_max)
    wander = ou_process(rng, T, dt, 4.0, cfg.lateral_wander_m)
    margin = cfg.robot_radius + 0.03
    sub = 6  # collision sub-steps per frame step; each is far shorter than the margin

    x, y = route[0]
    th = float(np.arctan2(tangent[0, 1], tangent[0, 0]))
    idx = 0
    pos, yaw, vs = np.zeros((T, 2)), np.zeros(T), np.zeros(T)
    dw = np.array([0.0, 0.2, -0.2, 0.45, -0.45, 0.8, -0.8, 1.3, -1.3, 2.0, -2.0])
    for k in range(T):
        pos[k], yaw[k] = (x, y), th
        v = speed[k]
        # Pure pursuit on a laterally shifted route point ahead.
        win = route[idx : idx + 40]
        idx += int(np.argmin(((win - (x, y)) ** 2).sum(1)))
        look = 1.0 + 1.0 * v
        j = min(idx + int(look / ROUTE_STEP_M), len(route) - 1)
        tx, ty = route[j] + wander[k] * normal[j]
        alpha = np.arctan2(ty - y, tx - x) - th
        w_pref = float(np.clip(2 * v * np.sin(alpha) / look, -cfg.max_yaw_rate, cfg.max_yaw_rate))
        # Candidate arcs, preferred first; each must stay clear ~1.5 s ahead (else just the next step).
        n_h = sub * 6
        near = _near_obstacles(scene, np.array([x, y]), 1.5 * 2.0 * v + margin + 0.1)
        px, py, _ = _rollout(x, y, th, np.array([v]), np.array([w_pref]), dt / sub, n_h)
        if (clearance(np.stack([px[:, 0], py[:, 0]], 1), scene, near) > margin).all():
            ws, vv, choice = np.array([w_pref]), np.array([v]), np.array([0])
        else:
            ws = np.clip(np.concatenate([w_pref + dw, w_pref + dw]), -2.0, 2.0)
            vv = np.concatenate([np.full(len(dw), v), np.full(len(dw), 0.5 * v)])
            px, py, _ = _rollout(x, y, th, vv, ws, dt / sub, n_h)
            clr = clearance(np.stack([px.ravel(), py.ravel()], 1), scene, near).reshape(n_h, -1)
            ok_long = (clr > margin).all(0)
            ok_step = (clr[:sub] > margin).all(0)
            choice = np.flatnonzero(ok_long)[:1] if ok_long.any() else np.flatnonzero(ok_step)[:1]
        if len(choice):
            c = int(choice[0])
            x, y, th = float(px[sub - 1, c]), float(py[sub - 1, c]), float(th + ws[c] * dt)
            vs[k] = vv[c]
        else:  # boxed in: turn on the spot, which can never bring the robot closer to anything
            th = float(th + cfg.max_yaw_rate * dt)
            vs[k] = 0.0
    return Trajectory(position=pos, yaw=yaw, speed=vs)
