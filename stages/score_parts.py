"""What `swam score` reads from a run folder and writes back: the plan files of every training run and ablation
variant, the frame metrics and diagnostics of each folder's model (kept in the folder's score memo), the per-query
channel and the report files."""

from __future__ import annotations

import argparse
import functools
import json
import pathlib
from dataclasses import dataclass, field

from stages.progress import report
from stages.run_folder import (
    ABLATION,
    BASELINES,
    CHECKPOINT,
    DECODED,
    DENOISED,
    DEPTH,
    LATENTS,
    NWM_METADATA,
    PLAN,
    REPORT,
    SCORE_MEMO,
    SCORES_JSON,
    SEEDS,
    VAL,
    WORLD_MODEL,
    ZERO_SHOT,
    fingerprint,
    read_run_file,
)
from swam_pipeline import channels
from swam_pipeline.atomic import atomic_folder, atomic_write_text
from swam_pipeline.evaluation.diagnostics import condition_diagnostics as diagnose
from swam_pipeline.evaluation.figures import plot_figures
from swam_pipeline.evaluation.frame_metrics import SCORED_FRAMES, FrameScorer
from swam_pipeline.evaluation.memo import memoized
from swam_pipeline.evaluation.queries import QueryTruth
from swam_pipeline.evaluation.report import report_markdown
from swam_pipeline.mcap_io import ChannelReader, ChannelWriter, to_timestamp
from swam_pipeline.model.data import load_segments
from swam_pipeline.planner import Planner
from swam_pipeline.proto.swam.metrics_pb2 import Metric, QueryMetrics

NAME = "score"
# Written by bench/bench_budget.py: val and test ATE against training minutes, the report's main figure.
BUDGET_JSON = "budget.json"
# Test queries the condition diagnostics run on (three plans each).
DIAGNOSTIC_QUERIES = 50


@dataclass
class ScoredRun:
    """A run folder's scored parts: the run itself is training run "0"; `make seeds` adds <run>/seeds/<k>, `make
    ablation` <run>/ablation/<name> (each with its own seeds/)."""

    run_dir: pathlib.Path
    checkpoint: pathlib.Path
    training_runs: list = field(init=False)
    ablations: list = field(init=False)
    plan_files: list = field(init=False)  # (training run, 05_plan.mcap or 05_baselines.mcap)
    frame_runs: list = field(init=False)  # folders whose denoised samples are decoded and scored
    nwm: dict = field(init=False)

    def __post_init__(self):
        run_dir = self.run_dir
        self.training_runs = [("0", run_dir)] + [
            (f.name, f) for f in sorted((run_dir / SEEDS).glob("*")) if f.is_dir()
        ]
        self.ablations = [
            f for f in sorted((run_dir / ABLATION).glob("*")) if (f / PLAN).is_file() or (f / BASELINES).is_file()
        ]
        ablation_runs = [(s.name, s) for f in self.ablations for s in sorted((f / SEEDS).glob("*")) if s.is_dir()]
        self.plan_files = [
            (label, folder / name)
            for label, folder in [*self.training_runs, *(("0", f) for f in self.ablations), *ablation_runs]
            for name in (PLAN, BASELINES)
            if (folder / name).is_file()
        ]
        self.frame_runs = [f for f in (run_dir, *self.ablations) if (f / DENOISED).is_file() and (f / PLAN).is_file()]
        self.nwm = (
            read_run_file(run_dir / BASELINES).metadata(NWM_METADATA) if (run_dir / BASELINES).is_file() else None
        ) or {}

    @property
    def zero_shot(self) -> pathlib.Path:
        return self.run_dir / ZERO_SHOT / SCORES_JSON

    @property
    def zero_shot_runs(self) -> dict[str, pathlib.Path]:
        """`make seeds`' models scored on the unseen style too: the zero-shot row's spread over training runs."""
        runs = self.training_runs[1:]
        return {label: f / ZERO_SHOT / SCORES_JSON for label, f in runs if (f / ZERO_SHOT / SCORES_JSON).is_file()}

    @property
    def zero_shot_variants(self) -> dict[str, pathlib.Path]:
        """`make ablation`'s variants scored there as well: what moves the zero-shot ATE."""
        return {f.name: f / ZERO_SHOT / SCORES_JSON for f in self.ablations if (f / ZERO_SHOT / SCORES_JSON).is_file()}

    @property
    def val_scores(self) -> dict[str, pathlib.Path]:
        """The same models on the run's val queries (make val)."""
        return {label: f / VAL / SCORES_JSON for label, f in self.training_runs if (f / VAL / SCORES_JSON).is_file()}

    def model_of(self, folder: pathlib.Path) -> pathlib.Path:
        return self.checkpoint if folder == self.run_dir else folder / CHECKPOINT

    @functools.cached_property
    def methods_of(self) -> dict[pathlib.Path, str]:
        """Each folder with its own 05_plan.mcap, and the method it plans under (its first plan's; read once)."""
        return {
            folder: next(read_run_file(folder / PLAN).messages([channels.PLAN.topic])).message.method or "swam"
            for folder in (self.run_dir, *self.ablations)
            if (folder / PLAN).is_file()
        }


def _log(text: str) -> None:
    report(NAME, text)


