"""The released architectures (swam_pipeline.baselines.official) against the reference code's own outputs.

tests/fixtures/official_reference.safetensors holds what visualnav-transformer's GNM, ViNT and NoMaD, and NWM's
CDiT-S/2, computed on weights filled from each key's name and shape (deterministic.py) and on seeded inputs; it was
made by scripts/make_official_fixture.py from the upstream repositories, which this test does not need.
tests/fixtures/official_layouts.json holds every released size's state-dict keys and shapes. NWM's sampling (one
frame, a rollout of 8 and its CEM) is compared on CDiT-S/2 with 64-pixel frames and a small VAE of sd-vae-ft-ema's
layout, so that it runs in seconds.
"""

from __future__ import annotations

import json
import pathlib

import pytest
import torch
from safetensors.torch import load_file

from swam_pipeline.baselines.official.cdit import CDiT
from swam_pipeline.baselines.official.checkpoints import load_strictly, released_state_dict
from swam_pipeline.baselines.official.deterministic import (
    deterministic_input,
    fill_deterministic,
    quiet_output,
    small_sd_vae,
)
from swam_pipeline.baselines.official.world import (
    NWM_CEM_PRIORS,
    NWMCEMSettings,
    ReleasedCEMPlanner,
    ReleasedWorldModel,
    nwm_scheduler,
)
from swam_pipeline.baselines.official.visualnav import GNM, NoMaD, ViNT
from swam_pipeline.errors import InputError

FIXTURES = pathlib.Path(__file__).parent / "fixtures"


def assert_matches(ours: torch.Tensor, theirs: torch.Tensor) -> None:
    """Equal within 1e-5 of the output's largest magnitude: the reference ran on one thread, these on however many
    torch takes, so sums are ordered differently."""
    torch.testing.assert_close(ours, theirs, rtol=0, atol=1e-5 * max(1.0, theirs.abs().max().item()))


@pytest.fixture(scope="module")
def reference() -> dict[str, torch.Tensor]:
    return load_file(FIXTURES / "official_reference.safetensors")


@pytest.fixture(scope="module")
def layouts() -> dict[str, dict[str, list[int]]]:
    return json.loads((FIXTURES / "official_layouts.json").read_text())


def released_models() -> dict[str, callable]:
    return {
        "gnm": GNM,
        "vint": ViNT,
        "nomad": NoMaD,
        "cdit_s": lambda: CDiT.from_size("CDiT-S/2", context_size=4, input_size=28),
        "cdit_b": lambda: CDiT.from_size("CDiT-B/2", context_size=4, input_size=28),
        "cdit_l": lambda: CDiT.from_size("CDiT-L/2", context_size=4, input_size=28),
        "cdit_xl": lambda: CDiT.from_size("CDiT-XL/2", context_size=4, input_size=28),
    }


@pytest.mark.parametrize("name", list(released_models()))
def test_state_dict_layout_is_the_released_one(name, layouts):
    with torch.device("meta"):
        model = released_models()[name]()
    ours = {key: list(tensor.shape) for key, tensor in model.state_dict().items()}
    assert ours == layouts[name]


@pytest.mark.parametrize("name", ["gnm", "vint"])
def test_gnm_and_vint_equal_the_reference(name, reference):
    model = fill_deterministic(released_models()[name]())
    with torch.no_grad():
        distance, waypoints = model(deterministic_input((2, 18, 64, 85), 1), deterministic_input((2, 3, 64, 85), 2))
    assert_matches(distance, reference[f"{name}.dist"])
    assert_matches(waypoints, reference[f"{name}.action"])


def test_nomad_equals_the_reference(reference):
    model = fill_deterministic(NoMaD())
    with torch.no_grad():
        encoding = model.vision_encoder(
            deterministic_input((2, 12, 96, 96), 3), deterministic_input((2, 3, 96, 96), 4), torch.tensor([0, 1])
        )
        noise = model.noise_pred_net(
            deterministic_input((2, 8, 2), 5) * 2 - 1, torch.tensor([3, 7]), global_cond=encoding
        )
        distance = model.dist_pred_net(encoding)
    assert_matches(encoding, reference["nomad.encoding"])
    assert_matches(noise, reference["nomad.noise"])
    assert_matches(distance, reference["nomad.dist"])


def test_cdit_equals_the_reference(reference):
    model = fill_deterministic(released_models()["cdit_s"]())
    with torch.no_grad():
        out = model(
            deterministic_input((2, 4, 28, 28), 6) * 2 - 1,
            torch.tensor([10, 500]),
            deterministic_input((2, 3), 7) * 2 - 1,
            deterministic_input((2, 4, 4, 28, 28), 8) * 2 - 1,
            torch.tensor([0.25, -0.5]),
        )
    assert_matches(out, reference["cdit_s.out"])


def released_world() -> ReleasedWorldModel:
    """The fixture's world model: CDiT-S/2 on 64-pixel frames with the small VAE, NWM's sampler at 4 steps; the VAE
    runs in chunks of 3 frames (the reference in one batch): the same draws, the same frames."""
    cdit = quiet_output(fill_deterministic(CDiT.from_size("CDiT-S/2", context_size=4, input_size=8)))
    return ReleasedWorldModel(cdit, small_sd_vae(), diffusion_steps=4, vae_batch=3)


