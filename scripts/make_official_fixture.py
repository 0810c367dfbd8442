"""Make the official-reference fixture: outputs of the upstream GNM, ViNT, NoMaD and CDiT code on deterministic
weights and inputs, and the state-dict layouts of those models.

Writes (by default into tests/fixtures/ of this project):

* official_reference.safetensors: float32 outputs, keys gnm.dist, gnm.action, vint.dist, vint.action,
  nomad.encoding, nomad.noise, nomad.dist, cdit_s.out, and NWM's sampling with CDiT-S/2 on 64-pixel frames:
  nwm.timesteps_250 (the respaced steps), nwm.frame (model_forward_wrapper), nwm.rollout (autoregressive_rollout),
  nwm.cem_waypoints and nwm.cem_yaw (generate_actions, with a mean-squared distance for LPIPS); its metadata
  names the upstream commits and the versions of torch, efficientnet-pytorch, timm, torchvision and einops that
  made it.
* official_recipes.json: the training settings train/config/{gnm,vint,nomad}.yaml state.
* official_layouts.json: {model: {state-dict key: shape}} for gnm, vint, nomad, cdit_s, cdit_b, cdit_l, cdit_xl
  (B/L/XL are built on the meta device and never run).

Every model is the upstream class itself, built from the checkouts named on the command line and imported from
there (sys.path insertion); no upstream code is copied into this project. Weights come from
swam_pipeline/baselines/official/deterministic.py (`fill_deterministic`: every state-dict entry from its name and
shape, eval mode) and images from its `deterministic_input(shape, seed)` in [0, 1), used as they are (no
normalisation). Everything runs under torch.no_grad() with batch 2. The parity tests rebuild the inputs from the
seeds below, so no input is stored.

Setup (outside the project; the upstream code's extra packages must not go into .venv, since timm and
torchvision would pull in another torch):

    mkdir -p /work/ref55/{visualnav,diffusion_policy,nwm}
    git -C <visualnav-transformer git dir> archive HEAD | tar -x -C /work/ref55/visualnav
    git -C <diffusion_policy git dir> archive HEAD | tar -x -C /work/ref55/diffusion_policy
        # (if a blob is missing from the git dir, e.g. four kitchen texture PNGs, `tar` stops early: add
        #  -- . ':(exclude)diffusion_policy/env/kitchen/relay_policy_learning/adept_models/kitchen/textures')
    git -C <nwm git dir> archive HEAD | tar -x -C /work/ref55/nwm
    .venv/bin/pip install --no-deps --target /work/ref55/site \\
        efficientnet-pytorch==0.7.1 einops==0.8.2 timm==1.0.31 torchvision==0.28.0 lpips==0.1.4 torcheval==0.0.7

The torchvision 0.28.0 wheel on PyPI is a CUDA build whose compiled `_C` cannot load next to torch 2.13.0+cpu,
and its torchvision/_meta_registrations.py then fails at import (`register_fake("torchvision::nms")` on an
operator that was never defined). Guard those two decorators (nms, qnms) in the --target copy so that the
pure-Python part imports; nothing this script uses needs the compiled operators:

    guard='if torchvision.extension._has_ops() else (lambda fn: fn))'
    sed -i -E "s/^@(torch\\.library\\.register_fake\\(\\"torchvision::q?nms\\"\\))$/@(\\1 $guard/" \\
        /work/ref55/site/torchvision/_meta_registrations.py

Run, from the project root:

    PYTHONPATH=/work/ref55/site:/work/main .venv/bin/python scripts/make_official_fixture.py \\
        --visualnav /work/ref55/visualnav --diffusion-policy /work/ref55/diffusion_policy --nwm /work/ref55/nwm \\
        --visualnav-git /work/.mirror/robodhruv+visualnav-transformer/repo \\
        --diffusion-policy-git /work/.mirror/real-stanford+diffusion_policy/repo \\
        --nwm-git /work/.mirror/facebookresearch+nwm/repo

The fill scales each weight by He's gain, sqrt(2 / fan-in), so that every model's outputs depend on its inputs
(replacing the images, reversing the context frames or changing the goal moves each output by 1e-2 or more, against
the 5e-6 gap between nn.TransformerEncoderLayer's fast and slow paths). The tensors are the same bit for bit from
run to run; the order of the metadata in the safetensors header is not.

(--*-git name the git directories whose HEAD was exported, to record the commits; they can be left out when the
checkouts are git work trees themselves.)
"""

