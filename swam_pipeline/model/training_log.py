"""What a training run keeps beside its checkpoint: every step's losses and throughput (/train/step) and decoded
previews of the model's one-step estimates (/train/preview), in its train_log.mcap."""

from __future__ import annotations

import pathlib
import time

import numpy as np
import torch

from swam_pipeline import channels
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, to_timestamp
from swam_pipeline.messages import compressed_image, encode_jpeg
from swam_pipeline.model.training import StepRecord, clean_estimate, make_scheduler, noise_batch
from swam_pipeline.proto.swam.training_pb2 import TrainingStep


class TrainingLog:
    """Step records kept in memory and written whole into each checkpoint (so a resumed run keeps its history)."""

    def __init__(self, previous: pathlib.Path | None):
        self.steps: list[tuple[int, TrainingStep]] = []
        self.previews: list[tuple[int, object]] = []
        if previous is not None and previous.is_file():
            reader = ChannelReader(previous)
            self.steps = [(r.log_time_ns, r.message) for r in reader.messages([channels.TRAINING_STEP.topic])]
            self.previews = [(r.log_time_ns, r.message) for r in reader.messages([channels.TRAINING_PREVIEW.topic])]

    def last_step(self) -> int:
        return self.steps[-1][1].step + 1 if self.steps else 0

    def final_loss(self) -> float:
        return self.steps[-1][1].loss if self.steps else float("nan")

    def add(self, record: StepRecord) -> None:
        # A resumed run repeats the steps after its checkpoint: keep the newer record.
        while self.steps and self.steps[-1][1].step >= record.step:
            self.steps.pop()
        now = time.time_ns()
        losses = record.losses
        self.steps.append(
            (
                now,
                TrainingStep(
                    timestamp=to_timestamp(now),
                    step=record.step,
                    loss=losses["total"],
                    loss_rgb=losses["rgb"],
                    loss_depth=losses["depth"],
                    loss_actions=losses["actions"],
                    loss_vgar=losses["vgar"],
                    loss_tsr=losses["tsr"],
                    loss_condition=losses.get("condition", 0.0),
                    learning_rate=record.learning_rate,
                    samples_per_second=record.samples_per_second,
                    grad_norm=record.grad_norm,
                ),
            )
        )

    def write(self, path: pathlib.Path, new_previews: list) -> None:
        self.previews.extend(new_previews)
        with ChannelWriter(path) as writer:
            for time_ns, message in self.steps:
                writer.write(channels.TRAINING_STEP, message, time_ns)
            for time_ns, message in self.previews:
                writer.write(channels.TRAINING_PREVIEW, message, time_ns)


class TrainingPreviews:
    """One-step x0 estimates of two fixed training segments at t = T/2, decoded: true frames above, predicted below."""

    def __init__(self, vae_dir: pathlib.Path, data, config):
        from swam_pipeline.vae import load_vae

        self.vae = load_vae(vae_dir) if (vae_dir / "config.json").is_file() else None
        self.data, self.config = data, config
        self.scheduler = make_scheduler(config)

    @torch.no_grad()
    def render(self, model, step: int) -> list:
        if self.vae is None or self.data.rgb_clips is not None:
            return []
        from swam_pipeline.vae import decode, tensor_to_rgb

        rows = self.data.lengths[min(self.data.lengths)]
        batch = self.data.batch(rows[torch.tensor([0, len(rows) // 2])], model.device)
        t = torch.full((2,), self.scheduler.config.num_train_timesteps // 2)
        noised = noise_batch(
            model,
            self.scheduler,
            batch,
            t,
            torch.Generator().manual_seed(0),
            self.config.use_depth,
            self.config.world_model,
        )
        was_training = model.training
        model.eval()
        out = model(**noised.inputs)
        model.train(was_training)
        estimate = noised.latents("rgb", clean_estimate(self.scheduler, noised.inputs["noisy_rgb"], out.rgb, t))
        shown = []
        for sample in range(2):
            true = tensor_to_rgb(decode(self.vae, batch["target_rgb"][sample : sample + 1].flatten(0, 1)[:, None]))[
                :, 0
            ]
            predicted = tensor_to_rgb(decode(self.vae, estimate[sample : sample + 1].flatten(0, 1)[:, None]))[:, 0]
            shown.append(
                np.concatenate([np.concatenate(list(true), axis=1), np.concatenate(list(predicted), axis=1)], axis=0)
            )
        now = time.time_ns()
        return [
            (
                now,
                compressed_image(now, f"preview_step_{step}", encode_jpeg(np.concatenate(shown, axis=0), 90), "jpeg"),
            )
        ]
