"""Every tensor that reaches a model is on the model's device.

On a CPU-only machine the models go to torch's "meta" device, a device that is not the CPU: any tensor a training
loop leaves on the CPU then reaches the model and fails this test just as it would fail on a GPU. With CUDA present
the same tests run on it (`pytest -m gpu`), beside whole micro stages on cuda.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from conftest import micro_run, random_latent_segments, small_world
from stages.cli import main
from swam_pipeline.baselines import condition_regressor, training as baseline_training
from swam_pipeline.baselines.data import PlanningSet
from swam_pipeline.baselines.gnm import GNM_PRESETS, GNMPolicy, train_gnm
from swam_pipeline.baselines.nomad import NOMAD_PRESETS, NoMaDPolicy, train_nomad
from swam_pipeline.model.training import TRAIN_PRESETS, WORLD_MODEL_PRESETS, action_statistics, build_model, train

CUDA = pytest.param(
    "cuda",
    marks=[pytest.mark.gpu, pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")],
)
DEVICES = ["meta", CUDA]


class _Reached(Exception):
    """The step got as far as the gradient: everything before it ran on the device."""


def _tensors(value):
    if isinstance(value, torch.Tensor):
        yield value
    elif isinstance(value, (list, tuple)):
        for item in value:
            yield from _tensors(item)
    elif isinstance(value, dict):
        for item in value.values():
            yield from _tensors(item)


def _watch(model: torch.nn.Module, device: str) -> list[str]:
    """Records every module call that receives a tensor on another device."""
    wrong: list[str] = []

    def check(module, args, kwargs):
        for tensor in _tensors([args, kwargs]):
            if tensor.device.type != device:
                wrong.append(f"{type(module).__name__} got a tensor on {tensor.device}")

    for module in model.modules():
        module.register_forward_pre_hook(check, with_kwargs=True)
    return wrong


def _stop_at_the_gradient(monkeypatch, module, name: str = "take_step"):
    def reached(*args, **kwargs):
        raise _Reached

    monkeypatch.setattr(module, name, reached)


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("world_model", [False, True], ids=["swam", "world_model"])
def test_a_training_step_feeds_the_model_on_its_device(device, world_model, tmp_path, monkeypatch):
    import dataclasses

    presets = WORLD_MODEL_PRESETS if world_model else TRAIN_PRESETS
    config = dataclasses.replace(presets["micro"], steps=2, budget_s=0.0)
    data = random_latent_segments()
    model = build_model(config, 4, None, action_statistics(data)).to(device)
    wrong = _watch(model, device)
    if device == "meta":  # nothing on the meta device has values: stop once the loss is backpropagated
        _stop_at_the_gradient(monkeypatch, torch.nn.utils, "clip_grad_norm_")
        with pytest.raises(_Reached):
            train(model, data, config, tmp_path / "ckpt", resume=False)
    else:
        train(model, data, config, tmp_path / "ckpt", resume=False)
        assert all(torch.isfinite(p).all() for p in model.parameters())
    assert not wrong, wrong[:3]


def _planning_set(size: int = 32, segments: int = 12) -> PlanningSet:
    rng = np.random.default_rng(0)
    return PlanningSet(
        ids=[f"s{i}" for i in range(segments)],
        start_ns=np.arange(segments),
        frames=rng.integers(0, 256, (2 * segments, size, size, 3), dtype=np.uint8),
        start_rows=np.arange(segments),
        goal_rows=np.arange(segments, 2 * segments),
        waypoints=np.cumsum(rng.uniform(0.5, 1.0, (segments, 8, 2)), axis=1),
        spacing=np.full(segments, 0.25),
    )


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("method", ["gnm", "nomad"])
def test_a_baseline_training_step_feeds_the_model_on_its_device(device, method, monkeypatch):
    import dataclasses

    policy, presets, train_policy = {
        "gnm": (GNMPolicy, GNM_PRESETS, train_gnm),
        "nomad": (NoMaDPolicy, NOMAD_PRESETS, train_nomad),
    }[method]
    kwargs, config = presets["micro"]
    model = policy(**kwargs).to(device)
    wrong = _watch(model, device)
    data = _planning_set()
    config = dataclasses.replace(config, steps=2, val_every=1)
    if device == "meta":
        _stop_at_the_gradient(monkeypatch, baseline_training)
        with pytest.raises(_Reached):
            train_policy(model, data, config, val=data)
    else:
        train_policy(model, data, config, val=data)
        planned = model.plan(data.frames[:2], data.frames[2:4])
        assert planned.shape == (2, 8, 2) and np.isfinite(planned).all()
    assert not wrong, wrong[:3]


@pytest.mark.parametrize("device", DEVICES)
def test_the_condition_regressor_trains_on_its_device(device, monkeypatch):
    import dataclasses

    data = random_latent_segments()
    config = dataclasses.replace(TRAIN_PRESETS["micro"], steps=2, budget_s=0.0)
    if device == "meta":
        original = condition_regressor.ConditionRegressor.from_preset

        def watched(*args, **kwargs):
            model = original(*args, **kwargs)
            watched.wrong = _watch(model, device)
            return model

        monkeypatch.setattr(condition_regressor.ConditionRegressor, "from_preset", watched)
        _stop_at_the_gradient(monkeypatch, condition_regressor)
        with pytest.raises(_Reached):
            condition_regressor.train_condition_regressor(data, data, "micro", config, device=device)
        assert not watched.wrong, watched.wrong[:3]
    else:
        model, _ = condition_regressor.train_condition_regressor(data, data, "micro", config, device=device)
        assert np.isfinite(model.plan(data.batch(torch.tensor([0, 1]), device))).all()


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
@pytest.mark.parametrize("stage", ["train", "denoise", "baselines", "score", "latents", "live"])
def test_an_unreachable_device_is_refused_in_one_line(stage, tmp_path, capsys):
    with pytest.raises(SystemExit) as stopped:
        main([stage, "--run-dir", str(tmp_path), "--device", "cuda"])
    assert stopped.value.code == 2
    message = capsys.readouterr().err.strip().splitlines()[-1]
    assert "--device" in message and "sees no CUDA device" in message


SMALL = small_world()


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_the_micro_pipeline_runs_on_cuda(tmp_path):
    """latents, train (SWAM and the world model), denoise, refine, baselines and score with --device cuda."""
    cuda = ["--device", "cuda"]
    run = micro_run(tmp_path, SMALL, "refine", {name: cuda for name in ("latents", "train", "denoise", "refine")})
    micro = ["--preset", "micro", "--steps", "3"]
    assert main(["train", "--run-dir", str(run), *micro, "--world-model", *cuda]) == 0
    assert main(["baselines", "--run-dir", str(run), *micro, "--seeds", "1", "--sequential-timing", "1", *cuda]) == 0
    assert main(["score", "--run-dir", str(run), *cuda]) == 0
    assert (run / "scores.json").is_file()


def test_the_paper_scale_check_runs_its_steps_on_a_micro_backbone(tmp_path):
    import subprocess
    import sys

    from conftest import ROOT

    command = [sys.executable, "scripts/gpu_paper_scale.py", "--device", "cpu", "--backbone", "micro"]
    result = subprocess.run(
        [*command, "--out", str(tmp_path), "--repeats", "1"], cwd=ROOT, capture_output=True, text=True, timeout=300
    )
    assert result.returncode == 0, result.stderr[-3000:]
    checks = [line for line in result.stdout.splitlines() if line.startswith("CHECK ")]
    trained = [line for line in checks if line.startswith("CHECK train ")]
    assert len(trained) == 3 and all("loss=" in line and "grad_norm=" in line for line in trained)
    planned = [line for line in checks if line.startswith("CHECK plan ")]
    assert len(planned) == 6 and all("sampler=CogVideoXDDIMScheduler" in line for line in planned)
    assert "horizon=64 precision=bf16" in planned[-1]
    assert (tmp_path / "paper_scale_ckpt" / "model" / "config.json").is_file()


@pytest.mark.skipif(torch.cuda.is_available(), reason="this machine has CUDA")
def test_the_gpu_check_stops_at_its_first_failing_step(tmp_path):
    import os
    import subprocess
    import sys

    from conftest import ROOT

    environment = {**os.environ, "OUT": str(tmp_path), "PY": sys.executable}
    result = subprocess.run(
        ["bash", "scripts/gpu_check.sh"], cwd=ROOT, env=environment, capture_output=True, text=True, timeout=120
    )
    assert result.returncode != 0
    assert "FAILED at settings" in result.stdout and "== pytest_gpu" not in result.stdout
    assert (tmp_path / "settings.txt").is_file()