from __future__ import annotations

import argparse
import importlib.metadata
import importlib.util
import json
import os
import subprocess
import tempfile
import sys
import types
import warnings
from pathlib import Path

import torch
import yaml

PROJECT = Path(__file__).resolve().parents[1]
DETERMINISTIC = PROJECT / "swam_pipeline" / "baselines" / "official" / "deterministic.py"

B = 2


def _load_deterministic():
    spec = importlib.util.spec_from_file_location("_official_deterministic", DETERMINISTIC)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _commit(checkout: Path, git_dir: Path | None) -> str:
    where = git_dir if git_dir is not None else checkout
    result = subprocess.run(["git", "-C", str(where), "rev-parse", "HEAD"], capture_output=True, text=True)
    if result.returncode != 0:
        raise SystemExit(f"cannot read the commit of {checkout}: pass its git directory ({result.stderr.strip()})")
    return result.stdout.strip()


def _version(distribution: str) -> str:
    return importlib.metadata.version(distribution)


def _param_count(model: torch.nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())


def _layout(model: torch.nn.Module) -> dict[str, list[int]]:
    return {key: list(tensor.shape) for key, tensor in model.state_dict().items()}


def _import_upstream(args):
    """Put the three checkouts on sys.path and import the upstream modules from them."""
    roots = {
        "visualnav": args.visualnav / "train",  # holds the vint_train package
        "diffusion_policy": args.diffusion_policy,  # holds the diffusion_policy package
        "nwm": args.nwm,  # holds models.py
    }
    for root in roots.values():
        if not root.is_dir():
            raise SystemExit(f"not a directory: {root}")
        sys.path.insert(0, str(root))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # torchvision warns that its compiled ops are absent; they are unused here
        from vint_train.models.gnm.gnm import GNM
        from vint_train.models.vint.vint import ViNT
        from vint_train.models.nomad.nomad import NoMaD, DenseNetwork
        from vint_train.models.nomad.nomad_vint import NoMaD_ViNT, replace_bn_with_gn
        from diffusion_policy.model.diffusion.conditional_unet1d import ConditionalUnet1D
        import models as nwm_models
        from diffusion import create_diffusion

        # planning_eval reads NWM's config/*.yaml relative to the working directory when imported, and imports
        # isolated_nwm_eval, which imports dreamsim for a metric this fixture does not compute.
        sys.modules.setdefault("dreamsim", types.SimpleNamespace(dreamsim=None))
        working_directory = os.getcwd()
        os.chdir(roots["nwm"])
        try:
            import isolated_nwm_infer
            import planning_eval
        finally:
            os.chdir(working_directory)
    for module, root in (
        (sys.modules[GNM.__module__], roots["visualnav"]),
        (sys.modules[ConditionalUnet1D.__module__], roots["diffusion_policy"]),
        (nwm_models, roots["nwm"]),
    ):
        if not Path(module.__file__).resolve().is_relative_to(root.resolve()):
            raise SystemExit(f"{module.__name__} was imported from {module.__file__}, not from {root}")
    return dict(
        GNM=GNM,
        ViNT=ViNT,
        NoMaD=NoMaD,
        DenseNetwork=DenseNetwork,
        NoMaD_ViNT=NoMaD_ViNT,
        replace_bn_with_gn=replace_bn_with_gn,
        ConditionalUnet1D=ConditionalUnet1D,
        CDiT_models=nwm_models.CDiT_models,
        create_diffusion=create_diffusion,
        model_forward_wrapper=isolated_nwm_infer.model_forward_wrapper,
        WM_Planning_Evaluator=planning_eval.WM_Planning_Evaluator,
    )


