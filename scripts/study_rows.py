"""The study's committed rows (docs/study.md): each finished training run's plans, training reports and closed-loop
episodes copied out of its run folder, and the study's table made from them alone.

    python scripts/study_rows.py --run-dir runs/study/synthetic_mix[/seeds/K] --training-run K --out docs/results/study
    python scripts/study_rows.py --report docs/results/study [--readme README.md]
    python scripts/study_rows.py --status runs/study/synthetic_mix     # where each training run stands
    python scripts/study_rows.py --run-dir runs/study/synthetic_mix/seeds/K --training-run K --save-training

A training run's file, run<K>.json, holds every plan of its test and zero-shot queries (waypoints to 4 decimals, each
query's truth once), so the table is scored again from it (the ATE within 1e-4 of the run's own), its methods'
training reports (examples seen, seconds, FLOPs, the val curve, why training stopped), navigate.json's summary and
each closed-loop episode's success and SPL.
The report pairs the methods over queries and training runs (swam_pipeline.comparison) and writes README.md beside
the rows; with --readme it also writes the headline table between the page's STUDY_BEGIN and STUDY_END lines
(scripts/docs_check.py holds the README to the rows the same way).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import subprocess
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from stages.run_folder import BASELINE_MODELS, CHECKPOINT, WORLD_MODEL, stage_log_rows  # noqa: E402
from swam_pipeline.atomic import OUTPUT_MARK, atomic_write_text  # noqa: E402
from swam_pipeline.comparison import interval_text, paired_interval, verdict  # noqa: E402
from swam_pipeline.errors import InputError  # noqa: E402
from swam_pipeline.evaluation.scores import DETERMINISTIC, QueryScore, aggregate  # noqa: E402

ROWS_FORMAT = 1
# A row the baselines stage keeps for the pipeline's history (the candidate temperature before val chose it).
LEGACY_SUFFIX = "_previous_rule"
SPLITS = {"test": "scores.json", "zero_shot": "zero_shot/scores.json"}
TRAIN_REPORT = "train_report.json"
# The headline's display names, in the README's words.
DISPLAY_NAMES = {
    "oracle_goal_pose": "oracle: true goal pose",
    "oracle_distance": "oracle: true distance",
    "swam": "SWAM",
    "gnm": "GNM",
    "nomad": "NoMaD",
    "nwm_nomad_x16": "NWM+NoMaD x16",
    "nwm_cem": "NWM's CEM planner",
    "condition_encoder_only": "the condition encoder alone",
    "mean_path": "mean path",
}
STUDY_BEGIN = "<!-- the study's headline: scripts/study_rows.py --report docs/results/study --readme README.md -->"
STUDY_END = "<!-- end of the study's headline -->"


def _json(path: pathlib.Path) -> dict:
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise InputError(path, "not found: run the training run's stages first (make study SEED=K)") from None
    except ValueError as error:
        raise InputError(path, f"not valid JSON ({error})") from None


def _own_plans(document: dict, path: pathlib.Path) -> dict:
    """The plans of the folder's own models (training run "0" of its scores.json) with each query's truth once."""
    truth, plans = {}, []
    for row in document["per_query"]:
        if str(row["run"]) != "0":
            continue  # another training run's, merged into this folder's table
        truth.setdefault(row["id"], np.round(row["gt_xy"], 4).tolist())
        plans.append(
            {
                "id": row["id"],
                "method": row["method"],
                "seed": row["seed"],
                "xy": np.round(row["pred_xy"], 4).tolist(),
                "time_s": None if row.get("time_s") is None else round(float(row["time_s"]), 5),
            }
        )
    if not plans:
        raise InputError(path, "holds no plans of its own training run")
    return {"truth": truth, "plans": plans}


def save_training(run_dir: pathlib.Path, training_run: int, out: pathlib.Path) -> pathlib.Path:
    """The training reports a training run has so far (SWAM's, its world model's, each baseline's: cost, val curve,
    the check kept), written to training_run<K>.json as each training ends, so that hours of training are on record
    before the run's rows exist."""
    reports = {}
    for name, path in [
        ("swam", run_dir / CHECKPOINT / TRAIN_REPORT),
        ("world_model", run_dir / WORLD_MODEL / TRAIN_REPORT),
        *((path.parent.name, path) for path in sorted((run_dir / BASELINE_MODELS).glob(f"*/{TRAIN_REPORT}"))),
    ]:
        report = _json(path) if path.is_file() else {}
        if "stopped_by" in report or report.get("steps", 0) >= report.get("planned_steps", float("inf")):
            reports[name] = report  # a training under way has a report too, at its last checkpoint
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"training_run{training_run}.json"
    atomic_write_text(path, json.dumps({"format": ROWS_FORMAT, "training_run": training_run, "training": reports}))
    print(f"study_rows: wrote {path} ({', '.join(reports) or 'no training finished yet'})")
    return path


