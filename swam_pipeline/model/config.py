"""The configuration of one SWAM training run (LeRobot's way: one dataclass, each field documented where it is
defined)."""

from __future__ import annotations

from dataclasses import dataclass

from swam_pipeline.errors import InputError

PREDICTION_TYPES = ("epsilon", "v_prediction")


@dataclass(frozen=True)
class TrainConfig:
    """How to train SWAM (or, with world_model, nwm_nomad's world model): the shape is the preset's
    (presets.SWAM_PRESETS), what changes the model's build is passed on by model_kwargs(). Each field is documented
    beside it."""

    preset: str = "tiny"
    steps: int = 3000
    # Wall-clock seconds of training; when positive, `steps` is set from the time of the first steps
    # (swam_pipeline.budget)
    # so that every learned method gets the same budget on this machine. 0: train `steps` steps.
    budget_s: float = 0.0
    batch_size: int = 16
    learning_rate: float = 1e-4
    adam_eps: float = 1e-15
    warmup_steps: int = 100  # the paper's 1,000 on its 10x longer runs
    grad_clip: float = 1.0
    use_depth: bool = True
    use_tsr: bool = True
    use_vgar: bool = True
    # VGAR's loss (and TSR's, which sees VGAR's output) trains the VGAR module only, not the backbone under it: flowing
    # into the shared final-layer tokens it pulled them away from what the denoiser needs (docs/model.md). False: the
    # paper's wording.
    vgar_stop_gradient: bool = True
    lambda_tsr: float = 0.1
    num_train_timesteps: int = 1000
    beta_schedule: str = "squaredcos_cap_v2"
    bf16: bool = False
    gradient_checkpointing: bool = False
    checkpoint_every: int = 500
    seed: int = 0
    # Variable-length training: temporal RoPE positions of longer segments are interpolated into
    # this many latent frames (the 9-frame segment's 8); 0 for fixed-length training.
    rope_base_frames: int = 0
    # "epsilon" (the paper's objective) or "v_prediction": an epsilon model's small error at high noise levels is
    # multiplied by 1/sqrt(alpha_bar) when the clean sample is rebuilt; v-prediction keeps it bounded.
    prediction_type: str = "epsilon"
    # The action-conditioned world model of the nwm_nomad baselines (NWM's two-stage planner): the same backbone,
    # trained to denoise the frames given the start frame and the clean actions; no goal, no action loss.
    world_model: bool = False
    # Weight of the auxiliary regression of the clean (standardised) actions from the condition encoder's vector, as
    # GNM regresses its path: a direct signal at every noise level, where the diffusion loss needs the conditions only
    # at high noise. Segments longer than the model's horizon (variable-length training) skip it. 0: none.
    condition_loss_weight: float = 0.0
    # The condition encoder's learning rate, as a multiple of learning_rate (a small CNN learns faster than the
    # blocks).
    condition_lr_scale: float = 1.0
    # Extra segments per step for the condition loss alone: the encoder is a small CNN on two latents, so it can see
    # many more segments per step than the transformer at little cost. 0: only the step's batch.
    condition_batch_size: int = 0
    # The ConditionEncoder beside the transformer (the preset's condition_width); False: the action tokens read start
    # and
    # goal through the transformer alone (the swam_no_condition_encoder ablation).
    use_condition_encoder: bool = True
    # SWAMTransformer.frame_prior: "none" diffuses the frame latents themselves, "blend" their residual from the blend
    # of
    # the start and goal latents (the goal slot's residual is zero, so the model need not learn to copy its condition).
    frame_prior: str = "none"
    # SWAMTransformer.condition_to_frames: the condition encoder's vector also modulates the frame tokens.
    condition_to_frames: bool = False
    # SWAMTransformer.pair_condition: every frame slot also carries the start and goal latents.
    pair_condition: bool = False
    # Weights of the frames' diffusion losses (RGB and depth) and of the actions' in the total.
    frame_loss_weight: float = 1.0
    action_loss_weight: float = 1.0

    def __post_init__(self):
        if self.world_model and (self.use_tsr or self.use_vgar):
            raise InputError("world model", "has no actions to regularise or refine: train it without TSR and VGAR")

    def model_kwargs(self) -> dict:
        kwargs = {
            "use_depth": self.use_depth,
            "use_vgar": self.use_vgar,
            "rope_base_frames": self.rope_base_frames,
            "frame_prior": self.frame_prior,
            "pair_condition": self.pair_condition,
            "condition_to_frames": self.condition_to_frames and self.use_condition_encoder and not self.world_model,
        }
        return {**kwargs, "condition_width": 0} if self.world_model or not self.use_condition_encoder else kwargs
