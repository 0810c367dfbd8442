"""Configuration dataclasses for the synthetic navigation world."""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

from .effects import CameraEffects

FAMILIES = ("open", "hall")  # the scene generators: open ground with trees, rocks and walls; a walled hall

# The range of every number of a world's settings (a style file, world.json): (lowest, highest, lowest excluded).
# Beyond them a setting is a typo or an attack: fov 0 makes an infinite focal length, 1e9 trees 7 GB.
CAMERA_RANGES = {
    "width": (8, 4096, False),
    "height": (8, 4096, False),
    "fov_deg": (1.0, 179.0, False),
    "height_m": (0.0, 10.0, True),
}
EFFECT_RANGES = {
    "exposure_stops": (0.0, 4.0, False),
    "white_balance": (0.0, 1.0, False),
    "noise": (0.0, 64.0, False),
    "exposure_time_s": (0.0, 1.0, False),
    "pitch_deg": (0.0, 45.0, False),
    "roll_deg": (0.0, 45.0, False),
}
COUNT = (0, 2000, False)
WORLD_RANGES = {
    "frames_per_trajectory": (2, 100_000, False),
    "rate_hz": (0.0, 1000.0, True),
    "speed_min": (0.0, 20.0, False),
    "speed_max": (0.0, 20.0, True),
    "speed_drift": (0.0, 10.0, False),
    "max_yaw_rate": (0.0, 20.0, True),
    "robot_radius": (0.0, 5.0, True),
    "curvature_std": (0.0, 10.0, False),
    "curvature_corr_m": (0.0, 1000.0, True),
    "lateral_wander_m": (0.0, 10.0, False),
    "corridor_m": (0.0, 50.0, False),
    "post_spacing_m": (0.0, 100.0, True),
    "post_lateral_m": (0.0, 100.0, False),
    "n_trees": COUNT,
    "n_rocks": COUNT,
    "n_far_posts": COUNT,
    "n_furniture": COUNT,
    "n_partitions": COUNT,
    "n_walls": COUNT,
    "area_margin_m": (0.0, 500.0, False),
    "fog_m": (0.0, 10_000.0, True),
    "tree_height_m": (0.0, 100.0, True),
    "ground_hues": (0.0, 1.0, False),
    "ground_sat": (0.0, 1.0, False),
    "ground_val": (0.0, 1.0, False),
    "horizon_hue": (0.0, 1.0, False),
    "ceiling_m": (0.0, 50.0, True),
    "waypoint_spacing_m": (0.0, 100.0, True),
}


# Tuple settings of any length (one or more); the others have their default's length.
ANY_LENGTH = {"ground_hues"}


def check_ranges(settings, ranges: dict, prefix: str = "") -> None:
    """ValueError naming the first setting of the dataclass `settings` (a number, or a tuple of numbers where its
    default is one, of the same length) that is not a finite number in its range; whole-number settings must be
    integers."""
    for item in fields(settings):
        if item.name not in ranges:
            continue
        low, high, open_low = ranges[item.name]
        value = getattr(settings, item.name)
        if isinstance(item.default, tuple):
            length = len(item.default)
            if not isinstance(value, tuple) or not value or (item.name not in ANY_LENGTH and len(value) != length):
                count = "one or more numbers" if item.name in ANY_LENGTH else f"{length} numbers"
                raise ValueError(f"{prefix}{item.name} {value!r}: expected a list of {count}")
        elif isinstance(value, tuple):
            raise ValueError(f"{prefix}{item.name} {value!r}: expected one number, not a list")
        values = value if isinstance(value, tuple) else (value,)
        integer = isinstance(low, int) and isinstance(high, int)
        for v in values:
            kind_ok = not isinstance(v, bool) and isinstance(v, int if integer else (int, float))
            if not (kind_ok and math.isfinite(v) and (low < v if open_low else low <= v) and v <= high):
                bound = f"({low}, {high}]" if open_low else f"[{low}, {high}]"
                kind = "an integer" if integer else "a number"
                raise ValueError(f"{prefix}{item.name} {value!r}: expected {kind} in {bound}")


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

    def __post_init__(self):
        check_ranges(self, CAMERA_RANGES, "camera.")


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
        check_ranges(self, WORLD_RANGES)
        check_ranges(self.effects, EFFECT_RANGES, "effects.")
        if self.speed_min > self.speed_max:
            raise ValueError(f"speed_min {self.speed_min} above speed_max {self.speed_max}")
        if self.family and self.family not in FAMILIES:
            raise ValueError(f"scene family {self.family!r}: expected one of {', '.join(FAMILIES)}")

    @property
    def scene_family(self) -> str:
        return self.family or ("hall" if self.style == "indoor" else "open")
