"""Image metrics of predicted frames against the true ones: PSNR, SSIM and (with its weights) LPIPS, RGB and depth."""

from __future__ import annotations

from typing import Callable

import numpy as np
import torch
from tqdm import tqdm

from swam_pipeline import channels
from swam_pipeline.depth import to_model_depth
from swam_pipeline.depth.base import METRIC_DEPTH
from swam_pipeline.frames import frames_at
from swam_pipeline.imaging import fit_to_size
from swam_pipeline.mcap_io import ChannelReader, from_timestamp
from swam_pipeline.metrics import psnr, ssim
from swam_pipeline.model.data import LatentSegments
from swam_pipeline.planner import Planner
from swam_pipeline.tensors import from_tensor

# Frames 1-7 of the 8 predicted are scored; the 8th is the goal, which SWAM is given.
SCORED_FRAMES = 7


class FrameScorer:
    """PSNR/SSIM (and LPIPS with its weights) of predicted frames 1-7 against the true ones, RGB and depth, the goal
    slot apart; and the trivial predictors' floor on the same queries. The true depth is the dataset's own where it
    ships one (normalised as the model sees depth), else the run's depth labels."""

    def __init__(
        self,
        decoded: ChannelReader,
        latents: Callable[[], LatentSegments],
        depth_labels: ChannelReader | None = None,
        lpips=None,
    ):
        """`latents`: the split's latent cache, loaded when the first sample is scored (its start frames condition
        the decoding); `depth_labels`: the run's depth labels, the truth where the dataset ships no depth."""
        self.decoded, self.lpips, self._load_latents = decoded, lpips, latents
        self.shipped_depth = bool(decoded.episodes()) and all(e.has_depth for e in decoded.episodes())
        self.depth_labels = depth_labels
        # (query id, what, size) -> frames, shared by the seeds of a query and by the methods
        self.true_frames: dict = {}
        self.floor_scores: dict[str, dict[str, list[float]]] = {}
        self._latents = None

    def _truth(self, sample, what: str, size) -> np.ndarray:
        key = (sample.segment.id, what, size)
        if key not in self.true_frames:
            stamps = [from_timestamp(sample.timestamp)] + [from_timestamp(s) for s in sample.frame_stamps]
            if what == "rgb":
                frames = frames_at(self.decoded, channels.CAMERA_IMAGE, stamps)
            elif self.shipped_depth:
                frames = to_model_depth(frames_at(self.decoded, channels.CAMERA_DEPTH, stamps), METRIC_DEPTH)
            elif self.depth_labels is not None:
                frames = frames_at(self.depth_labels, channels.DEPTH_IMAGE, stamps)
            else:
                return None
            self.true_frames[key] = fit_to_size(frames, size)
        return self.true_frames[key]

    def _image_metrics(self, predicted: np.ndarray, true: np.ndarray, data_range: float, prefix: str) -> dict:
        scored = slice(0, SCORED_FRAMES)
        metrics = {
            f"{prefix}psnr": float(np.mean([psnr(p, t, data_range) for p, t in zip(predicted[scored], true[scored])])),
            f"{prefix}ssim": float(np.mean([ssim(p, t, data_range) for p, t in zip(predicted[scored], true[scored])])),
        }
        if self.lpips is not None:
            distance = self.lpips.rgb_distance if predicted.ndim == 4 else self.lpips.depth_distance
            metrics[f"{prefix}lpips"] = float(np.mean(distance(predicted[scored], true[scored])))
        if not prefix:
            metrics["goal_psnr"] = psnr(predicted[SCORED_FRAMES], true[SCORED_FRAMES], data_range)
        return metrics

    def score(self, samples, planner: Planner, method: str) -> tuple[dict, dict | None]:
        """(query id, seed) -> metrics of each sample's decoded frames; and a strip of the first for the report."""
        if self._latents is None:
            self._latents = self._load_latents()
            self._row_of = {segment_id: row for row, segment_id in enumerate(self._latents.ids)}
        results, strip = {}, None
        tensor = lambda t: torch.from_numpy(from_tensor(t).copy())[None]  # noqa: E731
        for sample in tqdm(samples, desc=f"score: {method} frames", unit="sample"):
            start = self._latents.batch(torch.tensor([self._row_of[sample.segment.id]]))
            pred_rgb, pred_depth = planner.decode_frames(
                tensor(sample.rgb),
                tensor(sample.depth) if sample.depth.data else None,
                start["start_rgb"],
                start["start_depth"],
            )
            with_start = self._truth(sample, "rgb", planner.image_size)
            self._floors(sample.segment.id, with_start)
            true_rgb = with_start[1:]
            metrics = self._image_metrics(pred_rgb, true_rgb, 255.0, "")
            true_depth = None
            if pred_depth is not None:
                depth_with_start = self._truth(sample, "depth", planner.image_size)
                if depth_with_start is not None:
                    true_depth = depth_with_start[1:]
                    metrics |= self._image_metrics(pred_depth, true_depth, 2.0, "depth_")
            results[(sample.segment.id, int(sample.seed))] = metrics
            if strip is None:
                strip = {
                    "id": sample.segment.id,
                    "true_rgb": true_rgb,
                    "pred_rgb": pred_rgb,
                    "true_depth": true_depth,
                    "pred_depth": pred_depth,
                }
        return results, strip

    def to_memo(self, results: dict) -> dict:
        """score()'s metrics, with the trivial predictors' floors on the same queries, as JSON."""
        queries = {query_id for query_id, _ in results}
        return {
            "metrics": [[query_id, seed, metrics] for (query_id, seed), metrics in results.items()],
            "floors": {
                name: {query_id: by_query[query_id] for query_id in queries if query_id in by_query}
                for name, by_query in self.floor_scores.items()
            },
        }

    def from_memo(self, memo: dict) -> dict:
        """to_memo()'s metrics back; its floors join those of the queries scored so far."""
        for name, by_query in memo["floors"].items():
            for query_id, value in by_query.items():
                self.floor_scores.setdefault(name, {}).setdefault(query_id, tuple(value))
        return {(query_id, int(seed)): metrics for query_id, seed, metrics in memo["metrics"]}

    def _floors(self, query_id: str, frames: np.ndarray) -> None:
        """Copying the start frame, and a linear blend of start and goal, scored on frames 1-7 (once a query)."""
        if query_id in self.floor_scores.get("copy_start", {}):
            return
        start, goal, true = frames[0].astype(np.float64), frames[-1].astype(np.float64), frames[1 : 1 + SCORED_FRAMES]
        steps = len(frames) - 1
        candidates = {
            "copy_start": [start] * SCORED_FRAMES,
            "start_goal_blend": [
                np.round((1 - k / steps) * start + (k / steps) * goal) for k in range(1, 1 + SCORED_FRAMES)
            ],
        }
        for name, predicted in candidates.items():
            self.floor_scores.setdefault(name, {})[query_id] = (
                float(np.mean([psnr(p, t, 255.0) for p, t in zip(predicted, true)])),
                float(np.mean([ssim(p, t, 255.0) for p, t in zip(predicted, true)])),
            )

    def floors(self) -> dict:
        return {
            name: {
                "psnr": float(np.mean([v[0] for v in by_query.values()])),
                "ssim": float(np.mean([v[1] for v in by_query.values()])),
                "queries": len(by_query),
            }
            for name, by_query in self.floor_scores.items()
        }
