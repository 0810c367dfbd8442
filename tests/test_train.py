import copy
import dataclasses
import json
import os
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest
import torch

from conftest import ROOT, small_world
from conftest import micro_run
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.errors import InputError
from swam_pipeline.evaluation import CHOICE_QUERIES, mean_ate, plan_cached_sources, planning_rows, true_waypoints
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.model import SWAMTransformer
from swam_pipeline.model.data import load_segments
from swam_pipeline.model.training import TRAIN_PRESETS, trajectory_scale_loss
from swam_pipeline.planner import ACTION_SOURCES, Planner
from swam_pipeline.world.config import CameraConfig, WorldConfig
from swam_pipeline.world.layout import WorldDatasetConfig, write_world

SMALL = small_world()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return micro_run(tmp_path_factory.mktemp("train"), SMALL, "latents")


def _weights(folder):
    return SWAMTransformer.from_pretrained(folder / "model").state_dict()


def test_micro_training_writes_a_loadable_checkpoint_and_log(run_dir, mcapcheck, capsys):
    assert main(["train", "--run-dir", str(run_dir), "--preset", "micro", "--threads", "1"]) == 0
    checkpoint = run_dir / "ckpt"
    model = SWAMTransformer.from_pretrained(checkpoint / "model")
    assert model.config.use_depth and model.vgar is not None
    # New heads have moved off zero: training really updated them.
    assert (
        torch.count_nonzero(model.action_proj_out.weight) > 0 and torch.count_nonzero(model.depth_proj_out.weight) > 0
    )
    log = ChannelReader(checkpoint / "train_log.mcap")
    steps = [r.message for r in log.messages([channels.TRAINING_STEP.topic])]
    assert [s.step for s in steps] == list(range(TRAIN_PRESETS["micro"].steps))
    assert all(
        s.loss > 0
        and s.loss_rgb > 0
        and s.loss_depth > 0
        and s.loss_actions > 0
        and s.loss_vgar > 0
        and s.loss_tsr > 0
        for s in steps
    )
    assert log.topics()["/train/preview"] >= 1
    mcapcheck(checkpoint / "train_log.mcap")
    capsys.readouterr()
    assert main(["train", "--run-dir", str(run_dir), "--preset", "micro", "--threads", "1"]) == 0
    assert "up to date" in capsys.readouterr().err


def test_the_checkpoint_plans_with_the_actions_chosen_on_val(run_dir, tmp_path, capsys):
    checkpoint = tmp_path / "ckpt"
    train = ["train", "--run-dir", str(run_dir), "--ckpt", str(checkpoint), "--preset", "micro", "--threads", "1"]
    assert main(train) == 0
    info = json.loads((checkpoint / "planner.json").read_text())
    ates = info["action_source_choice"]["val_ate"]
    assert set(ates) == set(ACTION_SOURCES) and ates["vgar"] != ates["diffusion"]
    assert info["sampling"]["action_source"] == min(ates, key=ates.get)
    planner = Planner.from_pretrained(checkpoint)
    assert planner.action_source == info["sampling"]["action_source"]
    val = load_segments(ChannelReader(run_dir / "03_latents.mcap"), "val")
    rows = planning_rows(val, CHOICE_QUERIES)
    assert info["action_source_choice"]["val_queries"] == len(rows) >= 2
    for source in ACTION_SOURCES:  # each source on its own: the other's forward pass changes nothing
        planned = plan_cached_sources(planner, val, rows, 0, (source,))[source]
        assert mean_ate(planned, true_waypoints(val, rows)) == pytest.approx(ates[source], abs=1e-6)
    other = next(source for source in ACTION_SOURCES if source != planner.action_source)
    assert Planner.from_pretrained(checkpoint, action_source=other).action_source == other
    # A checkpoint trained before the choice existed gets it when training finds it up to date.
    del info["sampling"], info["action_source_choice"]
    (checkpoint / "planner.json").write_text(json.dumps(info))
    capsys.readouterr()
    assert main(train) == 0
    assert "up to date" in capsys.readouterr().err
    again = json.loads((checkpoint / "planner.json").read_text())
    assert again["action_source_choice"]["val_ate"] == pytest.approx(ates)