def stage_costs(folder: pathlib.Path, leave_out: set[str] = frozenset()) -> dict[str, dict]:
    """Each stage's longest run in the folder's stage log: the one that did the work (run again, a stage finds its
    output and takes seconds); of a stage resumed after a lost session, its last process."""
    costs: dict[str, dict] = {}
    for row in stage_log_rows(folder):
        if row["stage"] not in leave_out and row.get("seconds", 0) >= costs.get(row["stage"], {}).get("seconds", -1):
            costs[row["stage"]] = {"seconds": row["seconds"], "peak_rss_mb": row["peak_rss_mb"]}
    return costs


def export(run_dir: pathlib.Path, training_run: int, out: pathlib.Path) -> pathlib.Path:
    scores = _json(run_dir / SPLITS["test"])
    rows = {
        "format": ROWS_FORMAT,
        "training_run": training_run,
        "commit": subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
        ).stdout.strip(),
        "machine": scores["run"].get("machine"),
        "splits": scores["run"].get("splits"),
        "training": scores["run"].get("training", {}),
        "choices": scores["run"].get("choices"),
    }
    for split, name in SPLITS.items():
        if (run_dir / name).is_file():
            rows[split] = _own_plans(_json(run_dir / name), run_dir / name)
    missing = [name for name in (*SPLITS.values(), "navigate.json") if not (run_dir / name).is_file()]
    if missing:
        print(f"study_rows: warning: {run_dir} has no {', '.join(missing)}: its rows go without them", file=sys.stderr)
    if (run_dir / "navigate.json").is_file():
        navigate = _json(run_dir / "navigate.json")
        rows["navigate"] = {
            method: {
                "episodes": m["all"]["episodes"],
                "success": m["all"]["success"]["mean"],
                "spl": m["all"]["spl"]["mean"],
            }
            for method, m in navigate["methods"].items()
        }
        rows["navigate_episodes"] = {}
        for episode in navigate["episodes"]:
            by_id = rows["navigate_episodes"].setdefault(episode["method"], {})
            by_id[episode["episode"]] = [int(episode["success"]), round(float(episode["spl"]), 4)]
    rows["stages"] = stage_costs(run_dir)
    data_dir = (run_dir / "01_decoded.mcap").resolve().parent  # a study run's data is its parent run's
    if data_dir != run_dir.resolve():
        rows["data_stages"] = stage_costs(data_dir, leave_out=set(rows["stages"]))
    out.mkdir(parents=True, exist_ok=True)
    path = out / f"run{training_run}.json"
    atomic_write_text(path, json.dumps(rows, separators=(",", ":")))
    print(f"study_rows: wrote {path} ({path.stat().st_size / 1e6:.1f} MB)")
    return path


def load_runs(folder: pathlib.Path) -> list[dict]:
    runs = []
    for path in sorted(folder.glob("run*.json")):
        rows = _json(path)
        if rows.get("format") != ROWS_FORMAT:
            raise InputError(path, f"rows of format {rows.get('format')}, this script reads {ROWS_FORMAT}")
        runs.append(rows)
    if not runs:
        raise InputError(folder, "no run<K>.json rows: finish a training run first (make study SEED=0)")
    return runs


