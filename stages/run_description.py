"""What a run folder holds, described for the report: its data, the training of each method, the choices made on val,
its depth backend and its closed-loop runs (scores.json's `run` and `closed_loop`)."""

from __future__ import annotations

import json
import pathlib


from stages.run_folder import (
    BASELINE_MODELS,
    CHECKPOINT,
    DEPTH,
    DEPTH_MODEL,
    DENOISED,
    SEEDS,
    STAGE_METADATA,
    VAE,
    WORLD_MODEL,
    read_run_file,
    LIVE_BENCH,
    stage_log,
)
from swam_pipeline import channels
from swam_pipeline.datasets.splits import selects
from swam_pipeline.evaluation.scores import machine_description, val_choices
from swam_pipeline.frames import read_true_depth_frames
from swam_pipeline.mcap_io import ChannelReader
from swam_pipeline.planner import read_planner_info


def _read_json(path: pathlib.Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return None


def world_styles(decoded: ChannelReader) -> list[str]:
    """The embedded-world styles the run was decoded from (each folder's world.json, as decode's provenance names
    the folders); empty for other datasets."""
    from swam_pipeline.world.layout import read_manifest

    config = json.loads((decoded.metadata(STAGE_METADATA) or {}).get("config", "{}"))
    folders = [source["data_dir"] for source in config.get("sources", [])] or [config.get("data_dir")]
    styles = []
    for folder in folders:
        if folder and (pathlib.Path(folder) / "world.json").is_file():
            styles.append(read_manifest(folder).world.style)
    return styles


def dataset_mix(episodes: list) -> list[dict] | None:
    """A run decoded from several datasets (or worlds of several spacings): each one's spacing and trajectories per
    split; None for one dataset."""
    groups: dict[tuple, dict] = {}
    for e in episodes:
        group = groups.setdefault((e.dataset, round(e.metric_waypoint_spacing, 4)), {"train": 0, "val": 0, "test": 0})
        group[e.split] = group.get(e.split, 0) + 1
    if len(groups) < 2:
        return None
    return [
        {"dataset": name, "metric_waypoint_spacing": spacing, "trajectories": counts}
        for (name, spacing), counts in groups.items()
    ]


def run_info(
    run_dir: pathlib.Path,
    checkpoint: pathlib.Path,
    decoded: ChannelReader,
    episodes: list,
    queries: int,
    nwm: dict,
    ablations: list,
    query_split: str = "test",
) -> dict:
    info = {"dataset": episodes[0].dataset if episodes else "?", "queries": queries, "machine": machine_description()}
    if query_split != "test":
        info["query_split"] = query_split
    query_counts: dict[str, int] = {}
    for record in decoded.messages([channels.SEGMENT.topic]):
        for split in ("val", "test"):
            query_counts[split] = query_counts.get(split, 0) + selects(record.message, split)
    info["splits"] = {
        split: {
            "trajectories": sum(e.split == split for e in episodes),
            **({"queries": query_counts[split]} if split in query_counts else {}),
        }
        for split in ("train", "val", "test")
    }
    mix = dataset_mix(episodes)
    if mix:
        info["mix"] = mix
    styles = world_styles(decoded)
    if styles:
        info["styles"] = styles
    train_config = _read_json(checkpoint / "train_config.json")
    if train_config:
        info["preset"] = train_config.get("preset")
    training = {}
    sources = {
        "swam": checkpoint,
        "world_model": run_dir / WORLD_MODEL,
        **{folder.name: folder / CHECKPOINT for folder in ablations},
    }
    for name, folder in sources.items():
        trained = _read_json(folder / "train_report.json")
        if trained:
            training[name] = trained
    for path in [
        *sorted((run_dir / BASELINE_MODELS).glob("*/train_report.json")),
        *(f / BASELINE_MODELS / f.name / "train_report.json" for f in ablations),
    ]:
        if path.is_file():
            training[path.parent.name] = _read_json(path)
    for folder in sorted(
        p for p in (run_dir / SEEDS).glob("*") if p.is_dir()
    ):  # the other training runs' costs, beside the run's
        for name, path in [
            ("swam", folder / CHECKPOINT / "train_report.json"),
            ("world_model", folder / WORLD_MODEL / "train_report.json"),
            *((p.parent.name, p) for p in sorted((folder / BASELINE_MODELS).glob("*/train_report.json"))),
        ]:
            trained = _read_json(path) if path.is_file() else None
            if trained and name in training:
                training[name].setdefault("other_runs", []).append(
                    {"run": folder.name, **{k: trained.get(k) for k in ("steps", "seconds", "kept_step")}}
                )
    info["training"] = training
    budgets = sorted({round(t["budget_s"]) for t in training.values() if t and t.get("budget_s")})
    info["training_budget"] = (
        f"{budgets[0]} s of wall-clock training each (steps follow from each method's measured step time)"
        if len(budgets) == 1
        else f"budgets differ: {budgets} s"
        if budgets
        else "a fixed step count per method (the training column; swam_pipeline.budget.PRESET_STEPS)"
    )
    fitted = [
        name
        for name, folder in (("the VAE (fit-vae)", VAE), ("the depth network (fit-depth)", DEPTH_MODEL))
        if (run_dir / folder / "fit_report.json").is_file()
    ]
    if fitted:
        info["training_budget"] += (
            f"; {' and '.join(fitted)}, fitted on the training frames, serve SWAM and the world model only and are "
            "counted in no method's budget"
        )
    seeds_runs = sorted(p.name for p in (run_dir / SEEDS).glob("*") if p.is_dir())
    info["training_runs"] = (
        f"seed 0 (this run) and {', '.join(seeds_runs)} (seeds/)"
        if seeds_runs
        else "one training run (seed 0): `make seeds` adds two"
    )
    planners = {"0": read_planner_info(checkpoint, missing_ok=True)} | {
        folder.name: read_planner_info(folder / CHECKPOINT, missing_ok=True)
        for folder in sorted(p for p in (run_dir / SEEDS).glob("*") if p.is_dir())
    }
    info["choices"] = val_choices(planners, training, train_config)
    info["depth"] = depth_info(run_dir, decoded, episodes, query_split)
    if "planner" in nwm:
        info["world_model_planners"] = nwm["planner"]
        info |= {key: nwm[key] for key in ("nwm_nomad", "nwm_nomad_previous_rule", "nwm_cem") if key in nwm}
        info["world_model_timing"] = nwm.get("timing", "")
        if "batched_seconds" in nwm:
            info["world_model_batched_seconds"] = json.loads(nwm["batched_seconds"])
    # how the released CDiT planned (--official-weights)
    info |= {key: nwm[key] for key in ("released_world_model", "nwm_cem_released") if key in nwm}
    nomad = training.get("nomad") or {}
    if "temperature" in nomad:
        info["nomad_temperature"] = f"{nomad['temperature']}" + (
            " (chosen on val: ATE " + ", ".join(f"{t}: {v}" for t, v in nomad["temperature_val_ate"].items()) + ")"
            if nomad.get("temperature_val_ate")
            else ""
        )
    denoised = (
        next(read_run_file(run_dir / DENOISED).messages([channels.DENOISED.topic]), None)
        if (run_dir / DENOISED).is_file()
        else None
    )
    if denoised is not None:
        provenance = read_run_file(run_dir / DENOISED).metadata(STAGE_METADATA) or {}
        noise_scale = json.loads(provenance.get("config", "{}")).get("noise_scale")
        sample = denoised.message
        info["swam_sampler"] = (
            f"{sample.sampler}, {sample.steps} steps, {sample.timestep_spacing or 'leading'} spacing"
            + (f", noise scale {noise_scale}" if noise_scale is not None else "")
        )
    live = live_bench_info(run_dir)
    if live:
        info["live_bench"] = live
    stages = stage_log(run_dir)
    if stages:
        info["stages"] = {
            name: {"seconds": row["seconds"], "peak_rss_mb": row["peak_rss_mb"], "processes": row.get("world_size", 1)}
            for name, row in stages.items()
        }
    return info


def live_bench_info(run_dir: pathlib.Path) -> dict | None:
    """What `swam live-bench` measured of the run's live model (live_bench.json), for the report's time table."""
    path = run_dir / LIVE_BENCH
    if not path.is_file():
        return None
    try:
        document = json.loads(path.read_text())
        return {key: document[key] for key in ("checkpoint", "why", "cores", "rates")}
    except (OSError, ValueError, KeyError, TypeError):
        return None


def depth_info(run_dir: pathlib.Path, decoded: ChannelReader, episodes: list, split: str = "test") -> dict | None:
    """The depth backend the run's depth stage used, and a learned one's accuracy on val (its fit) and, when the test
    queries are scored, on the test frames."""
    if not (run_dir / DEPTH).is_file():
        return None
    meta = read_run_file(run_dir / DEPTH).metadata("swam.depth") or {}
    backend, weights = meta.get("backend", "?"), meta.get("weights") or None
    info = {"backend": backend, "weights": weights}
    if backend == "dataset":
        info["note"] = "The dataset's own depth: an oracle a robot does not have."
        return info
    if backend != "learned" or not weights:
        info["note"] = "Estimated from RGB."
        return info
    fit = _read_json(pathlib.Path(weights) / "fit_report.json") or {}
    info["note"] = (
        f"Estimated from the RGB frame alone by the run's monocular network (`swam fit-depth`: "
        f"{fit.get('parameters', '?')} parameters, "
        f"{fit.get('steps', '?')} steps in {fit.get('seconds', '?')} s on {fit.get('training_frames', '?')} training "
        f"frames)."
    )
    info["val"] = fit.get("val")
    test = [e for e in episodes if e.split == "test" and e.has_depth]
    if test and split == "test":
        from swam_pipeline.depth.learned import LearnedDepth
        from swam_pipeline.depth.mono import DepthAccuracySum

        model, accuracy = LearnedDepth(weights), DepthAccuracySum()
        for rgb, metric in read_true_depth_frames(decoded, test):
            accuracy.add(model.predict(rgb), metric)
        info["test"] = accuracy.result().as_dict()
    return info
