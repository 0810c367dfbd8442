"""Building SWAM from a pretrained CogVideoX transformer, and checking that it starts as that model."""

from __future__ import annotations

import json
import pathlib

import torch
from diffusers import CogVideoXTransformer3DModel

from swam_pipeline.errors import InputError, MissingResourceError
from swam_pipeline.model.transformer import BACKBONE_KEYS, SWAMTransformer


def _transformer_folder(folder: str | pathlib.Path) -> pathlib.Path:
    folder = pathlib.Path(folder)
    if (folder / "transformer" / "config.json").is_file():
        folder = folder / "transformer"
    if not (folder / "config.json").is_file():
        raise MissingResourceError(
            f"no CogVideoX transformer at {folder}: expected a diffusers folder with config.json and the weights "
            "(e.g. the transformer/ folder of THUDM/CogVideoX-2b or CogVideoX-5b)"
        )
    return folder


def cogvideox_config(folder: str | pathlib.Path) -> dict:
    """The config of a local CogVideoX transformer folder, read without its weights."""
    path = _transformer_folder(folder) / "config.json"
    try:
        return json.loads(path.read_text())
    except ValueError as error:
        raise InputError(path, f"not a JSON config ({error})") from None


def check_latents_vae(folder: str | pathlib.Path, latents_vae: dict, latents: str | pathlib.Path) -> str | None:
    """Refuses a latent cache (`latents`, its swam.latents metadata `latents_vae`) made with another VAE than the one
    the pretrained CogVideoX at `folder` was trained on: CogVideoX-2b's and -5b's VAEs scale their latents by 1.15258
    and 0.7. Returns a note when the pretrained folder has no vae/ to compare with."""
    vae_config = _transformer_folder(folder).parent / "vae" / "config.json"
    if not vae_config.is_file():
        return f"{folder} has no vae/config.json beside its transformer: the latents' VAE could not be checked"
    try:
        expected = json.loads(vae_config.read_text())
    except ValueError as error:
        raise InputError(vae_config, f"not a JSON config ({error})") from None
    for key in ("scaling_factor", "latent_channels"):
        ours, theirs = latents_vae.get(key), expected.get(key)
        if ours is None or theirs is None:
            continue
        if abs(float(ours) - float(theirs)) > 1e-6 * max(1.0, abs(float(theirs))):
            raise InputError(
                latents,
                f"its latents come from a VAE with {key} {float(ours):g} ({latents_vae.get('vae', 'unknown')}) and "
                f"{folder} was trained on its own VAE's ({key} {float(theirs):g}): cache them with `swam latents "
                f"--vae {vae_config.parent}`",
            )
    return None


def load_cogvideox_transformer(folder: str | pathlib.Path) -> CogVideoXTransformer3DModel:
    """A CogVideoXTransformer3DModel from a local diffusers folder (the model folder or its transformer/)."""
    folder = _transformer_folder(folder)
    try:
        return CogVideoXTransformer3DModel.from_pretrained(folder)
    except (OSError, ValueError, RuntimeError) as error:
        raise InputError(folder, f"not a loadable CogVideoXTransformer3DModel ({error})") from None


def swam_from_cogvideox(
    backbone: CogVideoXTransformer3DModel,
    use_depth: bool = True,
    use_vgar: bool = True,
    horizon: int = 8,
    condition_width: int = 128,
    **overrides,
) -> SWAMTransformer:
    """A SWAM model holding `backbone`'s weights; the input channels CogVideoX lacks start at zero."""
    config = backbone.config
    if config.patch_size_t is not None or config.ofs_embed_dim:
        raise InputError(
            "--init-from",
            "CogVideoX 1.5 (temporal patches, ofs) is not supported; use CogVideoX-2b, -5b or -5b-I2V",
        )
    latent_channels = config.out_channels or config.in_channels
    if config.in_channels not in (latent_channels, 2 * latent_channels):
        raise InputError(
            "--init-from",
            f"in_channels {config.in_channels}: expected {latent_channels} (T2V) or {2 * latent_channels} (I2V)",
        )
    model = SWAMTransformer(
        latent_channels=latent_channels,
        horizon=horizon,
        use_depth=use_depth,
        use_vgar=use_vgar,
        condition_width=condition_width,
        **{key: config[key] for key in BACKBONE_KEYS},
        **overrides,
    )
    state = fit_text_positions(backbone.state_dict(), config.max_text_seq_length, horizon)
    target = model.backbone.state_dict()
    patch = state.pop("patch_embed.proj.weight")
    expanded = torch.zeros_like(target["patch_embed.proj.weight"])
    expanded[:, : patch.shape[1]] = patch
    state["patch_embed.proj.weight"] = expanded
    missing, unexpected = model.backbone.load_state_dict(state, strict=False)
    if unexpected or any(not name.endswith("pos_embedding") for name in missing):
        raise InputError("--init-from", f"weights do not fit: missing {missing}, unexpected {unexpected}")
    return model