def scored(runs: list[dict], split: str) -> dict:
    """The split's methods over every training run (scores.aggregate: means, spread, headroom, paired intervals)."""
    scores = []
    for rows in runs:
        if split not in rows:
            continue
        truth = rows[split]["truth"]
        for plan in rows[split]["plans"]:
            deterministic = plan["method"] in DETERMINISTIC
            if deterministic and rows is not runs[0]:
                continue  # the same plans in every run's file
            run = "0" if deterministic else str(rows["training_run"])
            scores.append(
                QueryScore(
                    plan["id"],
                    plan["method"],
                    plan["seed"],
                    np.array(plan["xy"]),
                    np.array(truth[plan["id"]]),
                    plan["time_s"] or 0.0,
                    run=run,
                )
            )
    return aggregate(scores) if scores else {}


def _trained_parts(method: str) -> list[str]:
    """The training reports whose cost a method's row carries: NWM+NoMaD's world model and the nomad it samples its
    candidates from, NWM's CEM's world model, a released model's none (not trained here), else its own."""
    if method.endswith("_released"):
        return []
    if method.startswith("nwm_nomad"):
        return ["world_model", "nomad"]
    return ["world_model"] if method.startswith("nwm") else [method]


def _training_of(runs: list[dict], method: str) -> dict | None:
    parts = _trained_parts(method)
    ordered = sorted(runs, key=lambda rows: rows["training_run"])
    per_run = [[rows["training"].get(part) for part in parts] for rows in ordered]
    per_run = [reports for reports in per_run if reports and all(reports)]
    if not per_run:
        return None

    def mean(*keys: str) -> float:
        """The mean over runs of the sum over the parts of the first of `keys` a report has."""
        total = lambda r: next((r[k] for k in keys if r.get(k)), 0)  # noqa: E731
        return float(np.mean([sum(total(r) for r in reports) for reports in per_run]))

    # Minutes are the first training run's (run 0's, as the plans' times): a run trained alone may take more threads.
    first = per_run[0]
    return {
        "examples": mean("examples_seen", "samples_seen"),
        "minutes": sum(r.get("seconds") or 0 for r in first) / 60,
        "flops": mean("train_flops"),
        "stopped_by": sorted({r.get("stopped_by", "steps") for reports in per_run for r in reports}),
    }


