"""Paired comparisons of two planners on the same queries: a bootstrap over trajectories and training runs.

A method's ATE is a mean over training runs of means over queries. Two methods scored on the same queries differ by
the same amount on a query whatever its difficulty, so the comparison is paired over queries; queries drawn from one
trajectory share their scenery and are not independent, so the bootstrap resamples trajectories (clusters), each with
all its queries. The training runs of each method are resampled too, apart (the runs of two methods are independent
draws, not pairs): the interval then carries both the noise of the test set and that of training.
"""

from __future__ import annotations

import numpy as np

RESAMPLES = 2000
CONFIDENCE = 0.95
# The verdict without the spread of training runs on both sides: the query-only interval is kept, not ranked on.
ONE_RUN = "not ranked (one training run)"
# The per-query figures a committed snapshot keeps.
COMPACT_KEYS = ("ate", "rpe", "final_distance")


def trajectory_of(query_id: str) -> str:
    """The trajectory a query is drawn from (ids <trajectory>/<start>[+<horizon>])."""
    return query_id.rsplit("/", 1)[0]


def field_of(row, key: str):
    """A per-query row's field: rows are scores.json's dicts or scoring.QueryScore objects."""
    return row[key] if isinstance(row, dict) else getattr(row, key)


def ate_table(rows, method: str) -> dict[str, dict[str, float]]:
    """training run -> query id -> the method's ATE on it, the mean over sampling seeds, from per-query rows (dicts
    or objects with id, method, run, seed and ate)."""
    values: dict[str, dict[str, list[float]]] = {}
    for row in rows:
        if field_of(row, "method") == method:
            by_id = values.setdefault(str(field_of(row, "run")), {})
            by_id.setdefault(field_of(row, "id"), []).append(float(field_of(row, "ate")))
    return {run: {i: float(np.mean(v)) for i, v in by_id.items()} for run, by_id in values.items()}


def paired_interval(
    reference: dict[str, dict[str, float]],
    other: dict[str, dict[str, float]],
    resamples: int = RESAMPLES,
    confidence: float = CONFIDENCE,
    seed: int = 0,
) -> dict | None:
    """The difference other - reference of the mean ATE (positive: the reference plans closer to the truth) on the
    queries both planned, with its `confidence` percentile interval from `resamples` bootstrap draws of trajectories
    and of each method's training runs (ate_table's layout). None when they share no query."""
    ids = sorted(set.intersection(*(set(by_id) for by_id in (*reference.values(), *other.values()))))
    if not ids:
        return None
    a = np.array([[by_id[i] for i in ids] for by_id in reference.values()])  # [runs, queries]
    b = np.array([[by_id[i] for i in ids] for by_id in other.values()])
    clusters = sorted({trajectory_of(i) for i in ids})
    cluster_of = np.array([clusters.index(trajectory_of(i)) for i in ids])
    rng = np.random.default_rng(seed)
    # weights [resamples, queries]: how often each query's trajectory was drawn
    drawn = rng.integers(0, len(clusters), size=(resamples, len(clusters)))
    counts = np.stack([np.bincount(d, minlength=len(clusters)) for d in drawn])
    weights = counts[:, cluster_of].astype(float)
    runs_a = rng.integers(0, len(a), size=(resamples, len(a)))
    runs_b = rng.integers(0, len(b), size=(resamples, len(b)))
    mean_a = a[runs_a].mean(axis=1)  # [resamples, queries]
    mean_b = b[runs_b].mean(axis=1)
    differences = ((mean_b - mean_a) * weights).sum(axis=1) / weights.sum(axis=1)
    tail = 100 * (1 - confidence) / 2
    low, high = np.percentile(differences, [tail, 100 - tail])
    return {
        "difference": float(b.mean() - a.mean()),
        "interval": [float(low), float(high)],
        "confidence": confidence,
        "queries": len(ids),
        "trajectories": len(clusters),
        "training_runs": [len(a), len(b)],
        "resamples": resamples,
    }


def interval_text(interval: dict, digits: int = 2) -> str:
    """ "difference [low, high]", signed."""
    low, high = interval["interval"]
    return f"{interval['difference']:+.{digits}f} [{low:+.{digits}f}, {high:+.{digits}f}]"


def verdict(interval: dict | None, ranked: bool) -> str:
    """The reference against the other: better (the interval of other - reference above zero), worse (below), or
    tie; ONE_RUN unless both methods have their training-run spread (`ranked`)."""
    if not ranked or interval is None:
        return ONE_RUN
    low, high = interval["interval"]
    return "better" if low > 0 else "worse" if high < 0 else "tie"


def compact_per_query(rows) -> dict:
    """Per-query rows (dicts with id, method, run, seed, ate, rpe, final_distance) as {"ids": [...], "methods":
    {method: {run: {seed: {"ate": [...], "rpe": [...], "final_distance": [...]}}}}}, each list in the order of
    "ids", 4 decimals: small enough to commit, complete enough to pair any two methods again."""
    ids = sorted({row["id"] for row in rows})
    position = {query: i for i, query in enumerate(ids)}
    methods: dict = {}
    for row in rows:
        lists = (
            methods.setdefault(row["method"], {})
            .setdefault(str(row["run"]), {})
            .setdefault(str(row["seed"]), {key: [None] * len(ids) for key in COMPACT_KEYS})
        )
        for key in COMPACT_KEYS:
            value = row.get(key)
            lists[key][position[row["id"]]] = None if value is None else round(float(value), 4)
    return {"ids": ids, "methods": methods}


def expand_per_query(compact: dict) -> list[dict]:
    """compact_per_query's inverse (to 4 decimals): the per-query rows, one per method, run, seed and query."""
    rows = []
    for method, runs in compact["methods"].items():
        for run, seeds in runs.items():
            for seed, lists in seeds.items():
                for i, query in enumerate(compact["ids"]):
                    if lists["ate"][i] is not None:
                        rows.append(
                            {"id": query, "method": method, "run": run, "seed": int(seed)}
                            | {key: lists[key][i] for key in COMPACT_KEYS}
                        )
    return rows