def test_nwm_sampler_takes_the_reference_steps(reference):
    """diffusers' DDPMScheduler as NWM's sampler is built denoises at the steps of IDDPM's respacing to 250."""
    steps = nwm_scheduler(250).timesteps.flip(0).float()
    torch.testing.assert_close(steps, reference["nwm.timesteps_250"], rtol=0, atol=0)


def test_nwm_prediction_rollout_and_cem_equal_the_reference(reference):
    """NWM's model_forward_wrapper, autoregressive_rollout and CEM (generate_actions, a mean-squared distance in
    LPIPS's place), run after torch.manual_seed, against ours with a generator of the same seed: the same noise in the
    same order, so the same frames and the same plan."""
    world = released_world()
    context = deterministic_input((2, 4, 3, 64, 64), 9) * 2 - 1
    action = (deterministic_input((2, 1, 3), 10) * 2 - 1)[:, 0]
    frame, _ = world.predict(context, action, 1, torch.Generator().manual_seed(11))
    assert_matches(frame, reference["nwm.frame"])
    actions = deterministic_input((2, 8, 3), 12) * 2 - 1
    frames, _ = world.rollout(context, actions, torch.Generator().manual_seed(12))
    assert_matches(frames, reference["nwm.rollout"])
    mu, var_scale = NWM_CEM_PRIORS["recon"]
    settings = NWMCEMSettings(samples=6, top_k=3, iterations=2, repeats=2)
    squared = lambda first, second: ((first - second) ** 2).mean(dim=(1, 2, 3))  # noqa: E731
    planner = ReleasedCEMPlanner(world, mu, var_scale, squared, settings)
    goal = (deterministic_input((1, 1, 3, 64, 64), 14) * 2 - 1)[:, 0]
    plan = planner.plan(context[:1], goal, 13)
    assert_matches(torch.from_numpy(plan.waypoints).float(), reference["nwm.cem_waypoints"][0])
    assert_matches(torch.tensor([plan.heading]), reference["nwm.cem_yaw"])  # the heading it ends at: NWM's pred_yaw


def test_the_reference_depends_on_its_inputs(reference):
    """A reference computed from constants would make the comparisons above vacuous."""
    rollout = reference["nwm.rollout"]
    assert (rollout.abs() < 0.999).float().mean() > 0.5  # the frames are not the clipped bounds
    assert (rollout[:, 1:] - rollout[:, :-1]).abs().mean() > 0.1  # each step predicts another frame
    assert reference["nwm.cem_waypoints"].std() > 0.1  # the CEM's plan is not the prior's mean line at rest
    for key in ("gnm.action", "vint.action", "nomad.noise", "cdit_s.out", "nwm.frame", "nwm.rollout"):
        assert reference[key].std() > 0.1, key
        assert not torch.allclose(reference[key][0], reference[key][1], atol=1e-2), key


@pytest.mark.parametrize("form", ["state_dict", "pickled_module", "data_parallel", "ema"])
def test_every_released_file_form_loads_strictly(tmp_path, form):
    """Files saved as the reference code saves them: NoMaD's plain state dict, GNM's and ViNT's pickled module (bare
    or in DataParallel) under "model", NWM's training checkpoint with its weights under "ema" and an argparse
    Namespace beside them; read without running the file's classes."""
    import argparse

    model = fill_deterministic(GNM(context_size=1, obs_encoding_size=64, goal_encoding_size=64))
    path = tmp_path / "released.pth"
    if form == "state_dict":
        torch.save(model.state_dict(), path)
    elif form == "pickled_module":
        torch.save({"model": model, "epoch": 29}, path)
    elif form == "data_parallel":
        torch.save({"model": torch.nn.DataParallel(model), "epoch": 29}, path)
    else:
        torch.save({"model": {}, "ema": model.state_dict(), "args": argparse.Namespace(lr=8e-5), "epoch": 3}, path)
    weights = released_state_dict(path, "pickled_module" if form == "data_parallel" else form)
    loaded = load_strictly(GNM(context_size=1, obs_encoding_size=64, goal_encoding_size=64), weights, path)
    images = deterministic_input((1, 6, 64, 85), 1), deterministic_input((1, 3, 64, 85), 2)
    with torch.no_grad():
        torch.testing.assert_close(loaded(*images), model(*images), atol=0, rtol=0)


def test_a_pickled_file_never_runs_its_classes(tmp_path):
    """A checkpoint whose pickle calls os.system is read as inert records: nothing runs."""
    import os

    marker = tmp_path / "ran"

    class Hostile:
        def __reduce__(self):
            return (os.system, (f"touch {marker}",))

    path = tmp_path / "hostile.pth"
    torch.save({"model": Hostile()}, path)
    with pytest.raises(InputError, match="hostile.pth: not a pickled module checkpoint"):
        released_state_dict(path, "pickled_module")
    assert not marker.exists()


def test_a_file_of_another_architecture_is_refused_by_name(tmp_path):
    path = tmp_path / "vint.pth"
    torch.save(fill_deterministic(GNM(context_size=1, obs_encoding_size=64, goal_encoding_size=64)).state_dict(), path)
    with pytest.raises(InputError, match=r"vint.pth: does not fit GNM\(context_size=5.*of another shape"):
        load_strictly(GNM(), released_state_dict(path, "state_dict"), path)