def table(methods: dict, runs: list[dict], title: str) -> list[str]:
    lines = [
        f"| {title} | ATE (± over runs) | each run | share of the headroom | its ATE - SWAM's [paired 95 %] | SWAM is "
        "| examples seen | training minutes (run 0's) | training FLOPs | stopped by | time / episode (s) |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in sorted(methods.items(), key=lambda item: item[1]["ate"]):
        if name.endswith(LEGACY_SUFFIX):
            continue
        interval = m.get("vs_swam_interval")
        low_high = interval_text(interval) if interval else "—"
        trained = _training_of(runs, name)
        cells = (
            [
                f"{trained['examples']:,.0f}",
                f"{trained['minutes']:.0f}",
                f"{trained['flops'] / 1e15:.2f}",
                ", ".join(trained["stopped_by"]),
            ]
            if trained
            else ["—"] * 4
        )
        each = " / ".join(f"{value:.2f}" for value in m["ate_runs"]) if len(m["ate_runs"]) > 1 else "—"
        lines.append(
            f"| {name} | {_plus_minus(m)} | {each} | {_share(m)} | {low_high} | {m.get('vs_swam') or '—'} | "
            + " | ".join(cells)
            + f" | {m.get('time_s') or 0:.3f} |"
        )
    return lines


def stage_table(runs: list[dict]) -> list[str]:
    """Each stage's wall time and peak resident memory: the data's once, each training run's own."""
    lines = [
        "## Stages: time and memory",
        "",
        "Each stage's longest run (the one that did the work; of a stage resumed after a lost session, its last "
        "process: a training's whole time is its row's training minutes above).",
        "",
        "| stage | runs | minutes | peak RSS (MB) |",
        "|---|---|---|---|",
    ]
    data = next((rows["data_stages"] for rows in runs if rows.get("data_stages")), {})
    for name, cost in data.items():
        lines.append(f"| {name} | the data, shared | {cost['seconds'] / 60:.1f} | {cost['peak_rss_mb']:,.0f} |")
    for name in dict.fromkeys(name for rows in runs for name in rows.get("stages", {})):
        costs = [(rows["training_run"], rows["stages"][name]) for rows in runs if name in rows.get("stages", {})]
        training_runs = " / ".join(str(run) for run, _ in costs)
        minutes = " / ".join(f"{cost['seconds'] / 60:.1f}" for _, cost in costs)
        peaks = " / ".join(f"{cost['peak_rss_mb']:,.0f}" for _, cost in costs)
        lines.append(f"| {name} | {training_runs} | {minutes} | {peaks} |")
    return lines + [""] if len(lines) > 7 else []


def val_curves(runs: list[dict]) -> list[str]:
    """Every trained model's checks of the rule: its val score by examples seen, the kept one starred."""
    lines = [
        "## Val curves",
        "",
        "Each check of the study's rule, by examples seen (thousands); * the check whose weights were kept.",
        "",
        "| trained | run | val score | checks | stopped by |",
        "|---|---|---|---|---|",
    ]
    for name in sorted({name for rows in runs for name in rows["training"]}):
        for rows in runs:
            trained = rows["training"].get(name) or {}
            if not trained.get("val_curve"):
                continue
            kept = trained.get("kept_examples")
            checks = ", ".join(
                f"{examples / 1000:,.0f}: {score:.3f}{'*' if examples == kept else ''}"
                for _, examples, score in trained["val_curve"]
            )
            metric, stopped = trained.get("val_metric", ""), trained.get("stopped_by", "")
            lines.append(f"| {name} | {rows['training_run']} | {metric} | {checks} | {stopped} |")
    return lines + [""]


def closed_loop(runs: list[dict]) -> dict[str, dict]:
    """Each driven method's closed-loop success over the training runs, and SWAM's against it: the paired 95 %
    interval of SWAM's success minus its over the episodes and training runs (comparison.paired_interval), with the
    verdict (better: above zero)."""
    tables: dict[str, dict[str, dict[str, float]]] = {}
    for rows in runs:
        for method, by_id in rows.get("navigate_episodes", {}).items():
            run = "0" if method in DETERMINISTIC or method == "oracle" else str(rows["training_run"])
            tables.setdefault(method, {})[run] = {episode: float(outcome[0]) for episode, outcome in by_id.items()}
    methods = {}
    for method, table in tables.items():
        per_run = [float(np.mean(list(by_id.values()))) for by_id in table.values()]
        m = {"success": float(np.mean(per_run)), "success_runs": per_run, "episodes": len(next(iter(table.values())))}
        if "swam" in tables and method != "swam" and method != "oracle":
            m["interval"] = paired_interval(table, tables["swam"])
            m["vs_swam"] = verdict(
                m["interval"], len(tables["swam"]) > 1 and len(table) > 1 or method in DETERMINISTIC
            )
        methods[method] = m
    return methods


def _share(m: dict) -> str:
    return "—" if m.get("headroom_share") is None else f"{100 * m['headroom_share']:.0f} %"


def _plus_minus(m: dict | None) -> str:
    if not m:
        return "—"
    spread = f" ± {m['ate_std']:.2f}" if m.get("spread") == "training runs" else ""
    return f"{m['ate']:.2f}{spread}"


def headline(runs: list[dict]) -> list[str]:
    """The README's table: the headline methods' test ATE with its spread over training runs, their share of the
    headroom, the paired interval against SWAM, zero-shot ATE, closed-loop success and what each cost to train."""
    test, zero_shot = scored(runs, "test"), scored(runs, "zero_shot")
    if not test:
        raise InputError("the study's rows", "hold no test plans")
    driven = closed_loop(runs)
    first = next(iter(test.values()))
    zero_shot_queries = next(iter(zero_shot.values()))["queries"] if zero_shot else 0
    lines = [
        f"{len(runs)} training run{'s' if len(runs) > 1 else ''} "
        f"({', '.join(str(rows['training_run']) for rows in runs)}); {first['queries']} "
        f"test queries, {zero_shot_queries} zero-shot; ATE in waypoint units, ± over training runs; time: training "
        "run 0's plans, one thread each, the world model's rollouts batched; training minutes: run 0's, on one "
        "thread beside another run; rows: "
        "[docs/results/study](docs/results/study/README.md).",
        "",
        "| method | ATE | share of the headroom | SWAM is [its ATE - SWAM's, paired 95 %] | zero-shot ATE "
        "| closed-loop success (SWAM is) | examples seen | training minutes | training PFLOP | time / episode |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, m in sorted(test.items(), key=lambda item: item[1]["ate"]):
        if name not in DISPLAY_NAMES:
            continue
        display = DISPLAY_NAMES[name]
        interval = m.get("vs_swam_interval")
        versus = (
            f"{m['vs_swam']} [{interval['difference']:+.2f}: {interval['interval'][0]:+.2f}, "
            f"{interval['interval'][1]:+.2f}]"
            if interval
            else "—"
        )
        loop = driven.get(name)
        trained = _training_of(runs, name)
        cost = (
            [
                f"{trained['examples']:,.0f}"
                + (" (cap, improving)" if "cap, improving" in trained["stopped_by"] else ""),
                f"{trained['minutes']:.0f}",
                f"{trained['flops'] / 1e15:.1f}",
            ]
            if trained
            else ["—"] * 3
        )
        time = f"{m['time_s']:.3f} s" if m.get("time_s") else "—"
        cells = [
            f"**{display}**" if name == "swam" else display,
            f"**{_plus_minus(m)}**" if name == "swam" else _plus_minus(m),
            _share(m),
            versus,
            _plus_minus(zero_shot.get(name)),
            "—" if loop is None else f"{loop['success']:.2f}" + (f" ({loop['vs_swam']})" if "vs_swam" in loop else ""),
            *cost,
            time,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def write_headline(readme: pathlib.Path, runs: list[dict]) -> None:
    """Replaces the lines between the README's STUDY_BEGIN and STUDY_END with the headline of `runs`."""
    text = readme.read_text()
    if STUDY_BEGIN not in text or STUDY_END not in text:
        raise InputError(readme, f"has no {STUDY_BEGIN!r} ... {STUDY_END!r} lines to write the study's table between")
    before, rest = text.split(STUDY_BEGIN, 1)
    _, after = rest.split(STUDY_END, 1)
    atomic_write_text(readme, before + STUDY_BEGIN + "\n" + "\n".join(headline(runs)) + "\n" + STUDY_END + after)


def report(folder: pathlib.Path) -> str:
    runs = load_runs(folder)
    labels = ", ".join(str(rows["training_run"]) for rows in runs)
    lines = [
        "# The study's table (generated by `make study-report` from the rows beside it)",
        "",
        f"Training runs: {labels} (commits {', '.join(sorted({rows['commit'] for rows in runs}))}; "
        f"{runs[0].get('machine')}). Each method trained by the study's rule (docs/study.md); "
        '"SWAM is": the paired 95 % interval over queries and training runs. A row\'s training cost is what it '
        "was trained on: NWM+NoMaD's its world model's and nomad's together, NWM's CEM's its world model's.",
        "",
    ]
    for split, title in (("test", "test"), ("zero_shot", "zero-shot, corridors")):
        methods = scored(runs, split)
        if methods:
            queries = next(iter(methods.values()))["queries"]
            lines += table(methods, runs, f"{title}, {queries} queries") + [""]
    navigated = [rows["navigate"] for rows in runs if "navigate" in rows]
    driven = closed_loop(runs)
    if navigated:
        lines += [
            "| closed loop | episodes | success (each run) | SPL | SWAM's success - its [paired 95 %] | SWAM is |",
            "|---|---|---|---|---|---|",
        ]
        for method in sorted(navigated[0], key=lambda name: -driven.get(name, {}).get("success", 0)):
            success = [n[method]["success"] for n in navigated if method in n]
            spl = [n[method]["spl"] for n in navigated if method in n]
            each = " / ".join(f"{s:.2f}" for s in success)
            loop = driven.get(method, {})
            interval = interval_text(loop["interval"]) if loop.get("interval") else "—"
            lines.append(
                f"| {method} | {navigated[0][method]['episodes']} | {np.mean(success):.2f} ({each}) | "
                f"{np.mean(spl):.2f} | {interval} | {loop.get('vs_swam') or '—'} |"
            )
        lines.append("")
    lines += stage_table(runs) + val_curves(runs)
    text = "\n".join(lines)
    atomic_write_text(folder / "README.md", text)
    return text


# A training run's chain (the Makefile's study-run-K), each step by the stage log's name in the folder it runs in.
RUN_STEPS = (
    ("SWAM", "", "train"),
    ("denoise", "", "denoise"),
    ("refine", "", "refine"),
    ("world model", "", "train --world-model"),
    ("baselines", "", "baselines"),
    ("zero-shot", "zero_shot", "score"),
    ("score", "", "score"),
    ("closed loop", "", "navigate"),
)
PROGRESS = {"SWAM": CHECKPOINT, "world model": WORLD_MODEL}


def _last_check(folder: pathlib.Path) -> str:
    """A training's progress file: its last val check and its planned steps."""
    try:
        progress = json.loads((folder / "train_progress.json").read_text())
    except (OSError, ValueError):
        return "started, no check yet"
    curve = progress.get("val_curve") or []
    best = min(curve, key=lambda check: check[2]) if curve else None
    last = f"checked at step {curve[-1][0]:,} of {progress['planned_steps']:,}: {curve[-1][2]:.3f}" if curve else ""
    return last + (f" (best {best[2]:.3f} at {best[0]:,})" if best else "")


def status(run_dir: pathlib.Path, results: pathlib.Path) -> list[str]:
    """Where each training run of the study in `run_dir` stands: the steps of its chain done (its stage logs), the
    one under way with its last check, the baselines' models finished, its rows committed or not."""
    lines = []
    seeds = sorted((run_dir / "seeds").glob("*"), key=lambda path: (len(path.name), path.name))
    if not seeds:
        return [f"{run_dir}: no training run started (make study)"]
    for folder in seeds:
        done = [step for step, where, stage in RUN_STEPS if stage in stage_costs(folder / where if where else folder)]
        pending = [step for step, _, _ in RUN_STEPS if step not in done]
        line = f"training run {folder.name}: " + (", ".join(done) + " done" if done else "nothing done")
        if pending:
            line += f"; next: {pending[0]}"
            if pending[0] in PROGRESS and (folder / PROGRESS[pending[0]]).is_dir():
                line += f" ({_last_check(folder / PROGRESS[pending[0]])})"
            if pending[0] == "baselines" and (folder / BASELINE_MODELS).is_dir():
                models = folder / BASELINE_MODELS
                finished = sorted(path.name for path in models.iterdir() if (path / OUTPUT_MARK).is_file())
                going = sorted(path.name[1:].split(".")[0] for path in models.glob(".*.progress.pt"))
                line += f" (models finished: {', '.join(finished) or 'none'}; under way: {', '.join(going) or 'none'})"
        rows = results / f"run{folder.name}.json"
        line += f"; rows {'written' if rows.is_file() else 'not written'} ({rows})"
        lines.append(line)
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, help="a finished training run's folder")
    parser.add_argument("--training-run", type=int, help="its training seed")
    parser.add_argument("--out", type=pathlib.Path, default=ROOT / "docs/results/study")
    parser.add_argument("--report", type=pathlib.Path, help="make the table from the rows in this folder")
    parser.add_argument("--readme", type=pathlib.Path, help="with --report: write the headline into this page too")
    parser.add_argument("--status", type=pathlib.Path, help="say where each training run of this study run stands")
    parser.add_argument(
        "--save-training", action="store_true", help="with --run-dir and --training-run: its training reports so far"
    )
    args = parser.parse_args(argv)
    try:
        if args.status:
            print("\n".join(status(args.status, args.out)))
        elif args.report:
            print(report(args.report))
            if args.readme:
                write_headline(args.readme, load_runs(args.report))
        elif args.run_dir is not None and args.training_run is not None:
            (save_training if args.save_training else export)(args.run_dir, args.training_run, args.out)
        else:
            parser.error("give --run-dir and --training-run, or --report")
    except InputError as error:
        print(f"study_rows: {error}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
