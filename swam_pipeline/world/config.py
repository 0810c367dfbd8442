"""Configuration dataclasses for the synthetic navigation world."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class CameraConfig:
    """Pinhole camera, square pixels, mounted at a fixed height on the robot.

    fov_deg: 110 degrees horizontal.  The robot turns by up to ~1 rad (57 deg, 90th
    percentile) between a start and a goal frame 8 steps apart; with a 90 degree view such
    a turn leaves only ~1/3 of the start view in the goal view, with 110 degrees about half
    of it stays visible, so start and goal almost always share landmarks.  Wider than
    ~120 degrees squeezes the centre of a 64 px image into too few pixels per metre.
    height_m: fixed, so the ground's vertical position in the image encodes metric distance.
    """

    width: int = 64
    height: int = 64
    fov_deg: float = 110.0
    height_m: float = 0.5


@dataclass(frozen=True)
class WorldConfig:
    """Scene generation and robot-motion settings (one scene per trajectory)."""

    style: str = "outdoor"  # "outdoor" | "indoor"
    camera: CameraConfig = field(default_factory=CameraConfig)
    frames_per_trajectory: int = 40
    rate_hz: float = 4.0
    # Robot motion (unicycle).  Speeds are drawn per trajectory and drift smoothly.
    speed_min: float = 0.3
    speed_max: float = 1.2
    speed_drift: float = 0.15  # std of the smooth in-trajectory speed deviation (m/s)
    max_yaw_rate: float = 1.2  # rad/s
    robot_radius: float = 0.2
    # Route curvature: an Ornstein-Uhlenbeck process in arc length; its std sets how much
    # the robot turns (median turn over 8 steps ~0.29 rad, 90th percentile ~0.9 rad).
    curvature_std: float = 0.4  # 1/m
    curvature_corr_m: float = 3.0
    lateral_wander_m: float = 0.2  # smooth offset of the driven path from the route
    # Obstacles.  The route's corridor is kept clear except for thin posts beside it.
    corridor_m: float = 1.1  # half-width kept free of big obstacles
    post_spacing_m: float = 1.6  # mean spacing of thin posts along the route
    post_lateral_m: tuple[float, float] = (0.7, 2.2)
    n_trees: int = 70
    n_rocks: int = 40
    n_far_posts: int = 40
    n_furniture: int = 30
    n_partitions: int = 8
    area_margin_m: float = 22.0  # outdoor obstacles extend this far around the route
    fog_m: float = 30.0  # distance at which fog reaches 1 - 1/e
