"""Fine-tuning a pretrained CogVideoX backbone with LoRA adapters (peft), so that 5b fits one GPU.

The pretrained blocks stay frozen (in `frozen_dtype`, bf16 on GPUs) and learn through low-rank adapters on their
attention and feed-forward projections; every module SWAM adds (the depth and action heads, the action embedding,
the condition encoder, VGAR, and the patch embedding, whose new input channels carry the conditions) trains in full.

A checkpoint holds the model with the adapters merged (`model/`, a plain `SWAMTransformer` that the Planner and every
stage load unchanged) and the trainable weights as they are (`lora_state.safetensors`), from which training resumes on
top of the same pretrained weights.
"""

from __future__ import annotations

import pathlib

import torch
from torch import nn

from swam_pipeline.errors import InputError, MissingResourceError

# The projections of every CogVideoX block: attention (query, key, value, output) and the feed-forward network.
LORA_TARGETS = ("to_q", "to_k", "to_v", "to_out.0", "ff.net.0.proj", "ff.net.2")
# Backbone modules trained in full beside the adapters: the patch embedding's new input channels carry the conditions.
FULLY_TRAINED_BACKBONE = ("patch_embed.",)
LORA_STATE_FILE = "lora_state.safetensors"
FROZEN_DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16}


def _peft():
    try:
        import peft
    except ImportError:
        raise MissingResourceError(
            "LoRA fine-tuning needs peft: pip install 'swam-pipeline[lora]' (or pip install peft)"
        ) from None
    return peft


def add_lora(model: nn.Module, rank: int, alpha: float | None = None, frozen_dtype: str = "float32") -> nn.Module:
    """Put rank-`rank` adapters (scale alpha / rank; alpha defaults to rank) on the backbone's block projections,
    freeze the rest of the backbone (cast to `frozen_dtype`), and leave SWAM's own modules trainable."""
    if rank < 1:
        raise InputError(f"--lora-rank {rank}", "expected a positive rank")
    if frozen_dtype not in FROZEN_DTYPES:
        raise InputError(f"frozen dtype {frozen_dtype!r}", f"expected one of {', '.join(FROZEN_DTYPES)}")
    peft = _peft()
    config = peft.LoraConfig(
        r=rank, lora_alpha=alpha or rank, target_modules=list(LORA_TARGETS), init_lora_weights=True
    )
    model.backbone.transformer_blocks = peft.inject_adapter_in_model(config, model.backbone.transformer_blocks)
    for name, parameter in model.backbone.named_parameters():
        trainable = "lora_" in name or name.startswith(FULLY_TRAINED_BACKBONE)
        parameter.requires_grad_(trainable)
        if not trainable:
            parameter.data = parameter.data.to(FROZEN_DTYPES[frozen_dtype])
    model.frozen_dtype = FROZEN_DTYPES[frozen_dtype]  # its forward then runs under bf16 autocast
    return model


def has_lora(model: nn.Module) -> bool:
    return any("lora_" in name for name, _ in model.named_parameters())


def lora_layers(model: nn.Module):
    """(name, peft LoRA layer) of every adapted projection."""
    from peft.tuners.lora import LoraLayer

    return [(name, module) for name, module in model.named_modules() if isinstance(module, LoraLayer)]


def trainable_state(model: nn.Module) -> dict[str, torch.Tensor]:
    """The weights training changes (adapters and fully trained modules), under the adapted model's names."""
    return {name: p.detach().contiguous() for name, p in model.named_parameters() if p.requires_grad}


def load_trainable_state(model: nn.Module, state: dict[str, torch.Tensor], source: pathlib.Path) -> None:
    expected = set(trainable_state(model))
    if set(state) != expected:
        raise InputError(
            source,
            f"LoRA state does not fit this model: {len(expected - set(state))} weights missing, "
            f"{len(set(state) - expected)} unexpected (another --lora-rank or model?)",
        )
    parameters = dict(model.named_parameters())
    with torch.no_grad():
        for name, tensor in state.items():
            parameters[name].copy_(tensor)


@torch.no_grad()
def merged_state_dict(model: nn.Module) -> dict[str, torch.Tensor]:
    """The state dict of the plain model (float32): every adapted weight replaced by base + B A * scale, computed out
    of place so that the training model is left as it is."""
    merged = {}
    for name, module in lora_layers(model):
        base = module.get_base_layer()
        delta = sum(module.get_delta_weight(adapter).float() for adapter in module.active_adapters)
        merged[f"{name}.weight"] = base.weight.float() + delta
        if base.bias is not None:
            merged[f"{name}.bias"] = base.bias.float()
    for name, tensor in model.state_dict().items():
        if "lora_" in name or ".base_layer." in name:
            continue
        merged[name] = tensor.float() if tensor.is_floating_point() else tensor
    return {name: tensor.contiguous() for name, tensor in merged.items()}


def save_merged(model: nn.Module, folder: pathlib.Path) -> None:
    """`folder` as `save_pretrained` writes it, holding the merged plain model."""
    from safetensors.torch import save_file

    folder.mkdir(parents=True, exist_ok=True)
    model.save_config(folder)
    save_file(merged_state_dict(model), folder / "diffusion_pytorch_model.safetensors")
