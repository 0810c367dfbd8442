"""The report's PNG figures (matplotlib, drawn into a folder the caller owns)."""

from __future__ import annotations

import numpy as np
from swam_pipeline.evaluation.report import CLOSED_LOOP_FIGURE


def plot_closed_loop(shown: list[dict], folder) -> str:
    """The driven-path figure (navigation.path_figure's data) as closed_loop.png in `folder`; returns its name."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(shown), figsize=(3.6 * len(shown), 3.8), squeeze=False)
    for ax, item in zip(axes[0], shown):
        for x, y, r in item["circles"]:
            ax.add_patch(plt.Circle((x, y), r, color="0.6"))
        for x0, y0, x1, y1 in item["segments"]:
            ax.plot([x0, x1], [y0, y1], color="0.4", lw=2)
        route = np.asarray(item["route"])
        ax.plot(route[:, 0], route[:, 1], "--", color="black", lw=1.2, label="route")
        ax.add_patch(plt.Circle(route[-1], item["goal_radius_m"], fill=False, ls=":", color="black"))
        for method, path in item["paths"].items():
            path = np.asarray(path)
            ax.plot(path[:, 0], path[:, 1], "-", lw=1.2, label=method)
        ax.plot(*route[0], "ko", ms=4)
        ax.plot(*route[-1], "k*", ms=9)
        ax.set_xlim(*item["window"][0])
        ax.set_ylim(*item["window"][1])
        ax.set_aspect("equal")
        ax.set_title(f"{item['episode']} (goal {item['band']} frames on)", fontsize=8)
        ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=6, loc="best")
    fig.suptitle("driven paths (m, world frame): start ●, goal ★ and its success radius, obstacles grey", fontsize=9)
    fig.tight_layout()
    fig.savefig(folder / "closed_loop.png", dpi=120)
    plt.close(fig)
    return "closed_loop.png"


def plot_figures(document: dict, strip: dict | None, folder) -> dict[str, str]:
    """PNG figures in `folder`: success curves, predicted against true paths, a strip of predicted against true
    frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figures = {}
    budget = document.get("budget")
    if budget:
        fig, axes = plt.subplots(1, 2, figsize=(9, 3.5), sharey=True)
        for ax, split in zip(axes, ("val", "test")):
            for name, points in budget["methods"].items():
                points = sorted(points, key=lambda point: point["minutes"])
                ax.plot([p["minutes"] for p in points], [p[f"{split}_ate"] for p in points], "-o", ms=3, label=name)
            ax.set_xscale("log")
            minutes = sorted({p["minutes"] for points in budget["methods"].values() for p in points})
            ax.set_xticks(minutes, [f"{m:g}" for m in minutes])
            ax.minorticks_off()
            ax.set_xlabel("training budget (minutes of wall clock)")
            ax.set_title(f"{split} queries", fontsize=9)
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("ATE (waypoint units)")
        axes[0].legend(fontsize=7)
        fig.suptitle(f"ATE against training minutes ({budget.get('machine', '')})", fontsize=9)
        fig.tight_layout()
        fig.savefig(folder / "budget.png", dpi=120)
        plt.close(fig)
        figures["ATE against training minutes"] = "budget.png"
    shown = (document.get("closed_loop") or {}).get("figure")
    if shown:
        figures[CLOSED_LOOP_FIGURE] = plot_closed_loop(shown, folder)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    for name, curve in document["success_curves"].items():
        ax.plot(curve["tau"], curve["rate"], label=name)
    ax.set_xlabel("tau (waypoint units)")
    ax.set_ylabel("success rate")
    ax.set_ylim(0, 1)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(folder / "success_curves.png", dpi=120)
    plt.close(fig)
    figures["success@tau curves"] = "success_curves.png"

    rows = document["per_query"]
    ids = list(dict.fromkeys(r["id"] for r in rows))[:6]
    if ids:
        fig, axes = plt.subplots(2, 3, figsize=(9, 6))
        for ax, query in zip(axes.flat, ids):
            truth = next(r for r in rows if r["id"] == query)["gt_xy"]
            ax.plot([0] + [p[1] for p in truth], [0] + [p[0] for p in truth], "k-o", ms=3, label="true")
            for method in dict.fromkeys(r["method"] for r in rows):
                pred = next((r for r in rows if r["id"] == query and r["method"] == method), None)
                if pred is not None:
                    ax.plot(
                        [0] + [p[1] for p in pred["pred_xy"]], [0] + [p[0] for p in pred["pred_xy"]], "-", label=method
                    )
            ax.set_title(query, fontsize=8)
            ax.invert_xaxis()  # y is left: draw it to the left
            ax.set_aspect("equal", adjustable="datalim")
        axes.flat[0].legend(fontsize=7)
        fig.suptitle("predicted against true paths (x forward up, y left), waypoint units")
        fig.tight_layout()
        fig.savefig(folder / "trajectories.png", dpi=120)
        plt.close(fig)
        figures["predicted against true trajectories"] = "trajectories.png"

    if strip is not None:
        rows_of = [("true RGB", strip["true_rgb"]), ("predicted RGB", strip["pred_rgb"])]
        if strip.get("true_depth") is not None and strip.get("pred_depth") is not None:
            rows_of += [("true depth", strip["true_depth"]), ("predicted depth", strip["pred_depth"])]
        count = len(strip["true_rgb"])
        fig, axes = plt.subplots(len(rows_of), count, figsize=(1.3 * count, 1.4 * len(rows_of)))
        for r, (label, images) in enumerate(rows_of):
            for c in range(count):
                ax = axes[r, c]
                ax.imshow(
                    images[c],
                    cmap="inferno" if images[c].ndim == 2 else None,
                    vmin=-1 if images[c].ndim == 2 else None,
                    vmax=1 if images[c].ndim == 2 else None,
                )
                ax.set_xticks([])
                ax.set_yticks([])
                if c == 0:
                    ax.set_ylabel(label, fontsize=7)
        fig.suptitle(f"query {strip['id']}: the 8 frames after the start", fontsize=8)
        fig.tight_layout()
        fig.savefig(folder / "frames.png", dpi=120)
        plt.close(fig)
        figures["predicted against true RGB and depth frames"] = "frames.png"
    return figures
