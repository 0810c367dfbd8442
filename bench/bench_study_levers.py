"""SWAM's training choices for the study, on val (issue 53, item 4): each setting trained by the study's rule to one
cap of examples on the study run's latents, then planned on every val query (both action sources, and with every
goal replaced by the next query's), one JSON line per setting and training seed.

    python bench/bench_study_levers.py --run-dir runs/study/synthetic_mix --setting preset \
        [--setting condition_pairs_256='--condition-batch-size 256'] [--max-examples 320000] [--check-every 32000]
        [--seed 0] [--out docs/results/study_levers.jsonl]

Each setting trains in <run>/levers/<name>/ckpt with `swam train --ckpt` (resumable; one torch thread), so two
settings run side by side as two processes. The test split is never read. `python bench/compare_val_rows.py
docs/results/study_levers.jsonl --by setting` pairs the settings.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import shlex
import subprocess
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

from bench_swam_routes import score_on_val  # noqa: E402
from stages.run_folder import DEFAULT_RUN_DIR  # noqa: E402


def _commit() -> str:
    return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()


def main(argv: list[str] | None = None) -> list[dict]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--run-dir", type=pathlib.Path, default=DEFAULT_RUN_DIR)
    parser.add_argument("--setting", action="append", required=True, help="NAME or NAME='swam train options'")
    parser.add_argument("--max-examples", type=int, default=320_000)
    parser.add_argument("--check-every", type=int, default=32_000)
    parser.add_argument("--patience", type=int, default=0, help="0: to the cap, the whole curve")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--preset", default="tiny")
    parser.add_argument("--out", type=pathlib.Path, default=pathlib.Path("docs/results/study_levers.jsonl"))
    args = parser.parse_args(argv)
    rows = []
    for setting in args.setting:
        name, _, options = setting.partition("=")
        checkpoint = args.run_dir / "levers" / f"{name}_seed{args.seed}" / "ckpt"
        command = [
            sys.executable,
            "-m",
            "stages.cli",
            "train",
            "--run-dir",
            str(args.run_dir),
            "--ckpt",
            str(checkpoint),
            "--preset",
            args.preset,
            "--seed",
            str(args.seed),
            "--threads",
            "1",
            "--max-examples",
            str(args.max_examples),
            "--check-every",
            str(args.check_every),
            "--patience",
            str(args.patience),
            *shlex.split(options),
        ]
        began = time.perf_counter()
        subprocess.run(command, check=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
        trained = json.loads((checkpoint / "train_report.json").read_text())
        row = {
            "method": "swam",
            "setting": name,
            "options": options,
            "seed": args.seed,
            "max_examples": args.max_examples,
            "training": {
                key: trained.get(key)
                for key in ("steps", "examples_seen", "seconds", "flops_per_step", "train_flops", "kept_step")
            },
            "val_curve": trained.get("val_curve"),
            "commit": _commit(),
            "wall_s": round(time.perf_counter() - began, 1),
            **score_on_val(checkpoint, args.run_dir),
        }
        source = min(("diffusion", "vgar"), key=lambda s: row.get(f"val_ate_{s}", float("inf")))
        row["val_query_ates"] = row[f"val_query_ates_{source}"]
        row["action_source"] = source
        with args.out.open("a") as out:
            out.write(json.dumps(row) + "\n")
        print(json.dumps({k: v for k, v in row.items() if not k.startswith("val_query_ates")}))
        rows.append(row)
    return rows


if __name__ == "__main__":
    main()