LEARNED_POSITIONS = "patch_embed.pos_embedding"


def fit_text_positions(state: dict, text_length: int, horizon: int) -> dict:
    """A CogVideoX state dict for `horizon` text tokens instead of `text_length`: learned positions (5b-I2V) keep the
    first `horizon` text positions, where SWAM's action tokens sit, and every video position."""
    positions = state.get(LEARNED_POSITIONS)
    if positions is None or text_length == horizon:
        return state
    return {**state, LEARNED_POSITIONS: torch.cat([positions[:, :horizon], positions[:, text_length:]], dim=1)}


@torch.no_grad()
def init_difference(
    backbone: CogVideoXTransformer3DModel, model: SWAMTransformer, seed: int = 0, num_frames: int | None = None
) -> float:
    """Largest |RGB output of SWAM - output of CogVideoX| for one random input with SWAM's new inputs at zero.

    The new inputs are the depth streams, the goal slot of the condition and the actions; for an
    I2V backbone the start latent is its image condition.
    """
    config = backbone.config
    generator = torch.Generator().manual_seed(seed)
    channels = model.config.latent_channels
    frames = num_frames or max(2, (config.sample_frames - 1) // config.temporal_compression_ratio + 1)
    positions_hold_text = config.use_learned_positional_embeddings or not config.use_rotary_positional_embeddings
    if positions_hold_text:
        # sincos and learned positions are tied to the sample size and to the text length, which SWAM sets to the
        # horizon.
        frames = (config.sample_frames - 1) // config.temporal_compression_ratio + 1
    height, width = config.sample_height, config.sample_width
    noisy = torch.randn(1, frames, channels, height, width, generator=generator)
    start = (
        torch.randn(1, channels, height, width, generator=generator)
        if config.in_channels == 2 * channels
        else torch.zeros(1, channels, height, width)
    )
    condition = torch.zeros_like(noisy)
    condition[:, 0] = start
    timestep = torch.tensor([int(torch.randint(0, 1000, (1,), generator=generator))])
    rotary = model.rotary_embedding(frames, height, width)

    reference = backbone
    if config.max_text_seq_length != model.config.horizon and positions_hold_text:
        # The same model with SWAM's text length: its positions are laid out over text and video tokens together.
        settings = {key: value for key, value in config.items() if not key.startswith("_")}
        reference = CogVideoXTransformer3DModel.from_config({**settings, "max_text_seq_length": model.config.horizon})
        state = fit_text_positions(backbone.state_dict(), config.max_text_seq_length, model.config.horizon)
        reference.load_state_dict(state, strict=False)
    reference_input = noisy if config.in_channels == channels else torch.cat([noisy, condition], dim=2)
    text = torch.zeros(1, model.config.horizon, config.text_embed_dim)
    expected = reference.eval()(
        hidden_states=reference_input, encoder_hidden_states=text, timestep=timestep, image_rotary_emb=rotary
    ).sample

    actions = torch.randn(1, model.config.horizon, model.config.action_dim, generator=generator)
    depth = torch.zeros_like(noisy) if model.config.use_depth else None
    output = model.eval()(
        noisy,
        condition,
        actions,
        timestep,
        depth,
        torch.zeros_like(noisy) if depth is not None else None,
        image_rotary_emb=rotary,
    )
    return float((output.rgb - expected).abs().max())


def random_swam(cogvideox: dict, device: str | torch.device = "meta", **swam_kwargs) -> SWAMTransformer:
    """SWAM on a CogVideoX transformer config with random weights, for measuring memory and speed without the real
    ones: built on the meta device and then allocated on `device` once (building on a GPU would hold the CogVideoX
    model and SWAM's copy of it at once: about 45 GB for 5b). On "meta" the model has shapes only."""
    config = {k: v for k, v in cogvideox.items() if not k.startswith("_")}
    with torch.device("meta"):
        model = swam_from_cogvideox(CogVideoXTransformer3DModel(**config), **swam_kwargs)
    if torch.device(device).type == "meta":
        return model
    model.to_empty(device=device)
    with torch.no_grad():
        for module in model.modules():
            for reset in ("reset_parameters", "_reset_parameters"):
                if hasattr(module, reset) and list(module.parameters(recurse=False)):
                    getattr(module, reset)()
                    break
        patch = model.backbone.patch_embed
        if getattr(patch, "pos_embedding", None) is not None:  # sincos positions (2b): a buffer to_empty left unset
            patch.pos_embedding.copy_(
                patch._get_positional_embeddings(
                    config["sample_height"], config["sample_width"], config["sample_frames"]
                )
            )
    return model
