"""The run's closed-loop results for the report: navigate.json (in process) and sim.json (across processes, over
zenoh), each with its tagged siblings, summarised; the episode lists stay in their files."""

from __future__ import annotations

import json
import pathlib

from stages.run_folder import NAVIGATE_JSON, SEEDS, SIM_JSON, tagged
from swam_pipeline.errors import InputError


def closed_loop_files(run_dir: pathlib.Path) -> list[pathlib.Path]:
    """navigate.json, sim.json and their tagged siblings (--tag)."""
    return [
        path
        for name in (NAVIGATE_JSON, SIM_JSON)
        for path in ([run_dir / name] if (run_dir / name).is_file() else []) + sorted(run_dir.glob(tagged(name, "*")))
    ]


def closed_loop_summary(run_dir: pathlib.Path) -> dict | None:
    """navigate.json's summaries (in process) and sim.json's (across processes), for the report's closed-loop table;
    the episode lists stay in their files."""
    runs, figure = {}, None
    for path in closed_loop_files(run_dir):
        loop = "in process" if path.name.startswith(NAVIGATE_JSON.partition(".")[0]) else "zenoh"
        tag = path.stem.partition("_")[2]
        try:
            document = json.loads(path.read_text())
            summary = {key: document[key] for key in ("split", "config", "methods")}
            if loop == "in process" and not tag:
                summary["training_runs"] = _closed_loop_training_runs(run_dir, document)
        except (json.JSONDecodeError, KeyError, TypeError) as error:
            raise InputError(path, f"not a closed-loop summary ({type(error).__name__}: {error})") from None
        if loop == "zenoh":
            loop = f"zenoh, {document['config'].get('clock', '?')}" + (
                "" if document.get("complete", True) else ", incomplete"
            )
        runs[loop + (f" ({tag})" if tag else "")] = summary
        figure = figure or document.get("figure")
    return {"runs": runs, "figure": figure} if runs else None


def _closed_loop_training_runs(run_dir: pathlib.Path, document: dict) -> dict:
    """Each method's overall success and SPL per training run: the run's own navigate.json (training seed 0) and
    those of `make seeds` (<run>/seeds/<k>/navigate.json) driven on the same episode set."""
    per_run = {"0": document}
    for folder in sorted((run_dir / SEEDS).glob("*")):
        path = folder / NAVIGATE_JSON
        if path.is_file():
            other = json.loads(path.read_text())
            if other.get("config", {}).get("navigation") == document["config"]["navigation"]:
                per_run[folder.name] = other
    return {
        method: {
            run: {key: d["methods"][method]["all"][key]["mean"] for key in ("success", "spl")}
            for run, d in per_run.items()
            if method in d["methods"]
        }
        for method in document["methods"]
    }
