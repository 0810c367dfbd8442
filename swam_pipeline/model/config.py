"""The configuration of one SWAM training run: one dataclass, as LeRobot keeps one per thing."""

from __future__ import annotations

from dataclasses import dataclass, field

from swam_pipeline.budget import StopRule
from swam_pipeline.errors import InputError

PREDICTION_TYPES = ("epsilon", "v_prediction")
# The actions' noise level in training: the frames' own ("shared", the paper's single timestep), drawn on its own
# uniformly ("uniform"), or on its own with half the draws in the top 30 % of the schedule ("high"), where the
# actions are decided from start and goal alone. Sampling always runs both at one timestep.
ACTION_TIMESTEP_SAMPLINGS = ("shared", "uniform", "high")


@dataclass(frozen=True)
class TrainConfig:
    r"""
    How to train SWAM (or, with `world_model`, nwm_nomad's world model). The model's shape is the preset's
    (`presets.SWAM_PRESETS`); what changes how the model is built is passed on by `model_kwargs()`.

    Parameters:
        preset (`str`, defaults to `"tiny"`): the shape preset.
        steps (`int`, defaults to 3000): training steps, unless `budget_s` sets them.
        budget_s (`float`, defaults to 0.0): wall-clock seconds of training; when positive, `steps` is set from the
            time of the first steps (`swam_pipeline.budget`), so every learned method gets the same budget on a
            machine.
        batch_size (`int`, defaults to 16): segments per step (over all data-parallel processes).
        learning_rate, adam_eps, grad_clip: Adam's and the gradient clipping's settings.
        warmup_steps (`int`, defaults to 100): linear warm-up before the cosine decay (the paper's 1,000 on its 10x
            longer runs).
        use_depth, use_tsr, use_vgar (`bool`, default `True`): the paper's Table 5 switches.
        vgar_stop_gradient (`bool`, defaults to `True`): VGAR's loss (and TSR's, which sees VGAR's output) trains the
            VGAR module only: flowing into the shared final-layer tokens it pulled them away from what the denoiser
            needs (docs/model.md). `False`: the paper's wording.
        lambda_tsr (`float`, defaults to 0.1): weight of the trajectory-scale regulariser.
        num_train_timesteps, beta_schedule: the DDPM schedule.
        noise_schedule (`dict`, *optional*): a pretrained model's scheduler config (`swam train --init-from DIR` reads
            DIR's `scheduler/`); training noises with it, and its prediction type, instead of the DDPM schedule.
        prediction_type (`str`, defaults to `"epsilon"`): the diffusion target, `"epsilon"` (the paper's) or
            `"v_prediction"`: an epsilon model's small error at high noise is multiplied by 1/sqrt(alpha_bar) when the
            clean sample is rebuilt; v-prediction keeps it bounded.
        bf16, gradient_checkpointing (`bool`): GPU memory and speed switches.
        fsdp (`bool`, defaults to `False`): under torchrun, shard the weights, gradients and Adam state over the
            processes (FSDP2, parameters gathered in bf16) instead of replicating them (DDP): full fine-tuning of
            CogVideoX-5b needs 84 GiB for its fp32 weights, gradients and Adam state alone.
        checkpoint_every (`int`, defaults to 500): steps between atomic checkpoints.
        seed (`int`, defaults to 0): batches, noise and initial weights.
        rope_base_frames (`int`, defaults to 0): variable-length training: the temporal RoPE positions of longer
            segments are interpolated into this many latent frames; 0 for fixed-length training.
        token_budget (`int`, defaults to 0): variable-length training: each step's batch holds as many segments of
            its length as fit in this many visual and action tokens (`training.segment_batch_sizes`); 0: the tokens
            of `batch_size` segments of the shortest length.
        longest_horizon (`int`, defaults to 0): variable-length training: the steps of the longest segments trained on,
            the longest plan the model is asked for; 0 when not recorded.
        world_model (`bool`, defaults to `False`): train the action-conditioned world model of the nwm_nomad
            baselines instead (the same backbone denoising the frames given the start frame and the clean actions).
        condition_loss_weight (`float`, defaults to 0.0): weight of the auxiliary regression of the clean
            standardised actions from the `ConditionEncoder`'s vector, as GNM regresses its path (segments longer
            than the horizon skip it).
        condition_lr_scale (`float`, defaults to 1.0): the condition encoder's learning rate as a multiple of
            `learning_rate`.
        condition_batch_size (`int`, defaults to 0): extra segments per step for the condition loss alone.
        condition_goal_steps (`tuple[int, ...]`, defaults to ()): the extra segments' goals may also lie this many
            frames ahead, each with the path to it at the horizon's steps (the latent cache's rescaled goals, `swam
            latents --goal-steps`): with every goal 8 frames after its start, the start alone tells how far the robot
            goes, and the encoder need not read the goal.
        use_condition_encoder (`bool`, defaults to `True`): the `ConditionEncoder` beside the transformer; `False` is
            the `swam_no_condition_encoder` ablation.
        frame_prior (`str`, defaults to `"none"`): `SWAMTransformer.frame_prior`: `"none"` diffuses the frame latents,
            `"blend"` their residual from the blend of the start and goal latents.
        condition_to_frames (`bool`, defaults to `False`): `SWAMTransformer.condition_to_frames`.
        pair_condition (`bool`, defaults to `False`): `SWAMTransformer.pair_condition`.
        condition_tokens (`str`, defaults to `"none"`): `SWAMTransformer.condition_tokens`.
        lora_rank (`int`, defaults to 0): fine-tune a pretrained backbone (`--init-from`) through LoRA adapters of this
            rank on its blocks' projections (`swam_pipeline.model.lora`), the rest of it frozen; SWAM's own modules
            train in full. 0: every weight trains.
        lora_alpha (`float`, defaults to 0.0): the adapters' scale is lora_alpha / lora_rank; 0 takes the rank.
        frozen_dtype (`str`, defaults to `"float32"`): the dtype the frozen pretrained weights are kept in under LoRA
            (`"bfloat16"` halves their memory on a GPU).
        action_timestep_sampling (`str`, defaults to `"shared"`): the actions' noise level in training
            (`ACTION_TIMESTEP_SAMPLINGS`); other than "shared", the model gets an embedding of the actions' own
            timestep (`SWAMTransformer.action_time_embedding`).
        frame_loss_weight, action_loss_weight (`float`, default 1.0): weights of the frames' (RGB and depth) and the
            actions' diffusion losses in the total.
        action_regression_weight (`float`, defaults to 0.0): weight of the regression of the clean actions by the
            transformer's own action pathway at t = T from start and goal alone (`training.regress_from_conditions`),
            on the `condition_batch_size` extra segments: the regression loss that teaches the ConditionEncoder, sent
            through the transformer's action tokens instead (docs/results.md, "the backbone as a plain regressor").
        stop_rule (`StopRule`, defaults to the rule off): the study's budget rule (`swam_pipeline.budget.StopRule`):
            when active, `steps` is its cap over `examples_per_step` and training keeps the weights of its best val
            check (SWAM: the val ATE; the world model: its val loss) and stops when they stop improving.
    """

    preset: str = "tiny"
    steps: int = 3000
    budget_s: float = 0.0
    batch_size: int = 16
    learning_rate: float = 1e-4
    adam_eps: float = 1e-15
    warmup_steps: int = 100
    grad_clip: float = 1.0
    use_depth: bool = True
    use_tsr: bool = True
    use_vgar: bool = True
    vgar_stop_gradient: bool = True
    lambda_tsr: float = 0.1
    # TSR on the diffusion's own x0 estimate of the actions too, not only on VGAR's detached output: the paper's loss
    # trains the backbone with it (without VGAR it always acts on the x0 estimate).
    tsr_on_diffusion: bool = False
    num_train_timesteps: int = 1000
    beta_schedule: str = "squaredcos_cap_v2"
    bf16: bool = False
    gradient_checkpointing: bool = False
    fsdp: bool = False
    checkpoint_every: int = 500
    seed: int = 0
    rope_base_frames: int = 0
    token_budget: int = 0
    longest_horizon: int = 0
    prediction_type: str = "epsilon"
    world_model: bool = False
    condition_loss_weight: float = 0.0
    condition_lr_scale: float = 1.0
    condition_batch_size: int = 0
    condition_goal_steps: tuple[int, ...] = ()
    use_condition_encoder: bool = True
    frame_prior: str = "none"
    condition_to_frames: bool = False
    pair_condition: bool = False
    condition_tokens: str = "none"
    action_timestep_sampling: str = "shared"
    lora_rank: int = 0
    lora_alpha: float = 0.0
    frozen_dtype: str = "float32"
    frame_loss_weight: float = 1.0
    action_loss_weight: float = 1.0
    action_regression_weight: float = 0.0
    noise_schedule: dict | None = None
    stop_rule: StopRule = field(default_factory=StopRule)

    @property
    def examples_per_step(self) -> int:
        """(start, goal, path) triples a step's losses see: the clips and the condition loss's extra pairs."""
        extra = self.condition_batch_size if (self.condition_loss_weight or self.action_regression_weight) else 0
        return self.batch_size + extra

    def __post_init__(self):
        if self.world_model and (self.use_tsr or self.use_vgar):
            raise InputError("world model", "has no actions to regularise or refine: train it without TSR and VGAR")
        if self.action_timestep_sampling not in ACTION_TIMESTEP_SAMPLINGS:
            raise InputError(
                f"action timestep sampling {self.action_timestep_sampling!r}",
                f"choose one of {', '.join(ACTION_TIMESTEP_SAMPLINGS)}",
            )

        prediction = (self.noise_schedule or {}).get("prediction_type", self.prediction_type)
        if self.action_regression_weight and prediction == "epsilon":
            raise InputError(
                f"action regression weight {self.action_regression_weight}",
                "regresses the clean actions at t = T, which an epsilon model divides by sqrt(alpha_bar_T) (near 0): "
                "train with prediction_type v_prediction",
            )

    def model_kwargs(self) -> dict:
        kwargs = {
            "use_depth": self.use_depth,
            "use_vgar": self.use_vgar,
            "rope_base_frames": self.rope_base_frames,
            "longest_horizon": self.longest_horizon,
            "frame_prior": self.frame_prior,
            "pair_condition": self.pair_condition,
            "condition_tokens": "none" if self.world_model else self.condition_tokens,
            "action_time_embedding": self.action_timestep_sampling != "shared" and not self.world_model,
            "condition_to_frames": self.condition_to_frames and self.use_condition_encoder and not self.world_model,
        }
        return {**kwargs, "condition_width": 0} if self.world_model or not self.use_condition_encoder else kwargs
