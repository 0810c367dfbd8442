"""Closed-loop navigation in the embedded world: a planner drives the robot to a goal image.

Each episode is one scene of the world with a route driven as the dataset's robot drives it
(`world.drive`): the robot starts at a pose on that drive and is given the image rendered at the pose
`band` frames later. At the data's rate it observes its rendered camera frame, asks the policy for a
plan (8 waypoints in the robot frame, waypoint units, as every planner of the project answers) and
executes the plan's first waypoint(s) on the world's unicycle: the arc through the waypoint, its speed
and turn rate clipped to the robot's limits. The episode succeeds once the robot is within the success
radius of the goal position, before the step limit; touching an obstacle (the robot's radius against
the scene's geometry) ends it as a failure unless contact is allowed.

Metrics as ImageNav reports them (Anderson et al. 2018): success, SPL (success weighted by the route's
length from start to goal over the length driven, the route standing in for the shortest path), the
distance to the goal at the end, collisions, steps and planning time per step; per goal band and over
all episodes, each mean with a bootstrap 95 % interval over episodes.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from swam_pipeline.datasets.actions import plan_problem, to_local
from swam_pipeline.world import WorldConfig, clearance, drive, make_scene, render
from swam_pipeline.world.scene import Scene

# A policy: (camera frame [H, W, 3] uint8, goal image [H, W, 3] uint8) -> 8 waypoints [8, 2], robot frame, waypoint
# units. A policy with `privileged = True` (the oracle alone) is also given the robot's pose (x, y, yaw) as `pose=`;
# one with a `reset(episode)` method is told each new episode.
Policy = Callable[..., np.ndarray]
SUBSTEPS = 8  # collision checks per control step: each sub-step is far shorter than the robot's radius


@dataclass(frozen=True)
class NavigationConfig:
    bands: tuple[int, ...] = (8, 16, 32)  # goal distances, in frames of the drive (steps of the data's spacing)
    episodes_per_band: int = 34
    success_radius_units: float = 1.0  # waypoint units (the data's spacing)
    step_limit_factor: float = 3.0  # the step limit is this many times the band
    execute_waypoints: int = 1  # plan waypoints driven before planning again
    allow_contact: bool = False
    seed: int = 0


@dataclass(frozen=True)
class Episode:
    id: str
    scene_seed: int
    band: int
    start: tuple[float, float, float]  # x, y (m, world frame), yaw (rad)
    goal: tuple[float, float, float]
    route: np.ndarray = field(repr=False)  # [band + 1, 2] the drive's positions from start to goal (m)

    @property
    def route_length_m(self) -> float:
        return float(np.linalg.norm(np.diff(self.route, axis=0), axis=1).sum())


@dataclass
class Outcome:
    episode: Episode
    success: bool
    collided: bool
    steps: int
    path: np.ndarray  # [S + 1, 3] the driven poses, start first
    final_distance_m: float
    driven_m: float
    planning_seconds: list[float]
    plans: list[np.ndarray]  # each step's plan [8, 2], robot frame, waypoint units
    frames: list[np.ndarray] = field(default_factory=list, repr=False)  # the camera frame each plan was made from
    goal_rgb: np.ndarray | None = field(default=None, repr=False)  # the goal image the policy was given
    plan_steps: list[int] = field(default_factory=list)  # the step each plan was made at (its frame's)
    frame_steps: list[int] = field(default_factory=list)  # the step each kept frame was seen at
    rejected_plans: int = 0  # plans refused (non-finite or out of reach): the robot stood still instead

    @property
    def spl(self) -> float:
        shortest = self.episode.route_length_m
        return float(self.success) * shortest / max(shortest, self.driven_m, 1e-9)


def episode_world(world: WorldConfig, config: NavigationConfig) -> WorldConfig:
    """The world the episodes are drawn and driven in: the dataset's, with drives long enough for the longest band."""
    frames = max(world.frames_per_trajectory, max(config.bands) + 1)
    return world if frames == world.frames_per_trajectory else dataclasses.replace(world, frames_per_trajectory=frames)


