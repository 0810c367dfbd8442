"""Tests of the synthetic world: determinism, exact geometry, robot safety and motion statistics."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from swam_pipeline.world import (
    CameraConfig,
    WorldConfig,
    build_scene,
    clearance,
    drive,
    focal_px,
    generate_trajectory,
    make_scene,
    pixel_offsets,
    render,
    turn_statistics,
)

SMALL = WorldConfig(frames_per_trajectory=12)


@pytest.mark.parametrize("style", ["outdoor", "indoor"])
def test_determinism(style):
    cfg = replace(SMALL, style=style)
    t1, rgb1, d1 = generate_trajectory(3, cfg)
    t2, rgb2, d2 = generate_trajectory(3, cfg)
    np.testing.assert_array_equal(t1.position, t2.position)
    np.testing.assert_array_equal(rgb1, rgb2)
    np.testing.assert_array_equal(d1, d2)
    t3, rgb3, _ = generate_trajectory(4, cfg)
    assert not np.array_equal(rgb1, rgb3)
    assert not np.allclose(t1.position, t3.position)


@pytest.mark.parametrize("cam", [CameraConfig(), CameraConfig(160, 120), CameraConfig(50, 30, fov_deg=90.0)])
def test_frame_shapes_and_dtypes(cam):
    cfg = replace(SMALL, camera=cam)
    traj, rgb, depth = generate_trajectory(0, cfg)
    T = cfg.frames_per_trajectory
    assert traj.position.shape == (T, 2) and traj.yaw.shape == (T,)
    assert traj.position.dtype == np.float64 and traj.yaw.dtype == np.float64
    assert rgb.shape == (T, cam.height, cam.width, 3) and rgb.dtype == np.uint8
    assert depth.shape == (T, cam.height, cam.width) and depth.dtype == np.float32
    assert np.all(depth > 0)


def _rows(cam):
    return pixel_offsets(cam)[1], focal_px(cam)


def test_wall_and_ground_depth():
    """A wall x = d facing the camera has z-depth d in every column; ground rows follow
    z = h / tan(angle below the horizon) = h f / v; rows above the wall see the sky."""
    cam = CameraConfig(64, 64, fov_deg=110.0, height_m=0.5)
    d, wall_h = 3.0, 2.0
    scene = build_scene(segments=[(d, -20.0, d, 20.0, wall_h)])
    _, depth = render(scene, np.zeros((1, 2)), np.zeros(1), cam)
    v, f = _rows(cam)
    Y = cam.height_m - v * d / f  # world height seen on the wall plane at each row
    wall = (Y >= 0) & (Y <= wall_h)
    ground = (v > 0) & ~wall
    sky = (v < 0) & ~wall
    assert wall.sum() > 5 and ground.sum() > 5 and sky.sum() > 5
    for col in (cam.width // 2 - 1, cam.width // 2, 0, cam.width - 1):
        np.testing.assert_allclose(depth[0, wall, col], d, rtol=1e-4)
        z_ground = cam.height_m / np.tan(np.arctan(v[ground] / f))
        np.testing.assert_allclose(depth[0, ground, col], z_ground, rtol=1e-4)
        assert np.all(np.isinf(depth[0, sky, col]))


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_cylinder_depth(yaw):
    """Centre column of an odd-width image hits a cylinder at distance d with depth d - r."""
    cam = CameraConfig(65, 33, fov_deg=100.0)
    p0, d, r = np.array([1.0, -2.0]), 4.0, 0.3
    c = p0 + d * np.array([np.cos(yaw), np.sin(yaw)])
    scene = build_scene(circles=[(c[0], c[1], r, 3.0)])
    _, depth = render(scene, p0[None], np.array([yaw]), cam)
    centre = depth[0, :, cam.width // 2]
    v, f = _rows(cam)
    on_cyl = np.abs(v) * (d - r) / f < 0.45  # rows well inside [0, 3] m of height
    np.testing.assert_allclose(centre[on_cyl], d - r, rtol=1e-4)
    assert np.isinf(depth[0, 0, 0])  # corner ray above the horizon misses: sky


def test_low_box_shows_what_is_behind():
    """Rows above a box lower than the camera see the wall behind it (several hits per column)."""
    cam = CameraConfig(64, 64)
    scene = build_scene(boxes=[(2.0, 0.0, 0.3, 1.0, 0.0, 0.25)], segments=[(6.0, -9.0, 6.0, 9.0, 3.0)])
    _, depth = render(scene, np.zeros((1, 2)), np.zeros(1), cam)
    col = depth[0, :, cam.width // 2]
    v, f = _rows(cam)
    box_rows = (cam.height_m - v * 1.7 / f >= 0) & (cam.height_m - v * 1.7 / f <= 0.25)
    np.testing.assert_allclose(col[box_rows], 1.7, rtol=1e-4)  # front face at x = 2 - 0.3
    assert np.any(np.isclose(col, 6.0, rtol=1e-4))
    # The top face (height 0.25, x in [1.7, 2.3]) is visible from above: plane depth (h - 0.25) f / v.
    z_top = (cam.height_m - 0.25) * f / np.where(v > 0, v, np.nan)
    on_top = (z_top > 1.7) & (z_top < 2.3)
    assert on_top.any()
    np.testing.assert_allclose(col[on_top], z_top[on_top], rtol=1e-4)


def test_indoor_has_ceiling_not_sky():
    cfg = replace(SMALL, style="indoor")
    _, _, depth = generate_trajectory(5, cfg)
    assert np.all(np.isfinite(depth))
    _, _, depth_out = generate_trajectory(5, SMALL)
    assert np.isinf(depth_out).any()


@pytest.mark.parametrize("style", ["outdoor", "indoor"])
def test_robot_never_collides(style):
    cfg = WorldConfig(style=style)
    for seed in range(6):
        scene = make_scene(seed, cfg)
        traj = drive(scene, seed, cfg)
        assert clearance(traj.position, scene).min() > cfg.robot_radius
        step = np.linalg.norm(np.diff(traj.position, axis=0), axis=1) * cfg.rate_hz
        assert step.max() <= cfg.speed_max + 1e-6


def test_robot_avoids_obstacles_on_its_route():
    """A hand-made scene without a guide route: obstacles are dodged by the safety layer."""
    cfg = WorldConfig()
    circles = [
        (x, y, 0.4, 2.0) for x in np.arange(-10, 11, 2.5) for y in np.arange(-10, 11, 2.5) if np.hypot(x, y) > 1.0
    ]
    scene = build_scene(circles=circles)
    for seed in range(3):
        traj = drive(scene, seed, cfg)
        assert clearance(traj.position, scene).min() > cfg.robot_radius


def test_turn_and_speed_statistics():
    cfg = WorldConfig()
    turns, speeds = [], []
    for seed in range(30):
        traj = drive(make_scene(seed, cfg), seed, cfg)
        turns.append(turn_statistics(traj.yaw, 8))
        speeds.append(np.linalg.norm(np.diff(traj.position, axis=0), axis=1) * cfg.rate_hz)
    turns, speeds = np.concatenate(turns), np.concatenate(speeds)
    assert 0.1 < np.median(turns) < 0.45
    assert 0.4 < np.percentile(turns, 90) < 1.2
    assert speeds.min() > 0.2 and speeds.max() < 1.21
    assert np.percentile(speeds, 90) - np.percentile(speeds, 10) > 0.4  # varied speeds
