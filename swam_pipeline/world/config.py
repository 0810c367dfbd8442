"""Configuration dataclasses for the synthetic navigation world."""

from __future__ import annotations

from dataclasses import dataclass, field

from .effects import CameraEffects

FAMILIES = ("open", "hall")  # the scene generators: open ground with trees, rocks and walls; a walled hall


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
    """Scene generation and robot-motion settings (one scene per trajectory).

    A style (swam_pipeline/world/styles) is a set of these values: its name, the scene family that
    builds its scenes, and what it changes of the rest. Fields added after a world was written keep
    defaults that reproduce it.
    """

    style: str = "outdoor"  # the style's name, also the prefix of its trajectories' names
    family: str = ""  # "open" | "hall"; empty: the family of the two first styles ("indoor" is a hall)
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
    n_walls: int = 6  # open family: free-standing walls and fences
    tree_height_m: tuple[float, float] = (2.5, 8.0)
    ground_hues: tuple[float, ...] = (0.25, 0.3, 0.17, 0.1)  # open family: the ground's hue is one of these
    ground_sat: tuple[float, float] = (0.35, 0.7)
    ground_val: tuple[float, float] = (0.45, 0.8)
    horizon_hue: float = 0.58
    ceiling_m: tuple[float, float] = (2.4, 3.2)  # hall family
    # Metres per waypoint unit: NWM normalises the actions of each dataset by its own (README "Datasets").
    waypoint_spacing_m: float = 0.25
    effects: CameraEffects = field(default_factory=CameraEffects)

    def __post_init__(self):
        if self.family and self.family not in FAMILIES:
            raise ValueError(f"scene family {self.family!r}: expected one of {', '.join(FAMILIES)}")

    @property
    def scene_family(self) -> str:
        return self.family or ("hall" if self.style == "indoor" else "open")
