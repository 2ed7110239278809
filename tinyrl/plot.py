"""Learning curves: one run as a line; several runs as their mean and a 95 % band (μ ± 1.96 SE, the
band seed 003 draws over 15 runs). matplotlib is imported here only, so training never needs it."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np

from .errors import TinyRLError


def read_curve(run_dir, metric: str = "eval_mean"):
    """(steps, values) of one progress.csv column, skipping rows where it is empty."""
    path = Path(run_dir) / "progress.csv"
    if not path.is_file():
        raise TinyRLError(f"{run_dir} has no progress.csv: is it a run folder?")
    with open(path, newline="") as f:
        reader = csv.DictReader(f)
        if metric not in (reader.fieldnames or []):
            raise TinyRLError(f"progress.csv has no column '{metric}'; columns: {reader.fieldnames}")
        pts = [(int(r["step"]), float(r[metric])) for r in reader if r[metric] != ""]
    if not pts:
        raise TinyRLError(f"{path} has no '{metric}' values yet")
    steps, values = zip(*pts)
    return np.array(steps), np.array(values)


def _has_column(run_dir, name: str) -> bool:
    with open(Path(run_dir) / "progress.csv", newline="") as f:
        return name in (csv.DictReader(f).fieldnames or [])


def mean_band(curves):
    """Runs on a common step grid (the steps all runs reached): -> steps, mean, half-width 1.96·SE."""
    common = sorted(set.intersection(*(set(s.tolist()) for s, _ in curves)))
    if not common:
        raise TinyRLError("the runs share no logged step; were they evaluated at the same interval?")
    grid = np.array(common)
    table = np.stack([v[np.searchsorted(s, grid)] for s, v in curves])     # (runs, steps)
    mean = table.mean(axis=0)
    se = table.std(axis=0, ddof=1) / np.sqrt(len(curves)) if len(curves) > 1 else np.zeros_like(mean)
    return grid, mean, 1.96 * se


def plot_runs(runs, out, metric: str = "eval_mean", title: str | None = None) -> Path:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    curves = [read_curve(r, metric) for r in runs]
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    if len(curves) == 1:
        ax.plot(*curves[0], lw=1.8, label=Path(runs[0]).name)
        if metric == "eval_mean" and _has_column(runs[0], "eval_std"):   # shade ± std over eval episodes
            steps, std = read_curve(runs[0], "eval_std")
            mean = curves[0][1]
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2, label="± std over evaluation episodes")
    else:
        for s, v in curves:
            ax.plot(s, v, lw=0.6, alpha=0.35, color="tab:blue")
        grid, mean, half = mean_band(curves)
        ax.plot(grid, mean, lw=2, color="tab:blue", label=f"mean of {len(curves)} runs")
        ax.fill_between(grid, mean - half, mean + half, alpha=0.25, color="tab:blue", label="95 % band (±1.96 SE)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel({"eval_mean": "greedy evaluation return"}.get(metric, metric))
    ax.set_title(title or ", ".join(sorted({Path(r).name for r in runs}))[:80])
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    out = Path(out)
    fig.savefig(out)
    plt.close(fig)
    return out
