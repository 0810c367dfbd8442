import numpy as np
import pytest

from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.depth import inverse_depth, load_backend, normalize_inverse_depth
from swam_pipeline.errors import MissingResourceError
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.messages import decode_image, depth_array
from swam_pipeline.world.layout import write_world

from conftest import small_world

SMALL = small_world(test_trajectories=2, queries=4, height=24)


@pytest.fixture(scope="module")
def decoded_run(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("depth")
    root = write_world(tmp / "synthetic", SMALL, workers=1)
    assert main(["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(tmp / "run")]) == 0
    return tmp / "run"


def test_normalisation_orders_near_to_far():
    depth = np.array([[0.5, 1.0, 2.0, 4.0, 8.0, np.inf]] * 3, np.float32)
    np.testing.assert_array_equal(inverse_depth(depth)[0, -1], 0.0)
    normalized = normalize_inverse_depth(inverse_depth(depth))
    assert normalized.min() >= -1 and normalized.max() <= 1
    assert np.all(np.diff(normalized[0]) <= 0) and normalized[0, 0] == 1.0 and normalized[0, -1] == -1.0
    # Per frame: a frame scaled by a constant normalises the same (relative depth backends).
    np.testing.assert_allclose(normalize_inverse_depth(inverse_depth(depth * 3)), normalized, atol=1e-6)


def test_dataset_backend_end_to_end(decoded_run, mcapcheck):
    assert main(["depth", "--run-dir", str(decoded_run), "--backend", "dataset"]) == 0
    output = decoded_run / "02_depth.mcap"
    depth = ChannelReader(output)
    assert depth.metadata("swam.depth")["backend"] == "dataset"
    decoded = ChannelReader(decoded_run / "01_decoded.mcap")
    true = {r.log_time_ns: depth_array(r.message) for r in decoded.messages([channels.CAMERA_DEPTH.topic])}
    labelled = {r.log_time_ns: depth_array(r.message) for r in depth.messages([channels.DEPTH_IMAGE.topic])}
    previews = list(depth.messages([channels.DEPTH_PREVIEW.topic]))
    assert set(labelled) == set(true) and len(previews) == len(true) == 5 * 12
    for time_ns, value in labelled.items():
        np.testing.assert_array_equal(value, normalize_inverse_depth(inverse_depth(true[time_ns])))
    assert decode_image(previews[0].message.data).shape == (24, 32, 3)
    mcapcheck(output)


def test_shards_union_equals_a_single_run(decoded_run, tmp_path):
    assert main(["depth", "--run-dir", str(decoded_run), "--backend", "dataset", "--force"]) == 0
    single = {
        r.log_time_ns: depth_array(r.message).copy()
        for r in ChannelReader(decoded_run / "02_depth.mcap").messages([channels.DEPTH_IMAGE.topic])
    }
    for k in range(2):
        assert main(["depth", "--run-dir", str(decoded_run), "--backend", "dataset", "--shard", f"{k}/2"]) == 0
    assert not (decoded_run / "02_depth.mcap").exists()  # superseded by the parts
    parts = ChannelReader(decoded_run / "02_depth.mcap")
    assert len(parts.paths) == 2
    merged = {r.log_time_ns: depth_array(r.message) for r in parts.messages([channels.DEPTH_IMAGE.topic])}
    assert merged.keys() == single.keys()
    assert all(np.array_equal(merged[t], single[t]) for t in single)
    times = [r.log_time_ns for r in parts.messages([channels.DEPTH_IMAGE.topic])]
    assert times == sorted(times)
    assert main(["depth", "--run-dir", str(decoded_run), "--backend", "dataset"]) == 0  # back to one file
    assert [p.name for p in ChannelReader(decoded_run / "02_depth.mcap").paths] == ["02_depth.mcap"]


def test_transformers_backend_loads_a_local_folder(decoded_run, tmp_path):
    torch = pytest.importorskip("torch")
    transformers = pytest.importorskip("transformers")
    torch.manual_seed(0)
    backbone = transformers.Dinov2Config(
        hidden_size=32,
        num_hidden_layers=4,
        num_attention_heads=2,
        intermediate_size=64,
        image_size=28,
        patch_size=14,
        out_features=["stage1", "stage2", "stage3", "stage4"],
        reshape_hidden_states=False,
    )
    config = transformers.DepthAnythingConfig(
        backbone_config=backbone,
        reassemble_hidden_size=32,
        neck_hidden_sizes=[8, 16, 32, 32],
        fusion_hidden_size=16,
        head_hidden_size=8,
    )
    weights = tmp_path / "dav2"
    transformers.DepthAnythingForDepthEstimation(config).save_pretrained(weights)
    transformers.DPTImageProcessor(
        size={"height": 28, "width": 28}, keep_aspect_ratio=False, ensure_multiple_of=14
    ).save_pretrained(weights)

    backend = load_backend("depth-anything-v2", weights)
    rgb = np.random.default_rng(0).integers(0, 255, (3, 24, 32, 3), dtype=np.uint8)
    raw = backend.predict(rgb)
    assert raw.shape == (3, 24, 32) and np.isfinite(raw).all()
    estimated = backend.estimate(rgb)
    assert estimated.min() >= -1 and estimated.max() <= 1
    assert (
        main(
            [
                "depth",
                "--run-dir",
                str(decoded_run),
                "--backend",
                "depth-anything-v2",
                "--weights",
                str(weights),
                "--force",
                "--batch-size",
                "7",
            ]
        )
        == 0
    )
    reader = ChannelReader(decoded_run / "02_depth.mcap")
    assert reader.metadata("swam.depth")["backend"] == "depth-anything-v2"
    assert reader.topics()["/depth/image"] == 5 * 12


@pytest.mark.parametrize("backend", ["depth-anything-3", "depth-anything-v2"])
def test_missing_weights_name_what_and_where(tmp_path, backend):
    with pytest.raises(MissingResourceError, match=f"{backend}: no weights at .*nowhere: download .*--weights DIR"):
        load_backend(backend, tmp_path / "nowhere")


def test_missing_weights_through_the_stage_leave_no_output(decoded_run, tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "01_decoded.mcap").write_bytes((decoded_run / "01_decoded.mcap").read_bytes())
    assert main(["depth", "--run-dir", str(run), "--backend", "depth-anything-3"]) == 2
    err = capsys.readouterr().err
    assert "error: depth-anything-3: no weights at models/depth-anything-3" in err
    assert sorted(p.name for p in run.iterdir()) == ["01_decoded.mcap"]


def test_dataset_backend_without_shipped_depth_is_an_error(tmp_path, capsys):
    from conftest import make_gnm_dataset

    root = make_gnm_dataset(tmp_path / "recon")
    assert main(["decode", "--data", "recon", "--data-dir", str(root), "--run-dir", str(tmp_path / "run")]) == 0
    assert main(["depth", "--run-dir", str(tmp_path / "run"), "--backend", "dataset"]) == 2
    assert "the dataset ships no depth" in capsys.readouterr().err


def test_learned_depth_sees_rgb_only(tmp_path):
    """The learned backend labels frames from RGB alone: the same labels whether or not the dataset ships depth."""
    import shutil

    root = write_world(tmp_path / "synthetic", SMALL, workers=1)
    with_depth = tmp_path / "with_depth"
    assert main(["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(with_depth)]) == 0
    assert main(["fit-depth", "--run-dir", str(with_depth), "--preset", "micro"]) == 0
    report = __import__("json").loads((with_depth / "depth_model" / "fit_report.json").read_text())
    assert report["val"]["frames"] > 0 and 0 <= report["val"]["delta1"] <= 1 and report["parameters"] > 0
    without = tmp_path / "synthetic_no_depth"
    shutil.copytree(root, without)
    for folder in without.glob("*/depth"):
        shutil.rmtree(folder)
    no_depth = tmp_path / "no_depth"
    assert main(["decode", "--data", "synthetic", "--data-dir", str(without), "--run-dir", str(no_depth)]) == 0
    assert "/camera/depth" not in ChannelReader(no_depth / "01_decoded.mcap").topics()
    weights = ["--backend", "learned", "--weights", str(with_depth / "depth_model")]
    for run in (with_depth, no_depth):
        assert main(["depth", "--run-dir", str(run), *weights]) == 0
    labels = [
        [depth_array(r.message) for r in ChannelReader(run / "02_depth.mcap").messages([channels.DEPTH_IMAGE.topic])]
        for run in (with_depth, no_depth)
    ]
    assert len(labels[0]) == len(labels[1]) > 0
    for first, second in zip(*labels):
        np.testing.assert_array_equal(first, second)
    # fit-depth needs the dataset's own depth, and says so.
    assert main(["fit-depth", "--run-dir", str(no_depth), "--preset", "micro"]) == 2


def test_the_depth_preview_is_opencvs_inferno_colour_map():
    import cv2

    from swam_pipeline.depth import colorize

    depth = np.random.default_rng(0).uniform(-1.2, 1.2, (24, 32)).astype(np.float32)
    grey = np.clip((depth + 1.0) * 127.5, 0, 255).astype(np.uint8)
    expected = cv2.cvtColor(cv2.applyColorMap(grey, cv2.COLORMAP_INFERNO), cv2.COLOR_BGR2RGB)
    np.testing.assert_array_equal(colorize(depth), expected)
