"""World styles as data: the named style files, styles drawn from a seed, camera effects, spacing per style."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from swam_pipeline.datasets.specs import KNOWN_DATASETS
from swam_pipeline.errors import InputError
from swam_pipeline.world import CameraConfig, CameraEffects, WorldConfig, generate_trajectory
from swam_pipeline.world.effects import apply_effects
from swam_pipeline.world.style import STYLES_DIR, Style, load_style, named_styles

SMALL_CAMERA = {"width": 32, "height": 24}
# The dataset each named style stands in for (README "Datasets"), whose waypoint spacing it takes.
ANALOGUES = {
    "outdoor": "recon",
    "sidewalk": "scand",
    "offroad": "tartan_drive",
    "indoor": "sacson",
    "corridor": "go_stanford",
}


def style_document(style: Style) -> dict:
    """A style as its file would hold it: only what differs from the defaults."""
    defaults = dataclasses.asdict(WorldConfig())
    world = {}
    for key, value in dataclasses.asdict(style.world).items():
        if key == "style":
            continue
        if isinstance(value, dict):
            changed = {k: v for k, v in value.items() if defaults[key][k] != v}
            if changed:
                world[key] = changed
        elif defaults[key] != value:
            world[key] = list(value) if isinstance(value, tuple) else value
    return {
        "name": style.name,
        "analogue": style.analogue,
        "description": style.description,
        "jpeg_quality": style.jpeg_quality,
        "world": world,
    }


def small(world: WorldConfig) -> WorldConfig:
    return dataclasses.replace(
        world, frames_per_trajectory=10, camera=dataclasses.replace(world.camera, **SMALL_CAMERA)
    )


def test_five_named_styles_each_with_its_datasets_spacing():
    assert set(named_styles()) == set(ANALOGUES)
    for name, dataset in ANALOGUES.items():
        style = load_style(name)
        assert style.name == name == style.world.style and style.analogue and style.description
        assert style.world.waypoint_spacing_m == pytest.approx(KNOWN_DATASETS[dataset].metric_waypoint_spacing)
        # the file holds only what differs from the defaults, and reads back to the same style
        document = json.loads((STYLES_DIR / f"{name}.json").read_text())
        assert load_style(str(STYLES_DIR / f"{name}.json")) == style
        assert style_document(style)["world"] == {k: v for k, v in document["world"].items() if k != "family"} | (
            {"family": document["world"]["family"]} if "family" in document["world"] else {}
        )
    # the first two styles are the worlds written before styles were data
    assert load_style("outdoor").world == WorldConfig()
    assert dataclasses.replace(load_style("indoor").world, waypoint_spacing_m=0.25) == WorldConfig(style="indoor")


@pytest.mark.parametrize("name", ["sidewalk", "offroad", "corridor"])
def test_every_new_style_renders_deterministically_and_looks_unlike_the_default(name):
    world = small(load_style(name).world)
    trajectory, rgb, depth = generate_trajectory(5, world)
    again = generate_trajectory(5, world)
    np.testing.assert_array_equal(rgb, again[1])
    np.testing.assert_array_equal(depth, again[2])
    assert rgb.shape == (10, 24, 32, 3) and np.isfinite(trajectory.position).all()
    # the robot drives about the style's spacing per step (NWM normalises by it)
    step = np.linalg.norm(np.diff(trajectory.position, axis=0), axis=1).mean()
    assert 0.4 < step / world.waypoint_spacing_m < 1.3
    _, default_rgb, _ = generate_trajectory(5, small(WorldConfig()))
    assert np.abs(rgb.astype(int) - default_rgb.astype(int)).mean() > 10


def test_a_drawn_style_is_the_same_for_its_seed_and_another_for_another_seed():
    first, again, other = load_style("random:7"), load_style("random:7"), load_style("random:8")
    assert first == again and first.world != other.world and first.name == "random7"
    a = generate_trajectory(2, small(first.world))
    b = generate_trajectory(2, small(again.world))
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[2], b[2])


def test_camera_effects_change_colours_and_move_depth_with_the_image():
    world = small(WorldConfig())
    trajectory, rgb, depth = generate_trajectory(4, world)
    focal = 0.5 * 32 / np.tan(np.deg2rad(55))
    same = apply_effects(rgb, depth, trajectory.yaw, CameraEffects(), focal, 4.0, 4)
    assert same[0] is rgb and same[1] is depth
    colours = CameraEffects(exposure_stops=0.5, white_balance=0.1, noise=3.0, exposure_time_s=0.02)
    noisy_rgb, noisy_depth = apply_effects(rgb, depth, trajectory.yaw, colours, focal, 4.0, 4)
    np.testing.assert_array_equal(noisy_depth, depth)  # colour effects leave the geometry alone
    assert noisy_rgb.dtype == np.uint8 and np.abs(noisy_rgb.astype(int) - rgb.astype(int)).mean() > 2
    tilted_rgb, tilted_depth = apply_effects(rgb, depth, trajectory.yaw, CameraEffects(pitch_deg=4.0), focal, 4.0, 4)
    # the horizon (first ground row of the centre column) moves by the same rows in the image and the depth
    for k in range(len(rgb)):
        before = int(np.argmax(np.isfinite(depth[k, :, 16])))
        after = int(np.argmax(np.isfinite(tilted_depth[k, :, 16])))
        assert abs(after - before) <= 4
    assert not np.array_equal(tilted_depth, depth)


def test_a_style_file_with_an_unknown_setting_or_a_missing_style_is_refused_by_name(tmp_path):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"name": "mine", "world": {"camera": {"height_m": 0.8}, "trees": 3}}))
    with pytest.raises(InputError, match="mine.json: unknown world settings trees"):
        load_style(str(path))
    with pytest.raises(InputError, match="no such style: one of corridor, indoor, offroad, outdoor, sidewalk"):
        load_style("moon")
    with pytest.raises(InputError, match="random:SEED"):
        load_style("random:x")
    path.write_text(json.dumps({"name": "mine", "world": {"camera": {"height_m": 0.8}}}))
    assert load_style(str(path)).world.camera == CameraConfig(height_m=0.8)


@pytest.mark.parametrize(
    "world, named",
    [
        ({"camera": {"fov_deg": 0}}, "camera.fov_deg 0: expected a number in \\[1.0, 179.0\\]"),
        ({"waypoint_spacing_m": float("inf")}, "waypoint_spacing_m inf"),
        ({"n_trees": 1e9}, "n_trees 1000000000.0: expected an integer"),
        ({"rate_hz": 0}, "rate_hz 0"),
        ({"effects": {"noise": -1}}, "effects.noise -1"),
        ({"ground_hues": [0.2, float("nan")]}, "ground_hues"),
        ({"speed_min": 2.0, "speed_max": 1.0}, "speed_min 2.0 above speed_max 1.0"),
    ],
)
def test_a_style_setting_out_of_its_range_is_refused_naming_the_file_and_the_setting(tmp_path, world, named):
    path = tmp_path / "mine.json"
    path.write_text(json.dumps({"name": "mine", "world": world}))
    with pytest.raises(InputError, match=f"mine.json: {named}"):
        load_style(str(path))


def test_a_drawn_style_with_a_seed_that_is_no_ascii_number_is_refused():
    with pytest.raises(InputError, match="random:SEED"):
        load_style("random:\u00b2")


def test_a_world_manifest_or_camera_file_with_a_setting_out_of_range_is_refused(tmp_path):
    from stages.cli import main
    from swam_pipeline.datasets.gnm import GnmDataset
    from swam_pipeline.datasets.specs import dataset_spec
    from swam_pipeline.world.layout import read_manifest

    assert main(["world", "--preset", "micro", "--out", str(tmp_path / "world")]) == 0
    manifest = json.loads((tmp_path / "world" / "world.json").read_text())
    manifest["config"]["world"]["camera"]["fov_deg"] = 0
    (tmp_path / "world" / "world.json").write_text(json.dumps(manifest))
    with pytest.raises(InputError, match="world.json: .*a setting out of its range: camera.fov_deg 0"):
        read_manifest(tmp_path / "world")
    camera = json.loads((tmp_path / "world" / "camera.json").read_text())
    (tmp_path / "world" / "camera.json").write_text(json.dumps({**camera, "fx": float("nan")}))
    with pytest.raises(InputError, match="camera.json fx: expected a finite positive number"):
        GnmDataset(dataset_spec("synthetic"), tmp_path / "world").camera_intrinsics()


def test_world_stage_writes_the_style_and_decode_takes_its_spacing(tmp_path):
    from stages.cli import main
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.world.layout import read_manifest

    out, run = tmp_path / "sidewalk", tmp_path / "run"
    argv = ["world", "--preset", "micro", "--style", "sidewalk", "--size", "32x24", "--out", str(out)]
    assert main([*argv, "--workers", "1"]) == 0
    manifest = read_manifest(out)
    assert manifest.world.style == "sidewalk" and manifest.jpeg_quality == 90 and (out / "sidewalk_00000").is_dir()
    assert main(["decode", "--data", "synthetic", "--data-dir", str(out), "--run-dir", str(run)]) == 0
    episode = next(iter(ChannelReader(run / "01_decoded.mcap").messages(["/episode"]))).message
    assert episode.metric_waypoint_spacing == pytest.approx(0.38)
    # a manifest written before a setting existed still counts as written with its default
    saved = json.loads((out / "world.json").read_text())
    for added in ("tree_height_m", "ceiling_m", "horizon_hue"):  # settings the style leaves at their defaults
        del saved["config"]["world"][added]
    (out / "world.json").write_text(json.dumps(saved))
    assert read_manifest(out) == manifest


def test_several_styles_decode_into_one_run_each_with_its_spacing(tmp_path, capsys):
    from stages.cli import main
    from swam_pipeline.mcap_io import ChannelReader

    folders = {}
    for name in ("outdoor", "offroad"):
        folders[name] = tmp_path / name
        argv = ["world", "--preset", "micro", "--style", name, "--size", "32x24", "--out", str(folders[name])]
        assert main([*argv, "--train", "3", "--test", "2", "--queries", "2", "--workers", "1"]) == 0
    run = tmp_path / "run"
    sources = [f"--data-dir={folder}" for folder in folders.values()]
    assert main(["decode", "--data", "synthetic", *sources, "--run-dir", str(run)]) == 0
    reader = ChannelReader(run / "01_decoded.mcap")
    episodes = [r.message for r in reader.messages(["/episode"])]
    spacing = {e.name.partition("_")[0]: e.metric_waypoint_spacing for e in episodes}
    assert spacing == pytest.approx({"outdoor": 0.25, "offroad": 0.72}) and len(episodes) == 10
    queries = {(r.message.split, r.message.episode.partition("_")[0]) for r in reader.messages(["/segments"])}
    assert {("test", "outdoor"), ("test", "offroad"), ("train", "offroad")} <= queries
    from stages.run_description import dataset_mix, world_styles  # the report states the mix

    assert world_styles(reader) == ["outdoor", "offroad"]

    mix = {m["metric_waypoint_spacing"]: m["trajectories"] for m in dataset_mix(episodes)}
    assert set(mix) == {0.25, 0.72} and sum(mix[0.72].values()) == 5
    assert dataset_mix([e for e in episodes if e.name.startswith("outdoor")]) is None
    # Closed loop on the mixed run: each world's test scenes, driven with its own spacing.
    import json

    navigate = ["navigate", "--run-dir", str(run), *sources, "--methods", "oracle", "--bands", "4"]
    assert main([*navigate, "--episodes-per-band", "2", "--no-frames"]) == 0
    document = json.loads((run / "navigate.json").read_text())
    assert sorted({e["episode"].rpartition("-b")[0] for e in document["episodes"]}) == ["offroad-test", "outdoor-test"]
    assert document["metric_waypoint_spacing"] == pytest.approx([0.25, 0.72])
    assert document["methods"]["oracle"]["all"]["success"]["mean"] >= 0.75
    # the same trajectory names twice cannot be told apart in one run
    assert main(["decode", "--data", "synthetic", sources[0], sources[0], "--run-dir", str(tmp_path / "twice")]) == 2
    error = capsys.readouterr().err.strip().splitlines()[-1]
    assert "trajectory outdoor_00000 is also in" in error and "distinct trajectory names" in error
