"""Model presets: `micro` for tests (seconds), `tiny` for the default pipeline (minutes on 2 cores),
and the shapes of the real CogVideoX transformers for users with their weights and GPUs."""

from __future__ import annotations

SWAM_PRESETS: dict[str, dict] = {
    # Latents of the micro VAE: 4 channels, 8x8.
    "micro": dict(latent_channels=4, num_attention_heads=2, attention_head_dim=16, time_embed_dim=32, text_embed_dim=32, num_layers=2,
                  sample_width=8, sample_height=8, sample_frames=8, condition_width=8),
    # Latents of the tiny VAE: 8 channels, 16x16 (64x64 frames); 4x4 patches keep 16 tokens per frame, each
    # carrying 4 streams x 8 channels x 16 pixels.
    "tiny": dict(latent_channels=8, num_attention_heads=4, attention_head_dim=32, time_embed_dim=128, text_embed_dim=128, num_layers=4,
                 sample_width=16, sample_height=16, sample_frames=8, patch_size=4, condition_width=32),
    # THUDM/CogVideoX-2b's transformer: sincos positions, 4x temporal VAE, 480x720 frames.
    "cogvideox-2b": dict(latent_channels=16, num_attention_heads=30, attention_head_dim=64, time_embed_dim=512, text_embed_dim=4096, num_layers=30,
                         sample_width=90, sample_height=60, sample_frames=49, temporal_compression_ratio=4, use_rotary_positional_embeddings=False,
                         condition_width=128),
    # THUDM/CogVideoX-5b's transformer: rotary positions.
    "cogvideox-5b": dict(latent_channels=16, num_attention_heads=48, attention_head_dim=64, time_embed_dim=512, text_embed_dim=4096, num_layers=42,
                         sample_width=90, sample_height=60, sample_frames=49, temporal_compression_ratio=4, use_rotary_positional_embeddings=True,
                         condition_width=128),
}