def make_episodes(scene_seeds: list[int], world: WorldConfig, config: NavigationConfig, split: str) -> list[Episode]:
    """A fixed, seeded episode set: episodes_per_band episodes per band, each on a scene drawn from `scene_seeds`
    with a start frame drawn on the scene's drive so that the goal frame lies `band` frames later. Each band draws
    from its own stream, so that a smaller set is the first episodes of each band of a larger one."""
    drive_config = episode_world(world, config)
    drives: dict[int, tuple[Scene, object]] = {}
    episodes = []
    for band in config.bands:
        rng = np.random.default_rng([config.seed, 0x4E41, band])
        for index in range(config.episodes_per_band):
            seed = int(scene_seeds[int(rng.integers(len(scene_seeds)))])
            if seed not in drives:
                scene = make_scene(seed, drive_config)
                drives[seed] = (scene, drive(scene, seed, drive_config))
            trajectory = drives[seed][1]
            start = int(rng.integers(0, len(trajectory.yaw) - band))
            pose = lambda k: (
                float(trajectory.position[k, 0]),
                float(trajectory.position[k, 1]),
                float(trajectory.yaw[k]),
            )  # noqa: E731
            episodes.append(
                Episode(
                    f"{split}-b{band}-{index:03d}",
                    seed,
                    band,
                    pose(start),
                    pose(start + band),
                    trajectory.position[start : start + band + 1].copy(),
                )
            )
    return episodes


