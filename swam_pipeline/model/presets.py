"""What each preset is, in one place: `micro` for tests (seconds), `tiny` for the default pipeline (minutes on 2
cores), and the shapes of the real CogVideoX transformers for users with their weights and GPUs.

SWAM_PRESETS holds the model's shape (SWAMTransformer arguments), TRAIN_PRESETS how it trains (TrainConfig),
WORLD_MODEL_PRESETS nwm_nomad's world model, which shares SWAM's shape and budget.
"""

from __future__ import annotations

import dataclasses

from swam_pipeline.budget import preset_steps
from swam_pipeline.datasets.actions import GOAL_STEPS
from swam_pipeline.model.config import TrainConfig

SWAM_PRESETS: dict[str, dict] = {
    # Latents of the micro VAE: 4 channels, 8x8.
    "micro": dict(
        latent_channels=4,
        num_attention_heads=2,
        attention_head_dim=16,
        time_embed_dim=32,
        text_embed_dim=32,
        num_layers=2,
        sample_width=8,
        sample_height=8,
        sample_frames=8,
        condition_width=8,
    ),
    # Latents of the tiny VAE: 8 channels, 16x16 (64x64 frames); 4x4 patches keep 16 tokens per frame, each
    # carrying 4 streams x 8 channels x 16 pixels.
    "tiny": dict(
        latent_channels=8,
        num_attention_heads=4,
        attention_head_dim=32,
        time_embed_dim=128,
        text_embed_dim=128,
        num_layers=4,
        sample_width=16,
        sample_height=16,
        sample_frames=8,
        patch_size=4,
        condition_width=32,
    ),
    # THUDM/CogVideoX-2b's transformer: sincos positions, 4x temporal VAE, 480x720 frames.
    "cogvideox-2b": dict(
        latent_channels=16,
        num_attention_heads=30,
        attention_head_dim=64,
        time_embed_dim=512,
        text_embed_dim=4096,
        num_layers=30,
        sample_width=90,
        sample_height=60,
        sample_frames=49,
        temporal_compression_ratio=4,
        use_rotary_positional_embeddings=False,
        condition_width=128,
    ),
    # THUDM/CogVideoX-5b's transformer: rotary positions.
    "cogvideox-5b": dict(
        latent_channels=16,
        num_attention_heads=48,
        attention_head_dim=64,
        time_embed_dim=512,
        text_embed_dim=4096,
        num_layers=42,
        sample_width=90,
        sample_height=60,
        sample_frames=49,
        temporal_compression_ratio=4,
        use_rotary_positional_embeddings=True,
        condition_width=128,
    ),
}

TRAIN_PRESETS: dict[str, TrainConfig] = {
    "micro": TrainConfig(
        preset="micro",
        steps=6,
        batch_size=4,
        warmup_steps=2,
        checkpoint_every=3,
        learning_rate=1e-3,
        condition_loss_weight=1.0,
        condition_batch_size=8,
    ),
    # v-prediction: an epsilon model's error at large t, divided by sqrt(alpha_bar), turned DDIM samples into noise.
    # The condition loss, its learning-rate scale and extra segments make the action tokens read start and goal. The
    # measurements behind both: docs/results.md.
    "tiny": TrainConfig(
        preset="tiny",
        steps=preset_steps("tiny", "swam", 1500),
        batch_size=16,
        warmup_steps=100,
        checkpoint_every=250,
        learning_rate=3e-4,
        prediction_type="v_prediction",
        condition_loss_weight=1.0,
        condition_lr_scale=5.0,
        condition_batch_size=64,
        condition_goal_steps=GOAL_STEPS,
    ),
    # Fine-tuning a pretrained CogVideoX (`swam train --init-from DIR` defaults to it), the paper's recipe: Adam at
    # 1e-4 with eps 1e-15, 1,000 warm-up steps, clipping at 1.0, bf16 autocast, gradient checkpointing, batch 1 (one
    # segment per process under torchrun), no wall-clock budget. The paper gives no step count: 20,000 is ours. The
    # noise schedule and prediction type are the pretrained model's; SWAM's condition loss is tiny's, chosen on the
    # synthetic world's val and not measured at this scale.
    "cogvideox": TrainConfig(
        preset="cogvideox",
        steps=20_000,
        batch_size=1,
        warmup_steps=1000,
        checkpoint_every=500,
        learning_rate=1e-4,
        adam_eps=1e-15,
        grad_clip=1.0,
        bf16=True,
        gradient_checkpointing=True,
        condition_loss_weight=1.0,
        condition_lr_scale=5.0,
        condition_batch_size=16,
        condition_goal_steps=GOAL_STEPS,
    ),
}
# The training presets that fine-tune a pretrained backbone and have no shape of their own.
PRETRAINED_PRESETS = ("cogvideox",)

# nwm_nomad's world model: SWAM's backbone and preset, RGB only, for the steps SWAM's wall-clock budget bought it.
WORLD_MODEL_PRESETS: dict[str, TrainConfig] = {
    name: dataclasses.replace(
        config,
        steps=preset_steps(name, "world_model", config.steps),
        world_model=True,
        use_depth=False,
        use_tsr=False,
        use_vgar=False,
        condition_loss_weight=0.0,
        condition_batch_size=0,
        condition_goal_steps=(),
    )
    for name, config in TRAIN_PRESETS.items()
}
