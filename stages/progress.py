"""What a stage tells its user while it works: the summary line, counted warnings and progress bars."""

from __future__ import annotations

import sys


class Warnings:
    """Counted warnings: the first few are shown as they happen, all are counted in the summary."""

    def __init__(self, stage: str, show: int = 10):
        self.stage = stage
        self.show = show
        self.count = 0

    def warn(self, text: str) -> None:
        self.count += 1
        if self.count <= self.show:
            print(f"swam {self.stage}: warning: {text}", file=sys.stderr)
        elif self.count == self.show + 1:
            print(f"swam {self.stage}: warning: further warnings are only counted", file=sys.stderr)

    def summary(self) -> str:
        return f"{self.count} warning{'s' if self.count != 1 else ''}" if self.count else "no warnings"


def step_progress(bar, every: int = 10):
    """on_step(step, loss) for a training loop: advances the progress bar and shows the loss every `every` steps."""

    def on_step(step: int, loss: float) -> None:
        bar.update(step + 1 - bar.n)  # to the step itself: a training that went on from a check starts there
        if step % every == 0:
            bar.set_postfix(loss=f"{loss:.4f}")

    return on_step


def budget_progress(bar, stage: str | None = None, budget_s: float = 0.0):
    """on_budget(steps) for a training loop under a wall-clock budget: the bar's total becomes the steps the budget
    buys (and, given the stage, it says so, and says when a revision changes them)."""
    counts = []

    def on_budget(steps: int) -> None:
        bar.total = steps
        bar.refresh()
        if stage and not counts:
            report(stage, f"a {budget_s:.0f} s budget buys {steps} steps on this machine (revised as it trains)")
        elif stage and steps != counts[-1]:
            report(stage, f"the budget's time left buys {steps} steps in all")
        counts.append(steps)

    return on_budget


def report(stage: str, text: str) -> None:
    print(f"swam {stage}: {text}", file=sys.stderr)


def reset_peak_rss() -> None:
    """Start measuring this process's peak resident memory afresh (Linux: /proc/self/clear_refs), so that each stage
    of a `swam chain` reports its own peak, not the chain's."""
    try:
        with open("/proc/self/clear_refs", "w") as handle:
            handle.write("5")
    except OSError:
        pass


def peak_rss_mb() -> float:
    """This process's peak resident memory since reset_peak_rss (since it started where that cannot be reset)."""
    try:
        with open("/proc/self/status") as handle:
            for line in handle:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def kept_weights(result: dict) -> str:
    """Which weights a training run kept and why it ended, from its report."""
    metric = result.get("val_metric", "val loss")
    if result["stopped_early"]:
        return f", stopped early on the {metric} (weights of step {result['kept_step']})"
    return f", weights of step {result['kept_step']} (best {metric})"