def to_world(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Points [N, 2] in the frame of a robot at `pose` (x, y, yaw) -> world frame (the inverse of `to_local`)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return pose[:2] + np.stack([c * points[:, 0] - s * points[:, 1], s * points[:, 0] + c * points[:, 1]], axis=1)


def arc_command(target: np.ndarray, dt: float, speed_max: float, yaw_rate_max: float) -> tuple[float, float]:
    """(forward speed, yaw rate) of the circular arc from the robot's pose through `target` (robot frame, m) in one
    step of `dt` seconds, clipped to the robot's limits; a target behind the robot turns it on the spot."""
    x, y = float(target[0]), float(target[1])
    distance_sq = x * x + y * y
    if distance_sq < 1e-12:
        return 0.0, 0.0
    angle = 2.0 * np.arctan2(y, x)  # the heading change along the arc
    if x <= 0.0:
        return 0.0, float(np.clip(np.sign(y or 1.0) * yaw_rate_max, -yaw_rate_max, yaw_rate_max))
    length = np.sqrt(distance_sq) if abs(y) < 1e-9 else abs(angle) * distance_sq / (2.0 * abs(y))
    speed, yaw_rate = length / dt, angle / dt
    scale = min(1.0, speed_max / max(speed, 1e-9), yaw_rate_max / max(abs(yaw_rate), 1e-9))
    return speed * scale, yaw_rate * scale


def _drive_step(
    scene: Scene, pose: np.ndarray, speed: float, yaw_rate: float, dt: float, radius: float
) -> tuple[np.ndarray, bool, float]:
    """The pose after one control step of the unicycle, whether it touched an obstacle, and the distance driven."""
    x, y, yaw = pose
    points, driven = [], 0.0
    h = dt / SUBSTEPS
    for _ in range(SUBSTEPS):
        if abs(yaw_rate) < 1e-9:
            x, y = x + speed * h * np.cos(yaw), y + speed * h * np.sin(yaw)
        else:
            x = x + speed / yaw_rate * (np.sin(yaw + yaw_rate * h) - np.sin(yaw))
            y = y - speed / yaw_rate * (np.cos(yaw + yaw_rate * h) - np.cos(yaw))
        yaw = yaw + yaw_rate * h
        points.append((x, y))
        driven += speed * h
    touched = bool((clearance(np.array(points), scene) < radius).any())
    return np.array([x, y, yaw]), touched, driven


class EpisodeDrive:
    """One episode's robot: its pose, the path it drove and how the episode stands. The loop in process
    (`run_episode`) and the one over zenoh (`swam_pipeline.sim`) both drive it, so their episodes are scored alike.
    """

    def __init__(
        self,
        episode: Episode,
        world: WorldConfig,
        config: NavigationConfig,
        spacing: float,
        scene: Scene | None = None,
    ):
        self.episode, self.config = episode, config
        self.world = episode_world(world, config)
        self.scene = scene if scene is not None else make_scene(episode.scene_seed, self.world)
        self.dt = 1.0 / self.world.rate_hz
        self.goal_rgb = self.render(np.array(episode.goal, dtype=np.float64))
        self.goal = np.array(episode.goal[:2])
        self.radius_m = config.success_radius_units * spacing
        self.limit = int(np.ceil(config.step_limit_factor * episode.band))
        self.pose = np.array(episode.start, dtype=np.float64)
        self.path, self.driven_m, self.steps, self.collided = [self.pose.copy()], 0.0, 0, False
        self.frames, self.frame_steps, self.plans, self.plan_steps, self.planning_seconds = [], [], [], [], []
        self.rejected_plans = 0

    def render(self, pose: np.ndarray) -> np.ndarray:
        return render(self.scene, pose[:2], np.array([pose[2]]), self.world.camera)[0][0]

    @property
    def arrived(self) -> bool:
        return bool(np.linalg.norm(self.pose[:2] - self.goal) <= self.radius_m)

    @property
    def finished(self) -> bool:
        return self.collided or self.arrived or self.steps >= self.limit

    def observe(self, keep: bool = True) -> np.ndarray:
        """The camera frame at the robot's pose (kept for the recording, at the step it was seen)."""
        frame = self.render(self.pose)
        if keep:
            self.frames.append(frame)
            self.frame_steps.append(self.steps)
        return frame

    def add_plan(self, plan: np.ndarray, step: int, seconds: float) -> np.ndarray | None:
        """Record a plan (8 waypoints, robot frame at `step`'s pose, waypoint units); None, counted in
        rejected_plans, for one that may not be driven (plan_problem)."""
        plan = np.asarray(plan, dtype=np.float64).reshape(-1, 2)
        if plan_problem(plan) is not None:
            self.rejected_plans += 1
            return None
        self.plans.append(plan)
        self.plan_steps.append(step)
        self.planning_seconds.append(seconds)
        return plan

    def drive_towards(self, target: np.ndarray | None) -> None:
        """One control step: the unicycle arc towards `target` (world frame, m), or standing still (None)."""
        speed, yaw_rate = (
            (0.0, 0.0)
            if target is None
            else arc_command(
                to_local(target, self.pose[:2], float(self.pose[2])),
                self.dt,
                self.world.speed_max,
                self.world.max_yaw_rate,
            )
        )
        self.pose, touched, length = _drive_step(
            self.scene, self.pose, speed, yaw_rate, self.dt, self.world.robot_radius
        )
        self.driven_m += length
        self.steps += 1
        self.path.append(self.pose.copy())
        if touched and not self.config.allow_contact:
            self.collided = True

    def outcome(self) -> Outcome:
        return Outcome(
            self.episode,
            self.arrived and not self.collided,
            self.collided,
            self.steps,
            np.array(self.path),
            float(np.linalg.norm(self.pose[:2] - self.goal)),
            self.driven_m,
            self.planning_seconds,
            self.plans,
            self.frames,
            self.goal_rgb,
            self.plan_steps,
            self.frame_steps,
            self.rejected_plans,
        )


def run_episode(
    episode: Episode,
    policy: Policy,
    world: WorldConfig,
    config: NavigationConfig,
    spacing: float,
    scene: Scene | None = None,
) -> Outcome:
    """Drive one episode with `policy`, planning again after every `execute_waypoints` steps; `spacing` is the
    data's metres per waypoint unit."""
    drive = EpisodeDrive(episode, world, config, spacing, scene)
    if hasattr(policy, "reset"):
        policy.reset(episode)
    while not drive.finished:
        frame = drive.observe()
        began = time.perf_counter()
        plan = (
            policy(frame, drive.goal_rgb, pose=drive.pose.copy())
            if getattr(policy, "privileged", False)
            else policy(frame, drive.goal_rgb)
        )
        plan = drive.add_plan(plan, drive.steps, time.perf_counter() - began)
        # The plan in the world frame, so that each waypoint driven to is seen from the pose the robot has reached;
        # a refused plan: standing still.
        targets = (
            [None] * config.execute_waypoints
            if plan is None
            else to_world(plan[: config.execute_waypoints] * spacing, drive.pose)
        )
        for target in targets:
            drive.drive_towards(target)
            if drive.finished:
                break
    return drive.outcome()


class RouteOracle:
    """The ceiling: knows the robot's pose and plans along the episode's route (the route points ahead of the
    robot's nearest one, then the goal), in waypoint units. Privileged: a robot has no such knowledge; its row is
    labelled oracle."""

    privileged = True

    def __init__(self, spacing: float, horizon: int = 8):
        self.spacing, self.horizon, self.route = spacing, horizon, None

    def reset(self, episode: Episode) -> None:
        self.route = episode.route

    def __call__(self, frame: np.ndarray, goal_rgb: np.ndarray, pose: np.ndarray) -> np.ndarray:
        nearest = int(np.argmin(np.linalg.norm(self.route - pose[:2], axis=1)))
        ahead = np.concatenate([self.route[nearest + 1 :], np.repeat(self.route[-1:], self.horizon, axis=0)])[
            : self.horizon
        ]
        return to_local(ahead, pose[:2], float(pose[2])) / self.spacing


class ConstantPolicy:
    """Plans the same waypoints whatever it sees (mean_path: the training set's mean path, the floor; zeros:
    standing still)."""

    def __init__(self, waypoints: np.ndarray):
        self.waypoints = np.asarray(waypoints, dtype=np.float64)

    def __call__(self, frame: np.ndarray, goal_rgb: np.ndarray) -> np.ndarray:
        return self.waypoints


def _bootstrap(values: np.ndarray, rng: np.random.Generator, draws: int = 1000) -> tuple[float, float]:
    if len(values) < 2:
        return float(values.mean()) if len(values) else float("nan"), float(values.mean()) if len(values) else float(
            "nan"
        )
    means = values[rng.integers(0, len(values), (draws, len(values)))].mean(axis=1)
    return float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def summarize(outcomes: list[Outcome], seed: int = 0) -> dict:
    """Per band and over all: mean and bootstrap 95 % interval of success, SPL, final distance (m), collisions; mean
    steps and planning seconds per step."""
    rng = np.random.default_rng(seed)

    def block(group: list[Outcome]) -> dict:
        result = {"episodes": len(group)}
        columns = {
            "success": [o.success for o in group],
            "spl": [o.spl for o in group],
            "final_distance_m": [o.final_distance_m for o in group],
            "collisions": [o.collided for o in group],
        }
        for name, values in columns.items():
            values = np.asarray(values, dtype=np.float64)
            low, high = _bootstrap(values, rng)
            result[name] = {"mean": float(values.mean()), "ci95": [low, high]}
        result["steps"] = float(np.mean([o.steps for o in group]))
        planning = [s for o in group for s in o.planning_seconds]
        result["planning_s_per_step"] = float(np.mean(planning)) if planning else 0.0
        return result

    bands = sorted({o.episode.band for o in outcomes})
    return {
        "all": block(outcomes),
        "bands": {str(band): block([o for o in outcomes if o.episode.band == band]) for band in bands},
    }


def path_figure(
    outcomes: dict[str, list[Outcome]], scenes: dict[int, Scene], goal_radius_m: float, margin_m: float = 1.5
) -> list[dict]:
    """The data of the report's driven-path figure: the first episode of each band, its route, the obstacles near
    it and every method's driven path (m, world frame), rounded for JSON."""
    first = next(iter(outcomes.values()), [])
    shown = {}
    for outcome in first:
        shown.setdefault(outcome.episode.band, outcome.episode.id)
    items = []
    for band, episode_id in sorted(shown.items()):
        runs = {m: next(o for o in group if o.episode.id == episode_id) for m, group in outcomes.items()}
        episode = next(iter(runs.values())).episode
        points = np.concatenate([episode.route, *[o.path[:, :2] for o in runs.values()]])
        low, high = points.min(axis=0) - margin_m, points.max(axis=0) + margin_m
        scene = scenes[episode.scene_seed]
        near = lambda p: bool(np.all((p >= low) & (p <= high)))  # noqa: E731
        circles = [
            [*np.round(c, 3).tolist(), round(float(r), 3)]
            for c, r in zip(scene.circ_c, scene.circ_r)
            if np.linalg.norm(np.clip(c, low, high) - c) < r  # the circle reaches into the window
        ]
        segments = [
            [*np.round(a, 3).tolist(), *np.round(b, 3).tolist()]
            for a, b in zip(scene.seg_a, scene.seg_b)
            if near(a) or near(b) or near((a + b) / 2)
        ]
        items.append(
            {
                "episode": episode_id,
                "band": band,
                "goal_radius_m": goal_radius_m,
                "window": [[float(low[0]), float(high[0])], [float(low[1]), float(high[1])]],
                "route": np.round(episode.route, 3).tolist(),
                "circles": circles,
                "segments": segments,
                "paths": {m: np.round(o.path[:, :2], 3).tolist() for m, o in runs.items()},
            }
        )
    return items
