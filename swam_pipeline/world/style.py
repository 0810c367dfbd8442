"""World styles as data: a named style is a JSON file in swam_pipeline/world/styles/, a drawn one a seed.

A style file holds the style's name, the dataset it stands in for (`analogue`), a description, the
JPEG quality its frames are written with and `world`: the WorldConfig values it changes (camera,
robot, obstacles, palette, fog, waypoint spacing, camera effects); every other value keeps its
default. `random:SEED` draws a style from RANDOM_RANGES, the same for the same seed.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib

import numpy as np

from swam_pipeline.errors import InputError
from swam_pipeline.world.config import WorldConfig

STYLES_DIR = pathlib.Path(__file__).parent / "styles"
STYLE_KEYS = {"name", "analogue", "description", "jpeg_quality", "world"}

# What `random:SEED` draws from (uniform unless a list, then one of it). Speeds and spacing are drawn together: the
# spacing is the mean step of the drawn speeds over 0.75, as the named styles have it.
RANDOM_RANGES = {
    "family": ["open", "hall"],
    "camera.height_m": (0.3, 1.3),
    "camera.fov_deg": (90.0, 120.0),
    "speed_max": (0.6, 3.2),  # m/s; speed_min is a quarter to a half of it
    "max_yaw_rate": (0.6, 1.5),
    "corridor_m": (0.8, 2.0),
    "post_spacing_m": (1.0, 4.0),
    "n_trees": (20, 100),
    "n_rocks": (10, 70),
    "n_walls": (2, 16),
    "n_partitions": (4, 14),
    "n_furniture": (10, 40),
    "fog_m": (15.0, 70.0),
    "ground_hue": (0.0, 1.0),
    "horizon_hue": (0.5, 0.7),
    "effects.exposure_stops": (0.0, 0.5),
    "effects.white_balance": (0.0, 0.1),
    "effects.noise": (0.0, 5.0),
    "effects.exposure_time_s": (0.0, 0.02),
    "effects.pitch_deg": (0.0, 3.0),
    "effects.roll_deg": (0.0, 3.0),
    "jpeg_quality": (70, 95),
}


@dataclasses.dataclass(frozen=True)
class Style:
    name: str
    world: WorldConfig
    jpeg_quality: int = 95
    analogue: str = ""
    description: str = ""


def named_styles() -> list[str]:
    return sorted(p.stem for p in STYLES_DIR.glob("*.json"))


def world_from_dict(values: dict, base: WorldConfig | None = None) -> WorldConfig:
    """A WorldConfig from a dict of its fields (a style's `world`, or world.json's): camera and effects nested,
    lists as tuples; the fields not given keep `base`'s values."""
    base = base or WorldConfig()
    fields = {f.name: f for f in dataclasses.fields(WorldConfig)}
    unknown = sorted(set(values) - set(fields))
    if unknown:
        raise ValueError(f"unknown world settings {', '.join(unknown)}")
    values = dict(values)
    if "camera" in values:
        values["camera"] = dataclasses.replace(base.camera, **values["camera"])
    if "effects" in values:
        values["effects"] = dataclasses.replace(base.effects, **values["effects"])
    for name, value in values.items():
        if isinstance(value, list):
            values[name] = tuple(value)
    return dataclasses.replace(base, **values)


def style_from_dict(document: dict, where: str) -> Style:
    unknown = sorted(set(document) - STYLE_KEYS)
    if unknown or "name" not in document:
        raise InputError(where, f"not a style: {'unknown keys ' + ', '.join(unknown) if unknown else 'no name'}")
    name = str(document["name"])
    if not name.isidentifier():
        raise InputError(where, f"style name {name!r}: letters, digits and underscores (it names the trajectories)")
    try:
        world = world_from_dict({**document.get("world", {}), "style": name})
    except (TypeError, ValueError) as error:
        raise InputError(where, str(error)) from None
    return Style(
        name,
        world,
        int(document.get("jpeg_quality", 95)),
        str(document.get("analogue", "")),
        str(document.get("description", "")),
    )


def random_style(seed: int) -> dict:
    """A style document drawn from RANDOM_RANGES, the same for the same seed."""
    rng = np.random.default_rng([int(seed), 0x57E1])
    draw = {}
    for key, choices in RANDOM_RANGES.items():
        if isinstance(choices, list):
            draw[key] = choices[int(rng.integers(len(choices)))]
        elif isinstance(choices[0], int):
            draw[key] = int(rng.integers(choices[0], choices[1] + 1))
        else:
            draw[key] = round(float(rng.uniform(*choices)), 3)
    speed_max = draw.pop("speed_max")
    speed_min = round(speed_max * float(rng.uniform(0.25, 0.5)), 3)
    world: dict = {"speed_min": speed_min, "speed_max": speed_max, "family": draw.pop("family")}
    world["waypoint_spacing_m"] = round((speed_min + speed_max) / 2 / 4.0 / 0.75, 3)
    hue = draw.pop("ground_hue")
    world["ground_hues"] = [round((hue + d) % 1.0, 3) for d in (0.0, 0.04, -0.04)]
    jpeg_quality = draw.pop("jpeg_quality")
    for key, value in draw.items():
        group, _, field = key.partition(".")
        if field:
            world.setdefault(group, {})[field] = value
        else:
            world[group] = value
    return {
        "name": f"random{int(seed)}",
        "analogue": "none: drawn from the documented ranges (swam_pipeline/world/style.py RANDOM_RANGES)",
        "description": f"a style drawn with seed {int(seed)}",
        "jpeg_quality": jpeg_quality,
        "world": world,
    }


def load_style(spec: str) -> Style:
    """A named style, `random:SEED` or the path of a style file."""
    if spec.startswith("random:"):
        seed = spec.partition(":")[2]
        if not (seed.isascii() and seed.isdigit()):
            raise InputError(f"--style {spec}", "expected random:SEED with a non-negative integer seed")
        return style_from_dict(random_style(int(seed)), spec)
    path = STYLES_DIR / f"{spec}.json" if spec in named_styles() else pathlib.Path(spec)
    if not path.is_file():
        raise InputError(
            f"--style {spec}", f"no such style: one of {', '.join(named_styles())}, random:SEED or a style file"
        )
    try:
        document = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as error:
        raise InputError(path, f"not a style file ({error})") from None
    if not isinstance(document, dict):
        raise InputError(path, "not a style file (expected a JSON object)")
    return style_from_dict(document, str(path))