def _report(name: str, tensor: torch.Tensor) -> None:
    finite = bool(torch.isfinite(tensor).all())
    print(
        f"  {name:16s} {str(list(tensor.shape)):16s} mean|x| {tensor.abs().mean().item():.6g}  "
        f"min {tensor.min().item():.6g}  max {tensor.max().item():.6g}  finite {finite}"
    )
    if not finite:
        raise SystemExit(f"{name} has non-finite values")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--visualnav", type=Path, required=True, help="visualnav-transformer checkout")
    parser.add_argument("--diffusion-policy", type=Path, required=True, help="diffusion_policy checkout")
    parser.add_argument("--nwm", type=Path, required=True, help="nwm checkout")
    parser.add_argument("--visualnav-git", type=Path, help="git directory whose HEAD the visualnav checkout is")
    parser.add_argument("--diffusion-policy-git", type=Path, help="same for diffusion_policy")
    parser.add_argument("--nwm-git", type=Path, help="same for nwm")
    parser.add_argument("--out-dir", type=Path, default=PROJECT / "tests" / "fixtures")
    args = parser.parse_args()

    torch.set_num_threads(1)
    det = _load_deterministic()
    fill, inp = det.fill_deterministic, det.deterministic_input
    up = _import_upstream(args)

    outputs: dict[str, torch.Tensor] = {}
    layouts: dict[str, dict[str, list[int]]] = {}
    params: dict[str, int] = {}
    notes: list[str] = []

    def keep(key: str, tensor: torch.Tensor) -> None:
        outputs[key] = tensor.detach().to(torch.float32).contiguous()
        _report(key, outputs[key])

    with torch.no_grad():
        # 1. GNM
        gnm = up["GNM"](
            context_size=5, len_traj_pred=5, learn_angle=True, obs_encoding_size=1024, goal_encoding_size=1024
        )
        fill(gnm)
        layouts["gnm"], params["gnm"] = _layout(gnm), _param_count(gnm)
        obs, goal = inp((B, 18, 64, 85), 1), inp((B, 3, 64, 85), 2)
        print(f"gnm ({params['gnm']:,} parameters)")
        dist, action = gnm(obs, goal)
        keep("gnm.dist", dist)
        keep("gnm.action", action)

        # 2. ViNT
        vint = up["ViNT"](
            context_size=5,
            len_traj_pred=5,
            learn_angle=True,
            obs_encoder="efficientnet-b0",
            obs_encoding_size=512,
            late_fusion=False,
            mha_num_attention_heads=4,
            mha_num_attention_layers=4,
            mha_ff_dim_factor=4,
        )
        fill(vint)
        layouts["vint"], params["vint"] = _layout(vint), _param_count(vint)
        print(f"vint ({params['vint']:,} parameters)")
        dist, action = vint(obs, goal)
        keep("vint.dist", dist)
        keep("vint.action", action)
        with torch.enable_grad():  # parameters require grad, so nn.TransformerEncoderLayer takes its slow path
            slow_dist, slow_action = vint(obs, goal)
        notes.append(
            "vint: TransformerEncoderLayer fast path (no_grad) vs slow path (grad), max |diff| "
            f"dist {(slow_dist - dist).abs().max().item():.3g}, action {(slow_action - action).abs().max().item():.3g}"
        )

        # 3. NoMaD, as deployment/src/utils.py load_model builds it from train/config/nomad.yaml
        vision_encoder = up["replace_bn_with_gn"](
            up["NoMaD_ViNT"](
                obs_encoding_size=256,
                context_size=3,
                mha_num_attention_heads=4,
                mha_num_attention_layers=4,
                mha_ff_dim_factor=4,
            )
        )
        noise_pred_net = up["ConditionalUnet1D"](
            input_dim=2, global_cond_dim=256, down_dims=[64, 128, 256], cond_predict_scale=False
        )
        dist_pred_net = up["DenseNetwork"](embedding_dim=256)
        nomad = up["NoMaD"](vision_encoder=vision_encoder, noise_pred_net=noise_pred_net, dist_pred_net=dist_pred_net)
        fill(nomad)
        layouts["nomad"], params["nomad"] = _layout(nomad), _param_count(nomad)
        print(
            f"nomad ({params['nomad']:,} parameters: vision_encoder {_param_count(vision_encoder):,}, "
            f"noise_pred_net {_param_count(noise_pred_net):,}, dist_pred_net {_param_count(dist_pred_net):,})"
        )
        obs, goal = inp((B, 12, 96, 96), 3), inp((B, 3, 96, 96), 4)
        mask = torch.tensor([0, 1])
        encoding = nomad("vision_encoder", obs_img=obs, goal_img=goal, input_goal_mask=mask)
        keep("nomad.encoding", encoding)
        sample, timestep = inp((B, 8, 2), 5) * 2 - 1, torch.tensor([3, 7])
        keep("nomad.noise", nomad("noise_pred_net", sample=sample, timestep=timestep, global_cond=encoding))
        keep("nomad.dist", nomad("dist_pred_net", obsgoal_cond=encoding))
        with torch.enable_grad():
            slow_encoding = nomad("vision_encoder", obs_img=obs, goal_img=goal, input_goal_mask=mask)
        notes.append(
            "nomad: TransformerEncoderLayer fast path (no_grad) vs slow path (grad), max |diff| encoding "
            f"{(slow_encoding - encoding).abs().max().item():.3g}"
        )

        # 4. CDiT-S/2 (learn_sigma default True), run; B/L/XL only laid out
        cdit = up["CDiT_models"]["CDiT-S/2"](context_size=4, input_size=28, in_channels=4)
        fill(cdit)
        layouts["cdit_s"], params["cdit_s"] = _layout(cdit), _param_count(cdit)
        fused = [block.attn.fused_attn for block in cdit.blocks]
        print(f"cdit_s ({params['cdit_s']:,} parameters; timm Attention.fused_attn = {fused[0]})")
        x = inp((B, 4, 28, 28), 6) * 2 - 1
        t = torch.tensor([10, 500])
        y = inp((B, 3), 7) * 2 - 1
        x_cond = inp((B, 4, 4, 28, 28), 8) * 2 - 1
        rel_t = torch.tensor([0.25, -0.5])
        out = cdit(x, t, y, x_cond, rel_t)
        keep("cdit_s.out", out)
        for block in cdit.blocks:
            block.attn.fused_attn = not fused[0]
        other = cdit(x, t, y, x_cond, rel_t)
        for block, flag in zip(cdit.blocks, fused):
            block.attn.fused_attn = flag
        notes.append(
            f"cdit_s: timm Attention fused_attn={fused[0]} (stored) vs {not fused[0]}, max |diff| "
            f"{(other - out).abs().max().item():.3g}"
        )

        # 5. NWM's sampler, rollout and CEM with CDiT-S/2 on 64-pixel frames and a small AutoencoderKL of
        # sd-vae-ft-ema's layout (deterministic.small_sd_vae; diffusers' own class on both sides)
        keep("nwm.timesteps_250", torch.tensor(up["create_diffusion"]("250").timestep_map, dtype=torch.float32))
        world_cdit = det.quiet_output(fill(up["CDiT_models"]["CDiT-S/2"](context_size=4, input_size=8, in_channels=4)))
        vae = det.small_sd_vae()
        models = (world_cdit, up["create_diffusion"]("4"), vae)
        context = inp((B, 4, 3, 64, 64), 9) * 2 - 1
        torch.manual_seed(11)
        frame = up["model_forward_wrapper"](
            models, context, inp((B, 1, 3), 10) * 2 - 1, 1, 8, device="cpu", num_cond=4
        )
        keep("nwm.frame", frame)
        evaluator = up["WM_Planning_Evaluator"].__new__(up["WM_Planning_Evaluator"])
        evaluator.model, evaluator.diffusion, evaluator.vae = models
        evaluator.latent_size, evaluator.num_cond, evaluator.device, evaluator.action_dim = 8, 4, "cpu", 3
        evaluator.num_samples, evaluator.topk, evaluator.opt_steps, evaluator.num_repeat_eval = 6, 3, 2, 2
        evaluator.args = argparse.Namespace(
            rollout_stride=1, num_samples=6, plot=False, save_preds=False, datasets="recon"
        )
        evaluator.loss_fn = lambda first, second: ((first - second) ** 2).mean(dim=(1, 2, 3))
        torch.manual_seed(12)
        keep("nwm.rollout", evaluator.autoregressive_rollout(context, inp((B, 8, 3), 12) * 2 - 1, 1))
        torch.manual_seed(13)
        with tempfile.TemporaryDirectory() as plots:  # it makes a plots/ folder, left empty without --plot
            cem_waypoints, cem_yaw = evaluator.generate_actions(
                plots, "recon", torch.tensor([[0]]), context[:1], inp((1, 1, 3, 64, 64), 14) * 2 - 1, None, 8
            )
        keep("nwm.cem_waypoints", cem_waypoints)
        keep("nwm.cem_yaw", cem_yaw)

    for name, config in (("cdit_b", "CDiT-B/2"), ("cdit_l", "CDiT-L/2"), ("cdit_xl", "CDiT-XL/2")):
        with torch.device("meta"):
            model = up["CDiT_models"][config](context_size=4, input_size=28, in_channels=4)
        layouts[name], params[name] = _layout(model), _param_count(model)
        print(f"{name} ({params[name]:,} parameters, layout only)")

    for key, tensor in outputs.items():
        if tensor.abs().mean().item() < 1e-6:
            notes.append(f"WARNING: {key} is (nearly) all zero")
        if tensor.abs().max().item() > 1e4:
            notes.append(f"WARNING: {key} has values above 1e4")

    from safetensors.torch import save_file
    import torchvision
    import torchvision.extension
    from timm.layers import use_fused_attn

    metadata = {
        "made_by": "scripts/make_official_fixture.py",
        "visualnav_transformer_commit": _commit(args.visualnav, args.visualnav_git),
        "diffusion_policy_commit": _commit(args.diffusion_policy, args.diffusion_policy_git),
        "nwm_commit": _commit(args.nwm, args.nwm_git),
        "torch": torch.__version__,
        "efficientnet_pytorch": _version("efficientnet-pytorch"),
        "timm": _version("timm"),
        "torchvision": torchvision.__version__,
        "torchvision_compiled_ops_loaded": str(bool(torchvision.extension._has_ops())).lower(),
        "einops": _version("einops"),
        "timm_fused_attn": str(bool(use_fused_attn())).lower(),
        "parameter_counts": json.dumps(params),
    }
    args.out_dir.mkdir(parents=True, exist_ok=True)
    # the recipes as the config files state them, for tests/test_official_planners.py to hold RELEASED_RECIPES to
    recipes = {}
    for name in ("gnm", "vint", "nomad"):
        config = yaml.safe_load((args.visualnav / "train" / "config" / f"{name}.yaml").read_text())
        recipes[name] = {
            "batch_size": config["batch_size"],
            "epochs": config["epochs"],
            "learning_rate": float(config["lr"]),
            "optimizer": config["optimizer"],
            "scheduler": config.get("scheduler"),
            "warmup_epochs": config.get("warmup_epochs", 0) if config.get("warmup") else 0,
            "alpha": float(config["alpha"]),
            "action_range": [config["action"]["min_dist_cat"], config["action"]["max_dist_cat"]],
            "goal_mask_prob": float(config.get("goal_mask_prob", 0.0)),
        }
    (args.out_dir / "official_recipes.json").write_text(json.dumps(recipes, indent=2) + "\n")
    tensors_path = args.out_dir / "official_reference.safetensors"
    layouts_path = args.out_dir / "official_layouts.json"
    save_file(outputs, str(tensors_path), metadata=metadata)
    lines = ["{"]
    for m, (model, layout) in enumerate(layouts.items()):
        lines.append(f"  {json.dumps(model)}: {{")
        for k, (key, shape) in enumerate(layout.items()):
            comma = "," if k < len(layout) - 1 else ""
            lines.append(f"    {json.dumps(key)}: {json.dumps(shape)}{comma}")
        lines.append("  }" + ("," if m < len(layouts) - 1 else ""))
    lines.append("}")
    layouts_path.write_text("\n".join(lines) + "\n")
    assert json.loads(layouts_path.read_text()) == layouts

    print("metadata:")
    for key, value in metadata.items():
        print(f"  {key}: {value}")
    for note in notes:
        print(note)
    print(
        f"wrote {tensors_path} ({tensors_path.stat().st_size:,} bytes) and {layouts_path} "
        f"({layouts_path.stat().st_size:,} bytes)"
    )


if __name__ == "__main__":
    main()
