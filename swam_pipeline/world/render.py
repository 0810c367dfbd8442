"""Vectorised ray casting of a Scene (numpy only).

Every obstacle is a vertical prism standing on the ground, so one 2D ray per image column
(in the ground plane) finds all candidate surfaces; rows are then filled analytically from
the pinhole model.  Ray directions are scaled so that their forward component is 1: the ray
parameter of a hit *is* its z-depth.  The K nearest hits per column are kept so that rows
above a low obstacle show what stands behind it.
"""

from __future__ import annotations

import numpy as np

from .config import CameraConfig
from .scene import Scene

K_HITS = 4  # nearest surfaces kept per column
_EPS = 1e-6


def focal_px(camera: CameraConfig) -> float:
    """Focal length in pixels (square pixels; the vertical FOV follows from the aspect ratio)."""
    return 0.5 * camera.width / np.tan(0.5 * np.deg2rad(camera.fov_deg))


def pixel_offsets(camera: CameraConfig) -> tuple[np.ndarray, np.ndarray]:
    """Pixel-centre offsets from the principal point: u rightwards [W], v downwards [H]."""
    return (np.arange(camera.width) + 0.5 - 0.5 * camera.width, np.arange(camera.height) + 0.5 - 0.5 * camera.height)


def render(
    scene: Scene, position: np.ndarray, yaw: np.ndarray, camera: CameraConfig, max_pixels: int = 1 << 19
) -> tuple[np.ndarray, np.ndarray]:
    """Render N views.  Returns rgb uint8 [N, H, W, 3] and z-depth float32 [N, H, W] (m, +inf = sky)."""
    position = np.asarray(position, float).reshape(-1, 2)
    yaw = np.asarray(yaw, float).reshape(-1)
    n, H, W = len(yaw), camera.height, camera.width
    rgb = np.empty((n, H, W, 3), np.uint8)
    depth = np.empty((n, H, W), np.float32)
    step = max(1, max_pixels // (H * W))  # bounds the [frames, H, W, K] temporaries
    for i in range(0, n, step):
        rgb[i : i + step], depth[i : i + step] = _render_chunk(
            scene, position[i : i + step], yaw[i : i + step], camera
        )
    return rgb, depth


def _hash01(ix, iy, salt):
    """Deterministic lattice hash -> [0, 1)."""
    h = (ix.astype(np.int64) * 374761393 + iy.astype(np.int64) * 668265263 + salt) & 0xFFFFFFFF
    h = ((h ^ (h >> 13)) * 1274126177) & 0xFFFFFFFF
    return ((h ^ (h >> 16)) & 0xFFFF) * (1.0 / 65536.0)


def _noise(x, y, salt):
    """Bilinear value noise on a unit lattice, in [0, 1]."""
    fx, fy = np.floor(x), np.floor(y)
    tx, ty = x - fx, y - fy
    tx, ty = tx * tx * (3 - 2 * tx), ty * ty * (3 - 2 * ty)
    ix, iy = fx.astype(np.int64), fy.astype(np.int64)
    a, b = _hash01(ix, iy, salt), _hash01(ix + 1, iy, salt)
    c, d = _hash01(ix, iy + 1, salt), _hash01(ix + 1, iy + 1, salt)
    return a + (b - a) * tx + (c - a + (a - b + d - c) * tx) * ty


def _fade(period, footprint):
    """Anti-aliasing weight: 1 when a feature spans >= 4 pixels, 0 below the Nyquist limit."""
    return np.clip(0.5 * period / footprint - 1.0, 0.0, 1.0)


def _pattern(u, v, footprint, t, salt):
    """Mix factor in [0, 1] of a surface pattern at surface coordinates (u, v) in metres.

    t: pattern parameters (scene.TEX_FIELDS), either [9] or per sample [P, 9].  Each term fades
    with the pixel footprint, which is the cheap substitute for supersampling.
    """
    t = np.asarray(t)
    p, wc, wsu, wsv, c1, wn1, c2, wn2, sharp = (t[..., i] for i in range(9))
    k = 2 * np.pi / p
    su, sv = np.sin(k * u), np.sin(k * v)
    g = _fade(p, footprint) * (2 * wc * su * sv + wsu * su + wsv * sv)
    if np.any(wn1 > 0):
        g = g + wn1 * _fade(2 * c1, footprint) * (2 * _noise(u / c1, v / c1, salt) - 1)
    if np.any(wn2 > 0):
        g = g + wn2 * _fade(2 * c2, footprint) * (2 * _noise(u / c2, v / c2, salt + 7919) - 1)
    return 0.5 + 0.5 * np.tanh(sharp * g)


def _mix(col, m):
    """col: [2, 3] or [P, 2, 3]; m: [P] -> [P, 3]."""
    return col[..., 0, :] + (col[..., 1, :] - col[..., 0, :]) * m[:, None]


def _ray_hits(scene: Scene, pos, d):
    """Entry and exit ray parameters (= z-depths) of every primitive, +inf where missed.

    Primitives are ordered circles, boxes, walls.  Returns t_in, t_out [n, W, P], plus the
    segment index hit on entry (-1 for circles) and the position along that segment in [0, 1].
    A box is entered through exactly one front face and left through one back face; the exit
    matters when the box is lower than the camera, whose top face is then visible.
    """
    n, W = d.shape[:2]
    # float32 halves the memory traffic of these [frames, columns, primitives] arrays and
    # still resolves depth to ~1e-6 relative.
    pos, d = pos.astype(np.float32), d.astype(np.float32)
    dx, dy = d[..., 0:1], d[..., 1:2]  # [n, W, 1]
    t_in, t_out, sid, su = [], [], [], []
    if len(scene.circ_r):
        oc = pos[:, None, :] - scene.circ_c[None].astype(np.float32)  # [n, Mc, 2]
        B = dx * oc[:, None, :, 0] + dy * oc[:, None, :, 1]
        A = (d * d).sum(-1)[..., None]
        C = (oc * oc).sum(-1)[:, None, :] - (scene.circ_r**2).astype(np.float32)
        disc = B * B - A * C
        hit = disc > 0
        root = np.sqrt(np.where(hit, disc, 0.0))
        t0, t1 = (-B - root) / A, (-B + root) / A
        hit &= t0 > _EPS
        t_in.append(np.where(hit, t0, np.inf))
        t_out.append(np.where(hit, t1, np.inf))
        sid.append(np.full(t0.shape, -1, np.int32))
        su.append(np.zeros(t0.shape, np.float32))
    if len(scene.seg_h):
        e = (scene.seg_b - scene.seg_a).astype(np.float32)  # [Ms, 2]
        ao = scene.seg_a[None].astype(np.float32) - pos[:, None, :]  # [n, Ms, 2]
        den = dx * e[:, 1] - dy * e[:, 0]  # [n, W, Ms]; > 0: the ray leaves through a box face
        num_t = (ao[..., 0] * e[:, 1] - ao[..., 1] * e[:, 0])[:, None, :]
        num_u = ao[:, None, :, 0] * dy - ao[:, None, :, 1] * dx
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / den
            t, u = num_t * inv, num_u * inv
        ok = (den != 0) & (t > _EPS) & (u >= 0) & (u <= 1)
        nf = int(scene.seg_cull.sum())
        nb = nf // 4
        if nb:
            shape = (n, W, nb, 4)
            front = np.where(ok[..., :nf] & (den[..., :nf] < 0), t[..., :nf], np.inf).reshape(shape)
            back = np.where(ok[..., :nf] & (den[..., :nf] > 0), t[..., :nf], np.inf).reshape(shape)
            face = np.argmin(front, -1)
            tb = np.take_along_axis(front, face[..., None], -1)[..., 0]
            t_in.append(tb)
            t_out.append(np.where(np.isfinite(tb), back.min(-1), np.inf))
            sid.append((4 * np.arange(nb) + face).astype(np.int32))
            su.append(np.take_along_axis(u[..., :nf].reshape(shape), face[..., None], -1)[..., 0])
        if nf < len(scene.seg_h):
            tw = np.where(ok[..., nf:], t[..., nf:], np.inf)
            t_in.append(tw)
            t_out.append(tw)
            sid.append(np.broadcast_to(np.arange(nf, len(scene.seg_h), dtype=np.int32), tw.shape))
            su.append(u[..., nf:])
    if not t_in:
        z = np.full((n, W, 0), np.inf)
        return z, z, z.astype(int), z
    cat = lambda xs: np.concatenate(xs, -1)  # noqa: E731
    return cat(t_in), cat(t_out), cat(sid), cat(su)


def _render_chunk(scene: Scene, pos, yaw, cam: CameraConfig):
    n, H, W = len(yaw), cam.height, cam.width
    f = focal_px(cam)
    hc = cam.height_m
    u_px, v_px = pixel_offsets(cam)
    fwd = np.stack([np.cos(yaw), np.sin(yaw)], -1)
    left = np.stack([-np.sin(yaw), np.cos(yaw)], -1)
    d = fwd[:, None, :] + (-u_px / f)[None, :, None] * left[:, None, :]  # [n, W, 2], forward part 1
    ray_len = np.sqrt(1.0 + (u_px / f) ** 2)  # ground-plane length per unit z-depth [W]
    nc = len(scene.circ_r)
    nf = int(scene.seg_cull.sum())
    prim_h = np.concatenate([scene.circ_h, scene.seg_h[:nf:4], scene.seg_h[nf:]])

    t_in, t_out, sid, su = _ray_hits(scene, pos, d)
    P = t_in.shape[-1]
    K = min(K_HITS, P)
    below = (v_px > 0)[None, :, None]
    if K:
        idx = np.argpartition(t_in, K - 1, axis=-1)[..., :K] if P > K else np.broadcast_to(np.arange(P), (n, W, P))
        tk = np.take_along_axis(t_in, idx, -1)
        order = np.argsort(tk, -1)
        idx, tk = np.take_along_axis(idx, order, -1), np.take_along_axis(tk, order, -1)  # [n, W, K]
        tk_out = np.take_along_axis(t_out, idx, -1)
        sk, uk = np.take_along_axis(sid, idx, -1), np.take_along_axis(su, idx, -1)
        hk = prim_h.astype(np.float32)[idx][:, None]
        # The world height seen at row v and depth z is hc - v z / f.
        vz = (v_px[None, :, None, None] / f).astype(np.float32)
        with np.errstate(invalid="ignore"):  # horizon row (v = 0) of odd heights times a miss (inf)
            y_in = np.float32(hc) - vz * tk[:, None]  # [n, H, W, K]
            y_out = np.float32(hc) - vz * tk_out[:, None]
        side = (y_in >= 0) & (y_in <= hk)
        top = (y_in > hk) & (y_out <= hk)  # the ray descends through the top face inside the prism
        cover = side | top
        first = np.argmax(cover, -1)
        is_obs = np.take_along_axis(cover, first[..., None], -1)[..., 0]
        is_top = np.take_along_axis(top, first[..., None], -1)[..., 0] & is_obs
    else:
        is_obs = np.zeros((n, H, W), bool)
    is_ground = ~is_obs & below
    indoor = np.isfinite(scene.ceiling_m)
    is_ceil = ~is_obs & ~below & indoor
    is_sky = ~is_obs & ~below & ~indoor

    depth = np.full((n, H, W), np.inf, np.float32)
    img = np.empty((n, H, W, 3))
    fog_m = scene.fog_m
    sx, sy, amb, dif = scene.light

    def fogged(col, dist):
        a = 1.0 - np.exp(-((dist / fog_m) ** 2))
        return col + (scene.fog_col - col) * a[:, None]

    if is_obs.any():
        ni, hi, wi = np.nonzero(is_obs)
        ki = first[ni, hi, wi]
        top_p = is_top[ni, hi, wi]
        oid, seg = idx[ni, wi, ki], sk[ni, wi, ki]
        h_obs = prim_h[oid]
        z = np.where(top_p, (hc - h_obs) * f / np.maximum(v_px[hi], 1e-9), tk[ni, wi, ki])
        depth[ni, hi, wi] = z
        px = pos[ni, 0] + z * d[ni, wi, 0]
        py = pos[ni, 1] + z * d[ni, wi, 1]
        Yp = np.where(top_p, h_obs, hc - v_px[hi] * z / f)
        circ = oid < nc
        ci = np.minimum(oid, max(nc - 1, 0))
        si = np.maximum(seg, 0)
        # Surface coordinate along the obstacle and outward normal, per kind.
        if nc:
            cx, cy = px - scene.circ_c[ci, 0], py - scene.circ_c[ci, 1]
            r = scene.circ_r[ci]
            s_c = np.arctan2(cy, cx) * r
            col_c, tex_c = scene.circ_col[ci], scene.circ_tex[ci]
        else:
            cx = cy = s_c = np.zeros_like(z)
            r, col_c, tex_c = np.ones_like(z), 0.0, 1.0
        if len(scene.seg_h):
            e = scene.seg_b[si] - scene.seg_a[si]
            elen = np.linalg.norm(e, axis=-1)
            s_s = uk[ni, wi, ki] * elen
            nx, ny = e[:, 1] / elen, -e[:, 0] / elen
            flip = np.where(nx * d[ni, wi, 0] + ny * d[ni, wi, 1] > 0, -1.0, 1.0)  # walls face the camera
            nx, ny = nx * flip, ny * flip
            col_s, tex_s = scene.seg_col[si], scene.seg_tex[si]
        else:
            s_s = nx = ny = np.zeros_like(z)
            col_s, tex_s = 0.0, 1.0
        s = np.where(circ, s_c, s_s)
        nx = np.where(circ, cx / r, nx)
        ny = np.where(circ, cy / r, ny)
        col = np.where(circ[:, None, None], col_c, col_s)
        tx = np.where(circ[:, None], tex_c, tex_s)
        # Side faces use (along-surface, height) coordinates, top faces the world plane.
        m = _pattern(np.where(top_p, px, s), np.where(top_p, py, Yp), z / f, tx, scene.seed * 131 + oid * 7)
        # Lambert shading plus darkening at the foot of each obstacle (a contact cue).
        shade = np.where(
            top_p,
            amb + 0.8 * dif,
            (amb + dif * np.maximum(0.0, nx * sx + ny * sy)) * (1.0 - 0.35 * np.exp(-Yp / 0.12)),
        )
        img[ni, hi, wi] = fogged(_mix(col, m) * shade[:, None], z * ray_len[wi])

    for mask, plane_h, col, tx, salt in (
        (is_ground, hc, scene.ground_col, scene.ground_tex, 11),
        (is_ceil, scene.ceiling_m - hc, scene.ceil_col, scene.ceil_tex, 23),
    ):
        if not mask.any():
            continue
        ni, hi, wi = np.nonzero(mask)
        z = plane_h * f / np.abs(v_px[hi])
        depth[ni, hi, wi] = z
        px = pos[ni, 0] + z * d[ni, wi, 0]
        py = pos[ni, 1] + z * d[ni, wi, 1]
        # The plane is seen obliquely: its footprint grows like z^2 along the view direction.
        fp = z / f * np.sqrt(np.maximum(1.0, z / plane_h))
        m = _pattern(px, py, fp, tx, scene.seed * 131 + salt)
        img[ni, hi, wi] = fogged(_mix(col, m), z * ray_len[wi])

    if is_sky.any():
        ni, hi, wi = np.nonzero(is_sky)
        up = -v_px[hi]
        elev = up / np.sqrt(f * f * ray_len[wi] ** 2 + up * up)  # sine of the elevation angle
        base = scene.sky_col[0] + (scene.sky_col[1] - scene.sky_col[0]) * np.sqrt(np.clip(elev, 0, 1))[:, None]
        # Clouds on a virtual plane 100 m up; they fade near the horizon with the footprint.
        zc = 100.0 * f / np.maximum(up, 1e-3)
        px = pos[ni, 0] + zc * d[ni, wi, 0]
        py = pos[ni, 1] + zc * d[ni, wi, 1]
        m = _pattern(px, py, zc / f * np.sqrt(np.maximum(1.0, zc / 100.0)), scene.sky_tex, scene.seed * 131 + 37)
        cover = np.clip(2.0 * m - 1.0, 0.0, 1.0)[:, None]
        img[ni, hi, wi] = base + (scene.sky_col[2] - base) * cover

    return (np.clip(img, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8), depth
