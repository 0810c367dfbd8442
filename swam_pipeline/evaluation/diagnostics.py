"""How much a joint model's actions follow its conditions, and when in sampling they are decided.

- Condition sensitivity: the planned path's change when the goal is replaced by another query's, or
  start and goal are swapped, as a fraction of the true path's change (the two queries' true paths;
  the path from the goal back to the start). 1 means the plan moves as much as the world says it
  should; a model whose actions ignore the conditions scores near 0.
- The ATE of the model's estimate of the clean actions at the first sampling step (t = T: the
  posterior mean given start and goal only), at the middle step and at the last, before VGAR.
- Whether VGAR's actions read the frames the model predicts: VGAR's plan when the final-layer pass
  it reads sees the predicted frames (what it plans with), the blend of start and goal latents in
  their place (frames that hold nothing beyond the conditions) or the true frames (an oracle: what
  better world modelling could give the actions).
"""

from __future__ import annotations

import numpy as np
import torch

from swam_pipeline.datasets.actions import normalized_to_waypoints
from swam_pipeline.metrics import ate
from swam_pipeline.model.data import LatentSegments
from swam_pipeline.model.transformer import blend_latents
from swam_pipeline.planner import Planner, actions_to_plan_arrays
from swam_pipeline.sampling import denoise, query_seed


# The frames VGAR's final-layer pass is given (vgar_frames_ate).
VGAR_FRAMES = ("predicted", "blend", "true")


def _denoise(planner: Planner, start: dict, goal: dict, seed: int, trace: list | None = None):
    use_depth = planner.model.config.use_depth
    return denoise(
        planner.model,
        planner.make_sampler(),
        start["start_rgb"],
        goal["goal_rgb"],
        start["start_depth"] if use_depth else None,
        goal["goal_depth"] if use_depth else None,
        planner.latent_frames,
        planner.model.config.horizon,
        torch.Generator().manual_seed(int(seed)),
        noise_scale=planner.noise_scale,
        trace=trace,
        precision=planner.precision,
    )


def _planned(planner: Planner, out) -> np.ndarray:
    """Waypoints of a denoised sample's plan (after VGAR where the planner takes its actions)."""
    return actions_to_plan_arrays(planner.refine(out.actions, out.action_tokens, out.visual_tokens), 1.0)[1]


def _plan(planner: Planner, start: dict, goal: dict, seed: int) -> np.ndarray:
    """Waypoints planned from the start latents of `start` and the goal latents of `goal` (segment batches)."""
    return _planned(planner, _denoise(planner, start, goal, seed))


def _vgar_on_frames(planner: Planner, batch: dict, out) -> dict[str, np.ndarray]:
    """{frames: VGAR's waypoints} for one query's sample `out`: its actions, with the final-layer pass (t = 0) given
    the predicted, blended or true frames (RGB and depth latents of the slots after the start)."""
    model = planner.model
    use_depth = model.config.use_depth
    frames = out.rgb.shape[1]
    given = {
        "predicted": (out.rgb, out.depth),
        "blend": (
            blend_latents(batch["start_rgb"], batch["goal_rgb"], frames),
            blend_latents(batch["start_depth"], batch["goal_depth"], frames) if use_depth else None,
        ),
        "true": (batch["target_rgb"][:, :frames], batch["target_depth"][:, :frames] if use_depth else None),
    }
    rotary = model.rotary_embedding(frames, *out.rgb.shape[-2:], out.rgb.device)
    t = torch.zeros(out.rgb.shape[0], dtype=torch.long, device=out.rgb.device)
    waypoints = {}
    # What the model is given in the frames' slots: the latents, or their residual from its frame prior.
    state = lambda latents, kind: (  # noqa: E731
        latents
        if (prior := model.frame_prior(batch[f"start_{kind}"], batch[f"goal_{kind}"], frames)) is None
        else latents - prior
    )
    for name in VGAR_FRAMES:
        rgb, depth = given[name]
        final = model(
            state(rgb, "rgb"),
            model.conditions(batch["start_rgb"], batch["goal_rgb"], frames),
            model.standardize_actions(out.actions),
            t,
            state(depth, "depth") if use_depth else None,
            model.conditions(batch["start_depth"], batch["goal_depth"], frames) if use_depth else None,
            image_rotary_emb=rotary,
        )
        waypoints[name] = actions_to_plan_arrays(
            planner.refine(out.actions, final.action_tokens, final.visual_tokens, "vgar"), 1.0
        )[1]
    return waypoints


def goal_replaced_sensitivity(planned, replaced, truth: np.ndarray) -> float:
    """The plans' mean change when each query's goal is replaced by the next query's (`replaced`), as a fraction of
    the mean change of the true paths (query i's against query i + 1's, the last against the first)."""
    other = np.roll(np.arange(len(truth)), -1)
    moved = np.mean([ate(replaced[i], planned[i]) for i in range(len(truth))])
    return float(moved / np.mean([ate(truth[other[i]], truth[i]) for i in range(len(truth))]))


def _swapped(batch: dict) -> dict:
    return {
        "start_rgb": batch["goal_rgb"],
        "goal_rgb": batch["start_rgb"],
        "start_depth": batch["goal_depth"],
        "goal_depth": batch["start_depth"],
    }


def condition_diagnostics(
    planner: Planner,
    segments: LatentSegments,
    rows: list[int],
    truth: np.ndarray,
    reverse_truth: np.ndarray | None = None,
    seed: int = 0,
) -> dict:
    """Sensitivity, x0 ATEs and (a model with VGAR) VGAR's ATE given each of VGAR_FRAMES over the segments at `rows`
    (at least 2); truth [R, 8, 2] their true waypoints,
    reverse_truth the true waypoints from each goal back to its start in the goal's frame (None: no swap
    sensitivity)."""
    if len(rows) < 2:
        raise ValueError("condition diagnostics need at least two queries")
    batches = [segments.batch(torch.tensor([row]), planner.device) for row in rows]
    planned, replaced, swapped, x0 = [], [], [], {"t=T": [], "mid": [], "end": []}
    on_frames = []
    with torch.no_grad():
        for i, (row, batch) in enumerate(zip(rows, batches)):
            seed_i = query_seed(seed, segments.ids[row])
            trace: list = []
            out = _denoise(planner, batch, batch, seed_i, trace)
            planned.append(_planned(planner, out))
            if planner.model.vgar is not None:
                on_frames.append(_vgar_on_frames(planner, batch, out))
            for key, position in (("t=T", 0), ("mid", len(trace) // 2), ("end", -1)):
                x0[key].append(ate(normalized_to_waypoints(trace[position][1][0]), truth[i]))
            replaced.append(_plan(planner, batch, batches[(i + 1) % len(rows)], seed_i))
            if reverse_truth is not None:
                swapped.append(_plan(planner, _swapped(batch), _swapped(batch), seed_i))
    result = {
        "queries": len(rows),
        "goal_replaced": goal_replaced_sensitivity(planned, replaced, truth),
        "x0_ate": {key: float(np.mean(values)) for key, values in x0.items()},
    }
    if on_frames:
        result["vgar_frames_ate"] = {
            name: float(np.mean([ate(waypoints[name], truth[i]) for i, waypoints in enumerate(on_frames)]))
            for name in VGAR_FRAMES
        }
    if reverse_truth is not None:
        result["start_goal_swapped"] = float(
            np.mean([ate(swapped[i], planned[i]) for i in range(len(rows))])
            / np.mean([ate(reverse_truth[i], truth[i]) for i in range(len(rows))])
        )
    return result
