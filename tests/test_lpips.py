"""LPIPS from local weight files: parity with the lpips package, and the errors for missing or wrong files."""

import swam_pipeline  # noqa: F401

import importlib.util
import sys
import types

import numpy as np
import pytest
import torch
from torch import nn

from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.lpips import ALEXNET_FILE, CHANNELS, CONV_INDICES, LINEAR_FILE, LPIPS, load_lpips

CONV_SHAPES = [(64, 3, 11, 11), (192, 64, 5, 5), (384, 192, 3, 3), (256, 384, 3, 3), (256, 256, 3, 3)]


def alexnet_features() -> nn.Sequential:
    """torchvision's AlexNet `features`, layer for layer."""
    return nn.Sequential(
        nn.Conv2d(3, 64, 11, 4, 2),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(3, 2),
        nn.Conv2d(64, 192, 5, padding=2),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(3, 2),
        nn.Conv2d(192, 384, 3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(384, 256, 3, padding=1),
        nn.ReLU(inplace=True),
        nn.Conv2d(256, 256, 3, padding=1),
        nn.ReLU(inplace=True),
        nn.MaxPool2d(3, 2),
    )


def write_weights(folder, heads: dict | None = None, seed: int = 0):
    """A random AlexNet trunk in torchvision's state-dict layout, and lpips' head layout (random unless `heads`)."""
    generator = torch.Generator().manual_seed(seed)
    trunk = {}
    for index, shape in zip(CONV_INDICES, CONV_SHAPES):
        trunk[f"features.{index}.weight"] = torch.randn(shape, generator=generator) * 0.05
        trunk[f"features.{index}.bias"] = torch.randn(shape[:1], generator=generator) * 0.05
    heads = heads or {
        f"lin{k}.model.1.weight": torch.rand((1, c, 1, 1), generator=generator) for k, c in enumerate(CHANNELS)
    }
    folder.mkdir(parents=True, exist_ok=True)
    torch.save(trunk, folder / ALEXNET_FILE)
    torch.save(heads, folder / LINEAR_FILE)
    return trunk


def test_equals_the_lpips_package(tmp_path, monkeypatch):
    spec = importlib.util.find_spec("lpips")
    if spec is None:
        pytest.skip("the lpips package is not installed (make setup installs it without torchvision)")
    folder = tmp_path / "weights"
    # The package's own v0.1 heads (real trained weights); the trunk is random, the same in both.
    heads = torch.load(
        f"{spec.submodule_search_locations[0]}/weights/v0.1/alex.pth", map_location="cpu", weights_only=True
    )
    trunk = write_weights(folder, heads)

    # lpips builds its trunk with torchvision.models.alexnet; torchvision is stood in for by the same layers holding
    # `trunk`.
    def alexnet(**_):
        model = nn.Module()
        model.features = alexnet_features()
        model.features.load_state_dict({key[len("features.") :]: value for key, value in trunk.items()})
        return model

    models = types.SimpleNamespace(
        alexnet=alexnet,
        vgg16=None,
        squeezenet1_1=None,
        resnet18=None,
        resnet34=None,
        resnet50=None,
        resnet101=None,
        resnet152=None,
    )
    monkeypatch.setitem(sys.modules, "torchvision", types.SimpleNamespace(models=models))
    for name in [m for m in sys.modules if m == "lpips" or m.startswith("lpips.")]:
        monkeypatch.delitem(sys.modules, name)
    import lpips

    reference = lpips.LPIPS(net="alex", version="0.1", verbose=False)
    ours = LPIPS.from_folder(folder)
    generator = torch.Generator().manual_seed(1)
    for size in (64, 32):
        first, second = (
            torch.rand((3, 3, size, size), generator=generator) * 2 - 1,
            torch.rand((3, 3, size, size), generator=generator) * 2 - 1,
        )
        with torch.no_grad():
            torch.testing.assert_close(ours(first, second), reference(first, second).flatten(), rtol=1e-5, atol=1e-6)


def test_distances_of_frames_and_depth(tmp_path):
    write_weights(tmp_path)
    metric = LPIPS.from_folder(tmp_path)
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (2, 64, 64, 3), dtype=np.uint8)
    assert np.allclose(metric.rgb_distance(rgb, rgb), 0.0)
    assert (metric.rgb_distance(rgb, rgb[::-1]) > 0).all()
    depth = rng.uniform(-1, 1, (2, 64, 64)).astype(np.float32)
    assert np.allclose(metric.depth_distance(depth, depth), 0.0) and (metric.depth_distance(depth, -depth) > 0).all()


def test_missing_and_wrong_weights(tmp_path):
    model, note = load_lpips(None)
    assert model is None and "null" in note and ALEXNET_FILE in note
    with pytest.raises(MissingResourceError, match=f"{ALEXNET_FILE}.*{LINEAR_FILE}.*{tmp_path}"):
        LPIPS.from_folder(tmp_path)
    torch.save({"something": torch.zeros(1)}, tmp_path / ALEXNET_FILE)
    torch.save({"else": torch.zeros(1)}, tmp_path / LINEAR_FILE)
    with pytest.raises(InputError, match="not the LPIPS AlexNet weights"):
        LPIPS.from_folder(tmp_path)
