import dataclasses
import json

import numpy as np
import pytest
import torch

from conftest import micro_run, random_latent_segments, small_world
from stages.cli import main
from swam_pipeline import channels
from swam_pipeline.distill import DistillConfig, distill, distillation_loss, run_sampler
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.model import SWAMTransformer
from swam_pipeline.model.training import TRAIN_PRESETS, make_scheduler
from swam_pipeline.planner import Planner
from swam_pipeline.sampling import make_sampler

SMALL = small_world()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    return micro_run(tmp_path_factory.mktemp("distill"), SMALL, "train")


def test_the_student_learns_the_teachers_sampler():
    """Trained through its one step, the student lands nearer the teacher's five-step result than the teacher's own
    one step does."""
    torch.manual_seed(0)
    teacher = SWAMTransformer(**SWAMTransformer.load_config_from_preset("micro"))
    with torch.no_grad():
        for parameter in teacher.parameters():
            parameter.add_(0.05 * torch.randn_like(parameter))  # the zero-initialised heads too: a teacher that moves
    scheduler = make_scheduler(dataclasses.replace(TRAIN_PRESETS["micro"], prediction_type="v_prediction"))
    data = random_latent_segments()
    config = DistillConfig(steps=40, batch_size=4, warmup_steps=2, learning_rate=1e-3, noise_scale=1.0)
    batch = data.batch(torch.arange(4))
    five, one = (make_sampler("ddim", scheduler, steps, "trailing") for steps in (5, 1))
    target = run_sampler(teacher, five, batch, config, seed=7, grad=False)
    before = float(distillation_loss(teacher, run_sampler(teacher, one, batch, config, seed=7, grad=False), target))
    student, cost = distill(teacher, scheduler, data, config)
    after = float(distillation_loss(student, run_sampler(student, one, batch, config, seed=7, grad=False), target))
    assert cost["steps"] == 40 and np.isfinite(cost["final_loss"])
    assert after < 0.7 * before, (before, after)


def test_swam_distill_writes_a_checkpoint_every_planner_loads(run_dir, capsys):
    assert main(["distill", "--run-dir", str(run_dir), "--preset", "micro", "--threads", "1"]) == 0
    student = run_dir / "ckpt_distilled"
    info = json.loads((student / "planner.json").read_text())
    assert info["sampling"]["steps"] == 1 and info["sampling"]["sampler"] == "ddim"
    summary = json.loads((student / "distill_report.json").read_text())
    assert len(summary["val_ate"]) == 3 and all(np.isfinite(v) for v in summary["val_ate"].values())
    assert set(summary["val_distance_to_teacher_5_steps"]) == {"teacher", "student"}
    live = summary["live_model"]
    assert live["model"] in ("student", "teacher") and "val ATE student - teacher" in live["reason"]
    from stages.live import live_checkpoint

    chosen, why = live_checkpoint(run_dir)
    assert chosen == (student if live["model"] == "student" else run_dir / "ckpt") and live["reason"] in why
    from conftest import free_endpoint

    capsys.readouterr()
    argv = ["live", "--run-dir", str(run_dir), "--listen", free_endpoint(), "--no-record", "--duration", "0.3"]
    assert main([*argv, "--threads", "1"]) == 0
    assert f"planning with {chosen}: {why}" in capsys.readouterr().err

    planner = Planner.from_pretrained(student)
    assert planner.num_steps == 1
    frame = np.full((*planner.image_size, 3), 90, np.uint8)
    goal = np.roll(frame, 3, axis=1)
    first, again = (planner.plan(frame, goal, seed=4, decode_frames=False) for _ in range(2))
    np.testing.assert_array_equal(first.waypoints_units, again.waypoints_units)  # deterministic for a seed
    assert not np.array_equal(first.waypoints_units, planner.plan(frame, goal, seed=5).waypoints_units)
    capsys.readouterr()
    assert main(["distill", "--run-dir", str(run_dir), "--preset", "micro"]) == 0
    assert "ckpt_distilled is up to date" in capsys.readouterr().err

    assert main(["denoise", "--run-dir", str(run_dir), "--ckpt", str(student), "--force"]) == 0
    samples = [r.message for r in ChannelReader(run_dir / "04_denoised.mcap").messages([channels.DENOISED.topic])]
    assert samples and all(s.steps == 1 for s in samples)
    assert main(["denoise", "--run-dir", str(run_dir), "--ckpt", str(student), "--steps", "2", "--force"]) == 0
    samples = [r.message for r in ChannelReader(run_dir / "04_denoised.mcap").messages([channels.DENOISED.topic])]
    assert all(s.steps == 2 for s in samples)


def test_the_live_model_is_the_student_unless_val_shows_it_worse():
    from swam_pipeline.distill import live_choice

    ids = [f"traj{i}/seg0" for i in range(30)]
    teacher = np.linspace(1.0, 2.0, 30)
    noise = np.sin(np.arange(30)) * 0.05
    tie = live_choice(ids, teacher.tolist(), (teacher + noise).tolist())
    assert tie["model"] == "student" and "not worse" in tie["reason"]
    worse = live_choice(ids, teacher.tolist(), (teacher + 0.3 + noise).tolist())
    assert worse["model"] == "teacher" and worse["interval"]["interval"][0] > 0 and "plans worse" in worse["reason"]
    better = live_choice(ids, teacher.tolist(), (teacher - 0.3 + noise).tolist())
    assert better["model"] == "student"
    assert live_choice([], [], [])["model"] == "teacher"


def test_live_on_a_run_without_a_student_plans_with_its_checkpoint(tmp_path):
    from stages.live import live_checkpoint

    chosen, why = live_checkpoint(tmp_path)
    assert chosen == tmp_path / "ckpt" and "no distilled student" in why


def test_a_student_never_overwrites_its_teacher(run_dir, capsys):
    teacher = run_dir / "ckpt"
    before = sorted(p.name for p in teacher.iterdir())
    for out in (teacher, run_dir):  # the teacher itself, or a folder holding it
        argv = ["distill", "--run-dir", str(run_dir), "--preset", "micro", "--out", str(out)]
        assert main(argv) == 2
        assert "a student never overwrites its teacher" in capsys.readouterr().err
    assert sorted(p.name for p in teacher.iterdir()) == before


def test_live_bench_times_the_runs_live_model_for_the_report(run_dir, capsys):
    from swam_pipeline.evaluation.report import live_lines

    argv = ["live-bench", "--run-dir", str(run_dir), "--rates", "4", "--seconds", "2", "--threads", "1"]
    assert main(argv) == 0
    document = json.loads((run_dir / "live_bench.json").read_text())
    (rate,) = document["rates"]
    assert rate["input_hz"] == 4 and rate["frames"] >= 6 and rate["plans"] >= 1
    assert rate["latency_p90_s"] >= rate["latency_median_s"] > 0
    assert {"receive", "queue", "encode", "denoise"} <= set(rate["bridge_parts_median_s"])
    capsys.readouterr()
    assert main(argv) == 0 and "live_bench.json is up to date" in capsys.readouterr().err
    from stages.run_description import live_bench_info

    lines = "\n".join(live_lines(live_bench_info(run_dir)))  # what `swam score` puts in the report
    assert "| 4 Hz |" in lines and document["checkpoint"] in lines
    theirs = run_dir / "live_bench.json"
    theirs.write_text('{"a user": "file"}')
    assert main(argv) == 2 and "not written by swam live-bench" in capsys.readouterr().err
    assert theirs.read_text() == '{"a user": "file"}'