def frame_metrics(scored: ScoredRun, decoded: ChannelReader, lpips, args: argparse.Namespace):
    """((method, query id, seed) -> frame metrics, the report's strip from the run's own frames, the trivial
    predictors' floors): each folder's denoised samples decoded by its own model (an ablation variant's kept in its
    score memo; a variant planning from the run's own samples shares them), and the world model's rollouts."""
    run_dir = scored.run_dir
    depth_labels = read_run_file(run_dir / DEPTH) if (run_dir / DEPTH).is_file() else None
    frames = FrameScorer(
        decoded, lambda: load_segments(read_run_file(run_dir / LATENTS), args.split), depth_labels, lpips
    )
    methods_of = scored.methods_of
    image_metrics, strip, by_samples = {}, None, {}
    for folder in scored.frame_runs:
        method, samples_path = methods_of[folder], (folder / DENOISED).resolve()
        if samples_path not in by_samples:
            model = scored.model_of(folder)
            score_samples = lambda: frames.score(  # noqa: E731
                [r.message for r in read_run_file(samples_path).messages([channels.DENOISED.topic])],
                Planner.from_pretrained(model, device=args.device),
                method,
            )
            if folder == run_dir:  # scored every time: the report's strip comes from the run's own frames
                by_samples[samples_path] = score_samples()
            else:
                digest = fingerprint(
                    f"{NAME} frames",
                    {
                        "lpips": str(args.lpips_weights.resolve()) if args.lpips_weights else None,
                        "scored_frames": SCORED_FRAMES,
                        "split": args.split,
                    },
                    [samples_path, model, run_dir / DECODED, run_dir / DEPTH, run_dir / LATENTS],
                )
                memo = memoized(
                    folder / SCORE_MEMO, "frames", digest, lambda: frames.to_memo(score_samples()[0]), args.force, _log
                )
                by_samples[samples_path] = frames.from_memo(memo), None
        metrics, folder_strip = by_samples[samples_path]
        image_metrics.update({(method, *key): value for key, value in metrics.items()})
        strip = folder_strip if folder == run_dir else strip
    rollouts = (
        [r.message for r in read_run_file(run_dir / BASELINES).messages([channels.WORLD_MODEL_ROLLOUT.topic])]
        if (run_dir / BASELINES).is_file()
        else []
    )
    world_model = pathlib.Path(scored.nwm.get("world_model") or run_dir / WORLD_MODEL)
    for method in dict.fromkeys(sample.method for sample in rollouts):
        metrics, _ = frames.score(
            [s for s in rollouts if s.method == method],
            Planner.from_pretrained(world_model, world_model=True, device=args.device),
            method,
        )
        image_metrics.update({(method, *key): value for key, value in metrics.items()})
    return image_metrics, strip, frames.floors()


def condition_diagnostics(scored: ScoredRun, truth: dict[str, QueryTruth], args: argparse.Namespace) -> dict:
    """Per joint model (the run's and each ablation variant's, each checkpoint once): its actions' sensitivity to
    the conditions and the ATE of its clean-action estimate along sampling, on the first DIAGNOSTIC_QUERIES queries
    (one sampling seed), from each model's own latent cache (an oracle variant's holds the true depth); kept in the
    folder's score memo for the same model, cache and queries."""
    import numpy as np

    results, caches, diagnosed = {}, {}, set()
    for folder, method in scored.methods_of.items():
        model = scored.model_of(folder).resolve()
        if model in diagnosed:
            continue
        diagnosed.add(model)
        cache = (folder / LATENTS).resolve()
        if cache not in caches:
            caches[cache] = load_segments(read_run_file(cache), args.split)
        latents = caches[cache]
        rows = [row for row, segment_id in enumerate(latents.ids) if segment_id in truth][:DIAGNOSTIC_QUERIES]
        if len(rows) < 2:
            continue
        ids = [latents.ids[row] for row in rows]
        digest = fingerprint(
            f"{NAME} diagnostics", {"split": args.split, "queries": ids}, [model, cache, scored.run_dir / DECODED]
        )
        results[method] = memoized(
            folder / SCORE_MEMO,
            "diagnostics",
            digest,
            lambda: diagnose(
                Planner.from_pretrained(model, device=args.device),
                latents,
                rows,
                np.stack([truth[i].waypoints for i in ids]),
                np.stack([truth[i].reverse for i in ids]),
            ),
            args.force,
            _log,
        )
    return results


def write_query_metrics(writer: ChannelWriter, scores, truth: dict[str, QueryTruth], frame_methods: set) -> None:
    """/scores/query: each score's metrics at its query's start frame time (another training run's as
    <method>@run<k>); LPIPS marked unavailable where frames were scored without its weights."""
    for s in scores:
        values = {"ate": s.ate, "rpe": s.rpe, "final_distance": s.final_distance, "time_s": s.time_s, **s.image}
        metrics = [Metric(name=k, value=float(v), available=True) for k, v in values.items()]
        metrics += [
            Metric(name=k, available=False)
            for k in ("lpips", "depth_lpips")
            if s.method in frame_methods and s.run == "0" and k not in values
        ]
        time_ns = truth[s.id].time_ns
        writer.write(
            channels.QUERY_METRICS,
            QueryMetrics(
                timestamp=to_timestamp(time_ns),
                query_id=s.id,
                method=s.method if s.run == "0" else f"{s.method}@run{s.run}",
                seed=s.seed,
                metrics=metrics,
            ),
            time_ns,
        )


def write_report(folder: pathlib.Path, document: dict, strip: dict | None) -> None:
    """scores.json, report.md and the report's figures in folder/report/."""
    with atomic_folder(folder / "report", "report figures") as figures_folder:
        figures = {
            caption: f"report/{name}" for caption, name in plot_figures(document, strip, figures_folder).items()
        }
    atomic_write_text(folder / SCORES_JSON, json.dumps(document, indent=1))
    atomic_write_text(folder / REPORT, report_markdown(document, figures))
