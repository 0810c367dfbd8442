"""Means over training runs and paired 95 % intervals from the val rows the benches append (val only).

    python bench/compare_val_rows.py docs/results/trajectory_length.jsonl [--by training_world] [--against 540x40]

Each row is one training run of one method: its "method", the --by field (what the rows compare, e.g. the world it
was trained on), its training "seed" and "val_query_ates" (each val query's ATE by id, as bench_goal_reading and
bench_swam_routes record them). For every method the script prints each group's val ATE as the mean ± std over its
training runs with each run's figure (in the order of their seeds), and the paired difference of every group
against --against (or against each other group) with its 95 % interval over val trajectories and training runs
(swam_pipeline.comparison).
"""

from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np

from swam_pipeline.comparison import interval_text, paired_interval, verdict


# What verdict()'s word for the reference says of the other group's val ATE.
ABOUT_THE_OTHER = {"better": "higher", "worse": "lower"}


def read_rows(paths: list[pathlib.Path]) -> list[dict]:
    rows = []
    for path in paths:
        for number, line in enumerate(path.read_text().splitlines(), 1):
            if not line.strip():
                continue
            row = json.loads(line)
            if "val_query_ates" not in row:
                raise SystemExit(f"{path}:{number}: no val_query_ates (each val query's ATE) to compare")
            rows.append(row)
    return rows


def tables(rows: list[dict], by: str) -> dict[str, dict[str, dict[str, dict[str, float]]]]:
    """method -> group -> training run -> query id -> ATE."""
    grouped: dict[str, dict[str, dict[str, dict[str, float]]]] = {}
    for row in rows:
        runs = grouped.setdefault(row["method"], {}).setdefault(str(row[by]), {})
        seed = str(row.get("seed", len(runs)))
        if seed in runs:
            raise SystemExit(f"two rows of {row['method']}, {by} {row[by]}, training seed {seed}")
        runs[seed] = row["val_query_ates"]
    return grouped


def _seed_order(seed: str) -> tuple:
    return (0, int(seed), "") if seed.lstrip("-").isdigit() else (1, 0, seed)


def summary(rows: list[dict], by: str, against: str | None = None) -> list[str]:
    lines = []
    for method, groups in tables(rows, by).items():
        for group, runs in groups.items():
            means = [float(np.mean(list(runs[seed].values()))) for seed in sorted(runs, key=_seed_order)]
            spread = f" ± {np.std(means, ddof=1):.3f}" if len(means) > 1 else ""
            each = " / ".join(f"{m:.3f}" for m in means)
            lines.append(f"{method}, {group}: {np.mean(means):.3f}{spread} ({len(means)} runs: {each})")
        names = list(groups)
        pairs = [(against, g) for g in names if g != against] if against in groups else []
        pairs = pairs or [(a, b) for i, a in enumerate(names) for b in names[i + 1 :]]
        for reference, other in pairs:
            result = paired_interval(groups[reference], groups[other])
            if result is None:
                continue
            # verdict() judges the reference: better where the other's ATE is higher
            judged = verdict(result, ranked=min(result["training_runs"]) > 1)
            lines.append(
                f"{method}, {other} - {reference}: {interval_text(result, 3)} over {result['queries']} queries, "
                f"runs {result['training_runs']}: {ABOUT_THE_OTHER.get(judged, judged)}"
            )
    return lines


def main(argv: list[str] | None = None) -> list[str]:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("rows", type=pathlib.Path, nargs="+", help="JSONL files of val rows")
    parser.add_argument("--by", default="training_world", help="the field whose values are compared")
    parser.add_argument("--against", help="the group every other is compared with (default: each pair)")
    args = parser.parse_args(argv)
    lines = summary(read_rows(args.rows), args.by, args.against)
    print("\n".join(lines))
    return lines


if __name__ == "__main__":
    main()