def test_ablation_switches(run_dir, tmp_path):
    assert (
        main(
            [
                "train",
                "--run-dir",
                str(run_dir),
                "--preset",
                "micro",
                "--ckpt",
                str(tmp_path / "joint"),
                "--no-depth",
                "--no-tsr",
                "--no-vgar",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    model = SWAMTransformer.from_pretrained(tmp_path / "joint" / "model")
    assert not model.config.use_depth and model.vgar is None and model.depth_proj_out is None
    steps = [
        r.message
        for r in ChannelReader(tmp_path / "joint" / "train_log.mcap").messages([channels.TRAINING_STEP.topic])
    ]
    assert all(s.loss_depth == 0 and s.loss_vgar == 0 and s.loss_tsr == 0 for s in steps)
    assert json.loads((tmp_path / "joint" / "train_config.json").read_text())["use_tsr"] is False
    # Without the frames' losses the model is trained on its actions alone: the frame heads never move.
    command = ["train", "--run-dir", str(run_dir), "--preset", "micro", "--ckpt", str(tmp_path / "actions_only")]
    assert main([*command, "--no-frame-loss", "--threads", "1"]) == 0
    assert json.loads((tmp_path / "actions_only" / "train_config.json").read_text())["frame_loss_weight"] == 0.0
    model = SWAMTransformer.from_pretrained(tmp_path / "actions_only" / "model")
    assert torch.count_nonzero(model.depth_proj_out.weight) == 0
    assert torch.count_nonzero(model.action_proj_out.weight) > 0


def test_episodes_train_on_part_of_a_run(run_dir, tmp_path, capsys):
    from swam_pipeline.model.data import load_segments

    segments = load_segments(ChannelReader(run_dir / "03_latents.mcap")).segments
    first = segments[0].episode
    kept = sum(segment.episode == first for segment in segments)
    assert 0 < kept < len(segments)
    train = ["train", "--run-dir", str(run_dir), "--preset", "micro", "--steps", "2", "--threads", "1"]
    capsys.readouterr()
    assert main([*train, "--ckpt", str(tmp_path / "part"), "--episodes", f"{first},no_such_*"]) == 0
    assert f"on {kept} training segments" in capsys.readouterr().err
    planner = json.loads((tmp_path / "part" / "planner.json").read_text())
    assert planner["training_episodes"] == [first, "no_such_*"]
    assert main([*train, "--ckpt", str(tmp_path / "none"), "--episodes", "no_such_*"]) != 0
    error = capsys.readouterr().err
    assert "03_latents.mcap" in error and "no training episode matches --episodes no_such_*" in error
    assert not (tmp_path / "none").exists()


def test_tsr_is_the_endpoint_error_over_n():
    actions = torch.zeros(1, 8, 2)  # normalised 0 = (1.25, 0) waypoint units per step
    goal = torch.tensor([[10.0, 3.0]])
    assert float(trajectory_scale_loss(actions, goal)) == pytest.approx(((10 - 10.0) ** 2 + 3.0**2) ** 0.5 / 8)


def _micro_batch():
    return {
        "target_rgb": torch.randn(2, 8, 4, 8, 8),
        "target_depth": torch.randn(2, 8, 4, 8, 8),
        "start_rgb": torch.randn(2, 4, 8, 8),
        "goal_rgb": torch.randn(2, 4, 8, 8),
        "start_depth": torch.randn(2, 4, 8, 8),
        "goal_depth": torch.randn(2, 4, 8, 8),
        "actions": torch.rand(2, 8, 2) * 2 - 1,
        "goal_position": torch.tensor([[8.0, 1.0], [4.0, -2.0]]),
    }


def _micro_losses(**overrides):
    """A micro model, the micro preset with `overrides`, and its losses on _micro_batch."""
    import dataclasses

    from swam_pipeline.model.training import compute_losses, make_scheduler

    config = dataclasses.replace(TRAIN_PRESETS["micro"], **overrides)
    torch.manual_seed(0)
    model = SWAMTransformer(**SWAMTransformer.load_config_from_preset("micro"))
    losses = compute_losses(model, make_scheduler(config), _micro_batch(), config, torch.Generator().manual_seed(0))
    return model, config, losses


@pytest.mark.parametrize("stop_gradient", [True, False])
def test_vgar_loss_reaches_the_backbone_only_when_asked(stop_gradient):
    model, config, losses = _micro_losses(vgar_stop_gradient=stop_gradient)
    (losses["vgar"] + config.lambda_tsr * losses["tsr"]).backward()
    backbone = [p.grad for name, p in model.named_parameters() if name.startswith("backbone.transformer_blocks.")]
    assert backbone
    assert all(g is None for g in backbone) == stop_gradient
    assert all(
        p.grad is not None and p.grad.abs().sum() > 0
        for name, p in model.vgar.named_parameters()
        if "action_head" in name
    )


@pytest.mark.parametrize("on_diffusion", [False, True])
def test_tsr_trains_the_backbone_only_on_the_diffusions_own_estimate(on_diffusion):
    model, _, losses = _micro_losses(tsr_on_diffusion=on_diffusion)
    losses["tsr"].backward()
    # VGAR's output (its inputs detached) always carries TSR; the diffusion's action head only when asked.
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.vgar.parameters())
    head = model.action_proj_out.weight.grad
    assert (head is not None and head.abs().sum() > 0) == on_diffusion


def test_condition_loss_and_its_learning_rate():
    import dataclasses

    from swam_pipeline.model.training import compute_losses, make_scheduler, parameter_groups

    config = dataclasses.replace(TRAIN_PRESETS["micro"], condition_loss_weight=2.0, condition_lr_scale=5.0)
    torch.manual_seed(0)
    model = SWAMTransformer(**SWAMTransformer.load_config_from_preset("micro"))
    batch = _micro_batch()
    losses = compute_losses(model, make_scheduler(config), batch, config, torch.Generator().manual_seed(0))
    # The head starts on a zero condition vector: its prediction is its bias, regressed onto the standardised actions.
    expected = torch.nn.functional.mse_loss(
        model.condition_head.bias.view(1, 8, 2).expand(2, -1, -1), model.standardize_actions(batch["actions"])
    )
    torch.testing.assert_close(losses["condition"], expected)
    parts = ("rgb", "depth", "actions", "vgar")
    torch.testing.assert_close(
        losses["total"], sum(losses[k] for k in parts) + config.lambda_tsr * losses["tsr"] + 2.0 * losses["condition"]
    )
    # Extra segments for the condition loss alone join the step's own.
    extra = {k: torch.randn(3, 4, 8, 8) for k in ("start_rgb", "goal_rgb", "start_depth", "goal_depth")} | {
        "actions": torch.rand(3, 8, 2) * 2 - 1
    }
    with_extra = compute_losses(
        model, make_scheduler(config), {**batch, "condition_batch": extra}, config, torch.Generator().manual_seed(0)
    )
    targets = model.standardize_actions(torch.cat([batch["actions"], extra["actions"]]))
    torch.testing.assert_close(
        with_extra["condition"],
        torch.nn.functional.mse_loss(model.condition_head.bias.view(1, 8, 2).expand(5, -1, -1), targets),
    )
    groups = parameter_groups(model, config)
    scaled = {id(p) for p in [*model.condition_encoder.parameters(), *model.condition_head.parameters()]}
    assert [g["lr_scale"] for g in groups] == [1.0, 5.0] and {id(p) for p in groups[1]["params"]} == scaled
    assert sum(len(g["params"]) for g in groups) == len(list(model.parameters()))


def test_the_condition_loss_pairs_a_horizon_of_actions_with_the_goal_they_reach():
    from conftest import random_latent_segments

    data = random_latent_segments((9, 17, 33))
    ends = data.ends(torch.tensor([0, 1, 2]), steps=8)
    frame_rows = lambda index: torch.stack([data.frames[r][index] for r in range(3)])  # noqa: E731
    torch.testing.assert_close(ends["goal_rgb"], data.frame_rgb[frame_rows(8)].float())
    torch.testing.assert_close(ends["actions"], torch.stack([data.actions[r][:8] for r in range(3)]))
    torch.testing.assert_close(ends["start_rgb"], data.frame_rgb[frame_rows(0)].float())
    assert data.ends(torch.tensor([1, 2]))["actions"].shape[1] == 16  # by default the shortest segment's horizon
    with pytest.raises(ValueError, match="fewer than 16 actions"):
        data.ends(torch.tensor([0, 1]), steps=16)


def test_the_condition_loss_draws_goals_nearer_and_further_with_the_path_the_baselines_train_on(run_dir):
    """The latent cache's rescaled goals: each a training segment's start, the frame `steps` ahead and the path to it
    in 8 steps, the very targets of the baselines' `load_planning_set(goal_steps=...)`; condition_rows draws on the
    asked distances only, and a distance the cache lacks is refused."""
    from swam_pipeline.baselines.data import load_planning_set
    from swam_pipeline.datasets.actions import deltas_to_waypoints, unnormalize_deltas
    from swam_pipeline.model.training import condition_rows

    data = load_segments(ChannelReader(run_dir / "03_latents.mcap"))
    assert sorted(set(data.rescaled_steps.tolist())) == [5, 6, 7, 9, 10, 11]  # 12-frame trajectories: no 12
    planning = load_planning_set(ChannelReader(run_dir / "01_decoded.mcap"), "train", (32, 32), goal_steps=(6, 10))
    own = condition_rows(data, (), 8)
    assert own.tolist() == list(range(len(data)))
    pool = condition_rows(data, (6, 10), 8)
    extra = pool[len(data) :] - len(data)
    assert set(data.rescaled_steps[extra].tolist()) == {6, 10} and len(pool) == len(planning)
    ends = data.condition_ends(pool, horizon=8)
    torch.testing.assert_close(ends["actions"][: len(data)], data.ends(own, steps=8)["actions"])
    stamp_row = {stamp: row for row, stamps in enumerate(data.frame_stamps) for stamp in stamps[:1]}
    for pair in extra.tolist():
        start, steps = int(data.rescaled_start[pair]), int(data.rescaled_steps[pair])
        segment = next(r for r, rows in enumerate(data.frames) if int(rows[0]) == start)
        name = f"{data.ids[segment]}@{steps}"
        waypoints = deltas_to_waypoints(unnormalize_deltas(data.rescaled_actions[pair].double().numpy()))
        np.testing.assert_allclose(waypoints, planning.waypoints[planning.ids.index(name)], atol=1e-5)
    assert stamp_row  # every segment's start stamp is a frame of the cache
    with pytest.raises(InputError, match="no goals 40 frames ahead"):
        condition_rows(data, (6, 40), 8)


def test_training_with_rescaled_goals_and_a_cache_without_them(run_dir, tmp_path, capsys):
    checkpoint = tmp_path / "ckpt"
    argv = ["train", "--run-dir", str(run_dir), "--preset", "micro", "--ckpt", str(checkpoint), "--threads", "1"]
    assert main([*argv, "--steps", "3", "--goal-steps", "5,9"]) == 0
    assert json.loads((checkpoint / "train_config.json").read_text())["condition_goal_steps"] == [5, 9]
    assert main([*argv, "--steps", "3", "--goal-steps", "40"]) == 2
    assert "no goals 40 frames ahead" in capsys.readouterr().err


def _train_command(run_dir, checkpoint, steps):
    return [
        sys.executable,
        "-m",
        "stages.cli",
        "train",
        "--run-dir",
        str(run_dir),
        "--preset",
        "micro",
        "--ckpt",
        str(checkpoint),
        "--steps",
        str(steps),
        "--checkpoint-every",
        "10",
        "--threads",
        "1",
    ]


def test_killed_training_resumes_to_the_same_weights(run_dir, tmp_path):
    steps = 40
    subprocess.run(_train_command(run_dir, tmp_path / "straight", steps), check=True, cwd=ROOT, capture_output=True)
    process = subprocess.Popen(
        _train_command(run_dir, tmp_path / "killed", steps),
        cwd=ROOT,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    state = tmp_path / "killed" / "training_state.pt"
    deadline = time.time() + 120
    while not state.exists() and time.time() < deadline and process.poll() is None:
        time.sleep(0.02)
    process.send_signal(signal.SIGKILL)
    process.wait()
    saved = torch.load(state, weights_only=True)["step"]
    assert saved < steps, "the run finished before it could be killed"
    subprocess.run(_train_command(run_dir, tmp_path / "killed", steps), check=True, cwd=ROOT, capture_output=True)
    straight, resumed = _weights(tmp_path / "straight"), _weights(tmp_path / "killed")
    assert straight.keys() == resumed.keys()
    for name in straight:
        torch.testing.assert_close(resumed[name], straight[name], rtol=0, atol=0, msg=name)
    log = [
        r.message.step
        for r in ChannelReader(tmp_path / "killed" / "train_log.mcap").messages([channels.TRAINING_STEP.topic])
    ]
    assert log == list(range(steps))


DDP_SCRIPT = textwrap.dedent("""
    import sys, pathlib, torch, torch.distributed as dist
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.model.training import TRAIN_PRESETS, WORLD_MODEL_PRESETS, build_model, train
    import dataclasses
    torch.set_num_threads(1)
    run, out, kind = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), sys.argv[3]
    device = sys.argv[4] if len(sys.argv) > 4 else "cpu"
    dist.init_process_group("nccl" if device == "cuda" else "gloo")
    data = load_segments(ChannelReader(run / "03_latents.mcap"))
    presets = {"swam": TRAIN_PRESETS, "world_model": WORLD_MODEL_PRESETS}[kind]
    config = dataclasses.replace(presets["micro"], steps=4, batch_size=4)
    model = build_model(config, data.latent_shape[0]).to(device)
    train(model, data, config, out / "ckpt", resume=False)
    torch.save({k: v.cpu() for k, v in model.state_dict().items()}, out / f"rank{dist.get_rank()}.pt")
    dist.destroy_process_group()
""")


def _torchrun(script, processes: int, port: int, *arguments) -> None:
    """Runs `script` under torchrun with `processes` processes on one thread each; fails with its stderr."""
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", str(processes), "--master-port"]
    result = subprocess.run(
        [*command, str(port), str(script), *map(str, arguments)],
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]


SHARDED_SCRIPT = textwrap.dedent("""
    import json, sys, pathlib, torch, torch.distributed as dist
    from swam_pipeline.mcap_io import ChannelReader
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.model.training import TRAIN_PRESETS, build_model, train
    import dataclasses
    torch.set_num_threads(1)
    dist.init_process_group("gloo")
    run, out, mode = pathlib.Path(sys.argv[1]), pathlib.Path(sys.argv[2]), sys.argv[3]
    data = load_segments(ChannelReader(run / "03_latents.mcap"))
    config = dataclasses.replace(
        TRAIN_PRESETS["micro"], steps=4, batch_size=4, checkpoint_every=2, bf16=True, fsdp=mode == "fsdp"
    )
    model = build_model(config, data.latent_shape[0])
    losses = []
    train(model, data, config, out / mode, resume=False, on_step=lambda r: losses.append(r.losses["total"]))
    local = [float(l) for l in losses] if dist.get_rank() == 0 else []
    weight = model.backbone.transformer_blocks[0].attn1.to_q.weight
    shard = list(weight.to_local().shape) if hasattr(weight, "to_local") else list(weight.shape)
    (out / f"{mode}_rank{dist.get_rank()}.json").write_text(json.dumps({"shard": shard, "losses": local}))
    dist.destroy_process_group()
""")


def test_sharded_training_splits_the_weights_and_trains_as_data_parallel_does(run_dir, tmp_path):
    script = tmp_path / "sharded.py"
    script.write_text(SHARDED_SCRIPT)
    for port, mode in ((29553, "ddp"), (29554, "fsdp")):
        _torchrun(script, 2, port, run_dir, tmp_path, mode)
    read = lambda name: json.loads((tmp_path / name).read_text())  # noqa: E731
    full = read("ddp_rank0.json")["shard"]
    assert read("fsdp_rank0.json")["shard"] == read("fsdp_rank1.json")["shard"] == [full[0] // 2, full[1]]
    ddp_losses, fsdp_losses = read("ddp_rank0.json")["losses"], read("fsdp_rank0.json")["losses"]
    assert len(fsdp_losses) == 4 and all(np.isfinite(fsdp_losses))
    np.testing.assert_allclose(fsdp_losses, ddp_losses, rtol=2e-2)  # bf16 parameters against bf16 autocast
    # the checkpoint holds the whole model, gathered from the shards
    gathered = SWAMTransformer.from_pretrained(tmp_path / "fsdp" / "model").state_dict()
    replicated = SWAMTransformer.from_pretrained(tmp_path / "ddp" / "model").state_dict()
    assert gathered.keys() == replicated.keys()
    for name in gathered:
        torch.testing.assert_close(gathered[name], replicated[name], rtol=0, atol=2e-2, msg=name)
    state = torch.load(tmp_path / "fsdp" / "training_state.pt", weights_only=True)
    assert state["step"] == 4 and state["optimizer"]["state"]


def test_sharding_needs_several_processes():
    from swam_pipeline.model.training import check_fsdp

    config = dataclasses.replace(TRAIN_PRESETS["micro"], fsdp=True)
    model = SWAMTransformer(**SWAMTransformer.load_config_from_preset("micro"))
    with pytest.raises(InputError, match="torchrun with 2 or more"):
        check_fsdp(config, model, distributed=False, world=1)
    assert not check_fsdp(TRAIN_PRESETS["micro"], model, distributed=True, world=2)


# The world model's action loss is zero: its action head gets no gradient, which DDP must be told to expect.
@pytest.mark.parametrize("kind", ["swam", "world_model"])
def test_two_process_data_parallel_keeps_replicas_identical(run_dir, tmp_path, kind):
    script = tmp_path / "ddp.py"
    script.write_text(DDP_SCRIPT)
    _torchrun(script, 2, 29533 + (kind == "world_model"), run_dir, tmp_path, kind)
    first, second = (
        torch.load(tmp_path / "rank0.pt", weights_only=True),
        torch.load(tmp_path / "rank1.pt", weights_only=True),
    )
    from swam_pipeline.model.training import TRAIN_PRESETS, WORLD_MODEL_PRESETS

    initial = build_initial(run_dir, {"swam": TRAIN_PRESETS, "world_model": WORLD_MODEL_PRESETS}[kind])
    changed = 0
    for name in first:
        torch.testing.assert_close(first[name], second[name], rtol=0, atol=0, msg=name)
        changed += not torch.equal(first[name], initial[name])
    assert changed > 0


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
@pytest.mark.parametrize("kind", ["swam", "world_model"])
def test_nccl_data_parallel_at_world_size_one(run_dir, tmp_path, kind):
    script = tmp_path / "ddp.py"
    script.write_text(DDP_SCRIPT)
    _torchrun(script, 1, 29543 + (kind == "world_model"), run_dir, tmp_path, kind, "cuda")
    assert (tmp_path / "rank0.pt").is_file()


@pytest.mark.gpu
@pytest.mark.skipif(not torch.cuda.is_available(), reason="no CUDA device")
def test_a_resumed_run_on_cuda_matches_a_straight_one(run_dir, tmp_path):
    from swam_pipeline.model.training import build_model, train
    from swam_pipeline.precision import make_deterministic

    was = torch.are_deterministic_algorithms_enabled()
    make_deterministic()
    try:
        data = load_segments(ChannelReader(run_dir / "03_latents.mcap"))
        config = dataclasses.replace(TRAIN_PRESETS["micro"], steps=4, checkpoint_every=2)

        class Stop(Exception):
            pass

        def interrupt(record):
            if record.step == 3:  # after the step-2 checkpoint
                raise Stop

        train(build_model(config, data.latent_shape[0]).to("cuda"), data, config, tmp_path / "straight", resume=False)
        with pytest.raises(Stop):
            model = build_model(config, data.latent_shape[0]).to("cuda")
            train(model, data, config, tmp_path / "resumed", resume=False, on_step=interrupt)
        train(build_model(config, data.latent_shape[0]).to("cuda"), data, config, tmp_path / "resumed", resume=True)
    finally:
        torch.use_deterministic_algorithms(was)
    straight, resumed = (
        SWAMTransformer.from_pretrained(tmp_path / name / "model").state_dict() for name in ("straight", "resumed")
    )
    difference = max(float((straight[k] - resumed[k]).abs().max()) for k in straight)
    print(f"CHECK resume device=cuda steps=4 resumed_at=2 deterministic=1 max_weight_difference={difference:.3g}")
    assert difference <= 1e-4


def test_a_pretrained_cogvideox_trains_and_plans_under_its_own_noise_schedule(run_dir, tmp_path, capsys):
    import shutil

    from diffusers import CogVideoXDDIMScheduler, CogVideoXTransformer3DModel

    from swam_pipeline.model import BACKBONE_KEYS
    from swam_pipeline.model.training import make_scheduler
    from swam_pipeline.planner import Planner

    shape = SWAMTransformer.load_config_from_preset("micro")
    torch.manual_seed(0)
    pretrained = tmp_path / "CogVideoX-micro"
    CogVideoXTransformer3DModel(
        in_channels=shape["latent_channels"],
        out_channels=shape["latent_channels"],
        **{k: v for k, v in shape.items() if k in BACKBONE_KEYS},
    ).save_pretrained(pretrained / "transformer")
    published = ROOT / "tests" / "data" / "cogvideox" / "schedulers" / "CogVideoX-2b.json"
    (pretrained / "scheduler").mkdir()
    shutil.copy(published, pretrained / "scheduler" / "scheduler_config.json")
    checkpoint = tmp_path / "ckpt"
    train = ["train", "--run-dir", str(run_dir), "--preset", "micro", "--steps", "3", "--threads", "1"]
    assert main([*train, "--init-from", str(pretrained / "transformer"), "--ckpt", str(checkpoint)]) == 0

    saved = json.loads((checkpoint / "scheduler" / "scheduler_config.json").read_text())
    assert saved["_class_name"] == "CogVideoXDDIMScheduler" and saved["snr_shift_scale"] == 3.0
    config = json.loads((checkpoint / "train_config.json").read_text())
    assert config["prediction_type"] == "v_prediction" and config["noise_schedule"]["rescale_betas_zero_snr"]
    reference = CogVideoXDDIMScheduler.from_config(json.loads(published.read_text()))
    from swam_pipeline.model.config import TrainConfig

    trained_under = make_scheduler(TrainConfig(**{**config, "noise_schedule": config["noise_schedule"]}))
    torch.testing.assert_close(trained_under.alphas_cumprod, reference.alphas_cumprod, rtol=0, atol=0)
    assert float(reference.alphas_cumprod[-1]) == 0.0  # zero terminal SNR: x_T is pure noise

    planner = Planner.from_pretrained(checkpoint)
    sampler = planner.make_sampler()
    assert isinstance(sampler, CogVideoXDDIMScheduler) and int(sampler.timesteps[0]) == 999  # trailing
    frame = np.full((*planner.image_size, 3), 128, np.uint8)
    plan = planner.plan(frame, frame, seed=0, decode_frames=False)
    assert np.isfinite(plan.waypoints_units).all()

    assert (
        main(
            [*train, "--init-from", str(pretrained), "--ckpt", str(tmp_path / "other"), "--prediction-type", "epsilon"]
        )
        == 2
    )
    assert "was trained with v_prediction" in capsys.readouterr().err


def build_initial(run_dir, presets=TRAIN_PRESETS):
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.model.training import build_model

    data = load_segments(ChannelReader(run_dir / "03_latents.mcap"))
    return build_model(presets["micro"], data.latent_shape[0]).state_dict()


def test_variable_length_batches_keep_to_a_token_budget_at_cogvideox_scale():
    from swam_pipeline.model.training import segment_batch_sizes

    # CogVideoX-5b at 480x720: 60x90 latents in 2x2 patches, 1,350 a latent frame; 9 to 65 frames in 4x latents
    tokens = {frames: (frames - 1) // 4 * 1350 + frames - 1 for frames in (9, 17, 33, 65)}
    config = dataclasses.replace(TRAIN_PRESETS["micro"], batch_size=16)
    sizes = segment_batch_sizes(tokens, config)
    assert sizes == {9: 16, 17: 8, 33: 4, 65: 2}
    assert max(sizes[f] * tokens[f] for f in tokens) <= 16 * tokens[9]
    assert segment_batch_sizes(tokens, config, world=4) == {9: 16, 17: 8, 33: 4, 65: 4}  # one a process at least
    assert segment_batch_sizes(tokens, dataclasses.replace(config, token_budget=30_000)) == {
        9: 11,
        17: 5,
        33: 2,
        65: 1,
    }
    assert segment_batch_sizes({9: tokens[9]}, config) == {9: 16}


def test_init_from_trains_with_the_papers_fine_tuning_recipe_unless_told_otherwise(tmp_path):
    from stages.cli import build_parser
    from stages.train import config_from_args

    def config(*extra):
        return config_from_args(build_parser("train").parse_args(["train", "--run-dir", str(tmp_path), *extra]))

    pretrained = str(tmp_path / "CogVideoX-5b")
    recipe = config("--init-from", pretrained)
    assert (recipe.preset, recipe.learning_rate, recipe.adam_eps, recipe.warmup_steps) == (
        "cogvideox",
        1e-4,
        1e-15,
        1000,
    )
    assert (recipe.grad_clip, recipe.batch_size, recipe.budget_s) == (1.0, 1, 0.0)
    assert recipe.bf16 and recipe.gradient_checkpointing
    assert not config("--init-from", pretrained, "--no-bf16").bf16
    assert config("--init-from", pretrained, "--preset", "tiny").learning_rate == 3e-4  # asked for
    assert config().preset == "tiny" and not config().bf16
    with pytest.raises(InputError, match="give --init-from"):
        config("--preset", "cogvideox")


def test_variable_length_segments_train_with_rope_interpolation(tmp_path, mcapcheck, capsys):
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.model.training import batch_rows, segment_batch_sizes, segment_tokens

    world = WorldDatasetConfig(
        world=WorldConfig(camera=CameraConfig(width=32, height=32), frames_per_trajectory=20),
        train_trajectories=3,
        test_trajectories=1,
        queries=2,
    )
    root = write_world(tmp_path / "synthetic", world, workers=1)
    run = tmp_path / "run"
    for argv in (
        ["decode", "--data", "synthetic", "--data-dir", str(root), "--run-dir", str(run), "--horizons", "16"],
        ["depth", "--run-dir", str(run), "--backend", "dataset"],
        ["fit-vae", "--run-dir", str(run), "--preset", "micro", "--steps", "1"],
        ["latents", "--run-dir", str(run), "--segment-lengths", "9,17"],
    ):
        assert main(argv) == 0
    assert len(load_segments(ChannelReader(run / "03_latents.mcap"), "test", horizon=16)) == 4
    data = load_segments(ChannelReader(run / "03_latents.mcap"))
    lengths = data.lengths
    # 20-frame trajectories, 17-frame segments at a stride of 8: only the one starting at 0 fits, per training
    # trajectory
    # (two: the third is held out as val).
    assert sorted(lengths) == [9, 17] and len(lengths[17]) == 2
    config = TRAIN_PRESETS["micro"]
    drawn = {len(data.frames[int(batch_rows(lengths, config, step)[0])]) for step in range(20)}
    assert drawn == {9, 17}
    # 8 and 16 target latents of 4 patches of 2x2 (8x8 latents) with 8 and 16 actions: a budget of 4 short segments
    tokens = segment_tokens(data, SWAMTransformer.load_config_from_preset("micro").get("patch_size", 2))
    assert tokens == {9: 8 * 16 + 8, 17: 16 * 16 + 16}
    sizes = segment_batch_sizes(tokens, config)
    assert sizes == {9: 4, 17: 2}
    assert {len(batch_rows(lengths, config, step, batch_sizes=sizes)) for step in range(20)} == {4, 2}
    batch = data.batch(lengths[17][:2])
    assert batch["target_rgb"].shape[1] == 16 and batch["actions"].shape == (2, 16, 2)
    assert (
        main(
            [
                "train",
                "--run-dir",
                str(run),
                "--preset",
                "micro",
                "--variable-length",
                "--steps",
                "8",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    trained = SWAMTransformer.from_pretrained(run / "ckpt" / "model").config
    assert (trained.rope_base_frames, trained.longest_horizon) == (8, 16)

    # The long-horizon queries planned and scored apart from the protocol's 8-step ones.
    assert main(["denoise", "--run-dir", str(run), "--steps", "2", "--horizon", "32"]) == 2
    assert "segments of up to 16 steps" in capsys.readouterr().err
    for horizon in ("8", "16"):
        assert main(["denoise", "--run-dir", str(run), "--steps", "2", "--horizon", horizon]) == 0
        assert main(["refine", "--run-dir", str(run), "--horizon", horizon]) == 0
    plans = ChannelReader(run / "05_plan_h16.mcap")
    waypoints = [len(r.message.waypoints_units) for r in plans.messages([channels.PLAN.topic])]
    assert waypoints == [16] * 4 and plans.topics()[channels.PLAN_RGB.topic] == 4 * 16
    assert {
        r.message.segment.id.rsplit("+", 1)[1]
        for r in ChannelReader(run / "04_denoised_h16.mcap").messages([channels.DENOISED.topic])
    } == {"16"}
    for name in ("04_denoised_h16.mcap", "05_plan_h16.mcap"):
        mcapcheck(run / name)
    assert main(["score", "--run-dir", str(run), "--no-frames", "--no-diagnostics"]) == 0
    horizons = json.loads((run / "scores.json").read_text())["horizons"]
    assert sorted(horizons, key=int) == ["8", "16"] and horizons["16"]["swam"]["queries"] == 4
    assert horizons["16"]["mean_path"]["ate"] > 0 and "## Long horizons" in (run / "report.md").read_text()
    assert main(["latents", "--run-dir", str(run), "--segment-lengths", "9,12"]) == 2


@pytest.mark.parametrize("prediction_type", ["epsilon", "v_prediction"])
def test_the_clean_estimate_inverts_the_diffusion_target(prediction_type):
    from swam_pipeline.model.training import TrainConfig, clean_estimate, diffusion_target, make_scheduler

    scheduler = make_scheduler(TrainConfig(prediction_type=prediction_type))
    generator = torch.Generator().manual_seed(0)
    clean, noise = torch.randn(6, 8, 2, generator=generator), torch.randn(6, 8, 2, generator=generator)
    timesteps = torch.tensor(
        [0, 10, 200, 500, 900, 999 if prediction_type == "v_prediction" else 950]
    )  # epsilon cannot be inverted at t=999 in fp32
    noisy = scheduler.add_noise(clean, noise, timesteps)
    target = diffusion_target(scheduler, clean, noise, timesteps)
    assert torch.allclose(clean_estimate(scheduler, noisy, target, timesteps), clean, atol=1e-3)
    assert (prediction_type == "epsilon") == torch.equal(target, noise)


def test_the_clean_estimate_stays_float32_under_cogvideox_float64_schedule():
    from swam_pipeline.model.schedules import scheduler_from_config
    from swam_pipeline.model.training import clean_estimate

    published = json.loads((ROOT / "tests" / "data" / "cogvideox" / "schedulers" / "CogVideoX-5b.json").read_text())
    scheduler = scheduler_from_config(published)
    assert scheduler.alphas_cumprod.dtype == torch.float64  # what would promote a batch
    noisy, prediction, timesteps = torch.randn(3, 8, 2), torch.randn(3, 8, 2), torch.tensor([0, 500, 999])
    estimate = clean_estimate(scheduler, noisy, prediction, timesteps)
    assert estimate.dtype == torch.float32
    exact = clean_estimate(scheduler, noisy.double(), prediction.double(), timesteps)
    assert exact.dtype == torch.float64 and torch.allclose(estimate.double(), exact, atol=1e-5)


def test_a_budget_counts_steps_from_the_typical_step_not_one_slow_one():
    from swam_pipeline.budget import StepBudget

    budget = StepBudget(10.0)
    durations = (
        [5.0] * StepBudget.UNTIMED_STEPS + [0.1] * (StepBudget.TIMED_STEPS - 1) + [3.0]
    )  # warm-up, then one stalled step
    counts = [budget.record(step, seconds) for step, seconds in enumerate(durations)]
    assert (
        counts[:-1] == [None] * (len(durations) - 1) and counts[-1] == 100
    )  # 10 s / 0.1 s; the mean would have given 40
    assert budget.record(len(durations), 0.1) is None  # until the first revision


def test_a_budget_is_revised_when_the_machine_slows_down():
    from swam_pipeline.budget import StepBudget

    def run(slow_from: int) -> tuple[int, float, list[int]]:
        budget, total, spent, step, counts = StepBudget(10.0), 10**9, 0.0, 0, []
        while step < total:
            seconds = 0.1 if step < slow_from else 0.2
            if (count := budget.record(step, seconds)) is not None:
                total = count
                counts.append(count)
            spent += seconds
            step += 1
        return step, spent, counts

    steps, spent, counts = run(slow_from=10**9)
    assert steps == 100 and counts == [100] * 4  # a steady machine: the first count stands
    steps, spent, counts = run(slow_from=23)  # half as fast once calibrated
    assert counts[0] == 100 and 60 <= steps <= 64 and abs(spent - 10.0) < 0.5  # not 100 steps in 17.7 s
    # A rank that measured its own count takes rank 0's at the same step, and revises where rank 0 does.
    rank0, rank1 = StepBudget(10.0), StepBudget(10.0)
    for step in range(23):
        first = rank0.record(step, 0.1)
        rank1.record(step, 0.2)
    assert rank1.agree(first) == 100 and rank1._revisions == rank0._revisions == [25, 50, 75]


def test_the_tiny_preset_trains_every_method_for_its_calibrated_step_count_not_the_clock():
    """Two hosts train the same models from one commit: no default budget is wall clock, and every count is the
    calibration's (what the same seconds bought each method) rounded to ten steps."""
    from swam_pipeline.baselines import GNM_PRESETS, NOMAD_PRESETS
    from swam_pipeline.budget import PRESET_CALIBRATION, PRESET_STEPS
    from swam_pipeline.depth.mono import DEPTH_FIT_PRESETS
    from swam_pipeline.model.presets import WORLD_MODEL_PRESETS

    configs = {
        "swam": TRAIN_PRESETS["tiny"],
        "world_model": WORLD_MODEL_PRESETS["tiny"],
        "gnm": GNM_PRESETS["tiny"][1],
        "nomad": NOMAD_PRESETS["tiny"][1],
        "depth": DEPTH_FIT_PRESETS["tiny"],
    }
    for method, config in configs.items():
        assert config.budget_s == 0.0 and config.steps == PRESET_STEPS["tiny"][method], method
    for method, steps in PRESET_STEPS["tiny"].items():
        assert abs(steps - PRESET_CALIBRATION["tiny"][method][0]) <= 5, method


def _micro_cogvideox():
    """A random CogVideoX transformer of the micro preset's shape, as a pretrained backbone."""
    from diffusers import CogVideoXTransformer3DModel

    from swam_pipeline.model import BACKBONE_KEYS

    shape = SWAMTransformer.load_config_from_preset("micro")
    torch.manual_seed(0)
    return CogVideoXTransformer3DModel(
        in_channels=shape["latent_channels"],
        out_channels=shape["latent_channels"],
        **{k: v for k, v in shape.items() if k in BACKBONE_KEYS},
    )


def test_lora_on_bf16_frozen_weights_plans_and_trains_outside_autocast(run_dir, tmp_path):

    from swam_pipeline.model import swam_from_cogvideox
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.model.training import action_statistics, build_model, make_scheduler, regress_from_conditions

    pretrained = _micro_cogvideox()
    data = load_segments(ChannelReader(run_dir / "03_latents.mcap"))
    config = dataclasses.replace(TRAIN_PRESETS["micro"], lora_rank=2, frozen_dtype="bfloat16", bf16=False)
    initial = swam_from_cogvideox(pretrained, **config.model_kwargs(), **action_statistics(data))
    model = build_model(config, data.latent_shape[0], initial)
    assert model.backbone.time_embedding.linear_1.weight.dtype == torch.bfloat16
    ends = data.condition_ends(torch.arange(2), "cpu", model.config.horizon)
    # a forward without autocast (a preview, a plan), and a training step's
    with torch.no_grad():
        planned = regress_from_conditions(model, make_scheduler(config), ends, torch.Generator().manual_seed(0))
    assert torch.isfinite(planned).all()
    stage = ["train", "--run-dir", str(run_dir), "--preset", "micro", "--steps", "2", "--threads", "1"]
    pretrained.save_pretrained(tmp_path / "CogVideoX-micro" / "transformer")
    lora = ["--init-from", str(tmp_path / "CogVideoX-micro"), "--lora-rank", "2", "--frozen-dtype", "bfloat16"]
    assert main([*stage, *lora, "--ckpt", str(tmp_path / "ckpt")]) == 0


def test_lora_fine_tunes_a_pretrained_backbone_and_resumes_exactly(run_dir, tmp_path):

    from swam_pipeline.model import swam_from_cogvideox
    from swam_pipeline.model.data import load_segments
    from swam_pipeline.model.lora import LORA_STATE_FILE
    from swam_pipeline.model.training import action_statistics, build_model, train
    from swam_pipeline.planner import Planner

    pretrained = _micro_cogvideox()
    data = load_segments(ChannelReader(run_dir / "03_latents.mcap"))
    config = dataclasses.replace(TRAIN_PRESETS["micro"], steps=4, checkpoint_every=2, lora_rank=2)

    def fresh():
        torch.manual_seed(0)  # as the stage seeds the modules CogVideoX lacks
        initial = swam_from_cogvideox(copy.deepcopy(pretrained), **config.model_kwargs(), **action_statistics(data))
        return build_model(config, data.latent_shape[0], initial)

    model = fresh()
    trainable = {name for name, p in model.named_parameters() if p.requires_grad}
    assert any("lora_A" in name for name in trainable) and "backbone.time_embedding.linear_1.weight" not in trainable
    assert {"action_proj_out.weight", "backbone.patch_embed.proj.weight"} <= trainable
    train(model, data, config, tmp_path / "straight", resume=False)

    # The checkpoint holds the merged plain model, which every stage loads as it is.
    merged = SWAMTransformer.from_pretrained(tmp_path / "straight" / "model").state_dict()
    before = pretrained.state_dict()
    torch.testing.assert_close(
        merged["backbone.time_embedding.linear_1.weight"], before["time_embedding.linear_1.weight"]
    )  # frozen
    delta = (
        merged["backbone.transformer_blocks.0.attn1.to_q.weight"] - before["transformer_blocks.0.attn1.to_q.weight"]
    )
    assert delta.abs().max() > 0 and torch.linalg.matrix_rank(delta, atol=1e-6) <= 2  # a rank-2 update
    assert merged["action_proj_out.weight"].abs().max() > 0  # SWAM's own modules train in full
    assert (tmp_path / "straight" / LORA_STATE_FILE).is_file()

    # The stage: `swam train --init-from DIR --lora-rank R`, planned from by the Planner as any checkpoint.
    pretrained.save_pretrained(tmp_path / "CogVideoX-micro" / "transformer")
    stage = ["train", "--run-dir", str(run_dir), "--preset", "micro", "--steps", "2", "--threads", "1"]
    lora = ["--init-from", str(tmp_path / "CogVideoX-micro"), "--lora-rank", "2", "--ckpt", str(tmp_path / "stage")]
    assert main([*stage, *lora]) == 0
    planner = Planner.from_pretrained(tmp_path / "stage", steps=2)
    frame = np.full((*planner.image_size, 3), 128, np.uint8)
    assert np.isfinite(planner.plan(frame, frame, seed=0, decode_frames=False).actions).all()
    assert main([*stage, "--lora-rank", "2", "--ckpt", str(tmp_path / "scratch")]) == 2  # LoRA needs --init-from

    class Stop(Exception):
        pass

    def interrupt(record):
        if record.step == 3:  # after the step-2 checkpoint, before the last one
            raise Stop

    with pytest.raises(Stop):
        train(fresh(), data, config, tmp_path / "killed", resume=False, on_step=interrupt)
    train(fresh(), data, config, tmp_path / "killed", resume=True)
    resumed = SWAMTransformer.from_pretrained(tmp_path / "killed" / "model").state_dict()
    for name in merged:
        torch.testing.assert_close(resumed[name], merged[name], rtol=0, atol=0, msg=name)

    with pytest.raises(InputError, match="--init-from"):
        build_model(config, data.latent_shape[0])


def test_the_action_regression_trains_the_transformers_own_action_pathway():
    import dataclasses

    from swam_pipeline.errors import InputError
    from swam_pipeline.model.training import compute_losses, make_scheduler

    config = dataclasses.replace(
        TRAIN_PRESETS["micro"],
        prediction_type="v_prediction",
        use_condition_encoder=False,
        action_regression_weight=2.0,
    )
    torch.manual_seed(0)
    model = SWAMTransformer(**{**SWAMTransformer.load_config_from_preset("micro"), **config.model_kwargs()})
    assert model.condition_encoder is None
    batch, scheduler = _micro_batch(), make_scheduler(config)
    extra = {k: torch.randn(3, 4, 8, 8) for k in ("start_rgb", "goal_rgb", "start_depth", "goal_depth")} | {
        "actions": torch.rand(3, 8, 2) * 2 - 1
    }
    without = compute_losses(model, scheduler, batch, config, torch.Generator().manual_seed(0))
    assert float(without["regression"]) == 0.0
    losses = compute_losses(
        model, scheduler, {**batch, "condition_batch": extra}, config, torch.Generator().manual_seed(0)
    )
    # The zero-initialised action head predicts v = 0, so the clean estimate at t = T is sqrt(alpha_bar_T) x_T: ~0.
    alpha_bar = float(scheduler.alphas_cumprod[-1])
    assert alpha_bar < 1e-4
    expected = torch.nn.functional.mse_loss(torch.zeros(3, 8, 2), model.standardize_actions(extra["actions"]))
    torch.testing.assert_close(losses["regression"], expected, atol=1e-3, rtol=1e-3)
    parts = ("rgb", "depth", "actions", "vgar")
    torch.testing.assert_close(
        losses["total"], sum(losses[k] for k in parts) + config.lambda_tsr * losses["tsr"] + 2.0 * losses["regression"]
    )
    losses["regression"].backward()
    assert model.action_proj_out.weight.grad.abs().sum() > 0  # the transformer's own action head, no encoder
    with pytest.raises(InputError, match="v_prediction"):
        dataclasses.replace(config, prediction_type="epsilon")


def test_latents_of_another_vae_than_the_pretrained_models_are_refused(tmp_path):
    from swam_pipeline.model.init import check_latents_vae

    pretrained = tmp_path / "CogVideoX-5b"
    (pretrained / "transformer").mkdir(parents=True)
    (pretrained / "transformer" / "config.json").write_text("{}")
    cached = {"vae": "models/CogVideoX-2b/vae", "scaling_factor": "1.15258426", "latent_channels": "16"}
    assert "could not be checked" in check_latents_vae(pretrained, cached, "03_latents.mcap")
    (pretrained / "vae").mkdir()
    (pretrained / "vae" / "config.json").write_text(json.dumps({"scaling_factor": 0.7, "latent_channels": 16}))
    with pytest.raises(InputError, match=r"03_latents.mcap.*scaling_factor 1.15258.*--vae .*CogVideoX-5b/vae"):
        check_latents_vae(pretrained / "transformer", cached, "03_latents.mcap")
    assert check_latents_vae(pretrained, {**cached, "scaling_factor": "0.7"}, "03_latents.mcap") is None


def test_deterministic_training_asks_for_deterministic_kernels(run_dir, tmp_path, monkeypatch):
    import stages.train

    asked = []
    monkeypatch.setattr(stages.train, "make_deterministic", lambda: asked.append(True))
    argv = ["train", "--run-dir", str(run_dir), "--preset", "micro", "--steps", "1", "--ckpt", str(tmp_path / "c")]
    assert main([*argv, "--deterministic"]) == 0 and asked == [True]


def test_making_torch_deterministic_sets_its_switches(monkeypatch):
    from swam_pipeline.precision import make_deterministic

    monkeypatch.delenv("CUBLAS_WORKSPACE_CONFIG", raising=False)
    was = torch.are_deterministic_algorithms_enabled(), torch.backends.cudnn.deterministic
    try:
        make_deterministic()
        assert torch.are_deterministic_algorithms_enabled() and torch.is_deterministic_algorithms_warn_only_enabled()
        assert torch.backends.cudnn.deterministic and not torch.backends.cudnn.benchmark
        assert os.environ["CUBLAS_WORKSPACE_CONFIG"] == ":4096:8"
    finally:
        torch.use_deterministic_algorithms(was[0])
        torch.backends.cudnn.deterministic = was[1]


def test_make_threads_sets_every_stages_torch_threads_and_the_report_records_them(run_dir, tmp_path):
    environment = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    probe = [sys.executable, "-c", "import torch; print(torch.get_num_threads())"]
    if int(subprocess.run(probe, env=environment, capture_output=True, text=True, check=True).stdout) < 2:
        pytest.skip("torch's default is one thread here: THREADS=1 would not be told apart from it")
    checkpoint = tmp_path / "ckpt"
    line = f'$(SWAM) train --run-dir "{run_dir}" --preset micro --ckpt "{checkpoint}"'
    make = ["make", "-s", "-f", str(ROOT / "Makefile"), "--eval", f"threads-check:\n\t{line}", "threads-check"]
    subprocess.run([*make, "THREADS=1"], cwd=ROOT, env=environment, capture_output=True, check=True)
    assert json.loads((checkpoint / "train_report.json").read_text())["torch_threads"] == 1
    for wrong in ("abc", "0", "-2"):
        refused = subprocess.run(
            [*make, f"THREADS={wrong}"], cwd=ROOT, env=environment, capture_output=True, text=True
        )
        assert refused.returncode != 0 and f"THREADS={wrong}: expected a positive integer" in refused.stderr


def test_data_workers_read_the_same_batches_from_the_latent_store(run_dir, tmp_path):
    """Two DataLoader workers read each step's batch from the store on disk (the frame latents are never loaded
    whole): the weights are those of training without them, to the last bit."""
    from swam_pipeline.model.data import TensorRows, load_segments

    assert isinstance(load_segments(ChannelReader(run_dir / "03_latents.mcap")).frame_rgb, TensorRows)
    for name, workers in (("inline", "0"), ("workers", "2")):
        command = _train_command(run_dir, tmp_path / name, 12) + ["--data-workers", workers]
        subprocess.run(command, check=True, cwd=ROOT, capture_output=True)
    inline, workers = _weights(tmp_path / "inline"), _weights(tmp_path / "workers")
    for name in inline:
        torch.testing.assert_close(workers[name], inline[name], rtol=0, atol=0, msg=name)
