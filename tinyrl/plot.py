"""Learning curves: one run as a line; several runs (seeds) as their mean and a 95 % confidence band,
x̄ ± q · SE with SE = s / √runs (s with n − 1) and q = t_{0.975, n−1} below 30 runs, 1.96 from 30 on
(``tinyrl.stats.interval95``; the legend names which); each run is drawn too, as a thin line.
matplotlib is imported here only, so training never needs it."""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .baseline import BASELINES, read_baseline
from .checkpoint import atomic_write
from .curves import env_steps_per_step, read_curve
from .errors import TinyRLError
from .stats import band_label, interval95
from .sweep.folder import config_steps, load_sweep, sweep_runs
from .sweep.report import write_summary

if TYPE_CHECKING:
    from matplotlib.figure import Figure


def _has_column(run_dir: str | os.PathLike, name: str) -> bool:
    with open(Path(run_dir) / "progress.csv", newline="") as f:
        return name in (csv.DictReader(f).fieldnames or [])


def draw_runs(runs: Sequence[str | os.PathLike], metric: str = "eval_mean", title: str | None = None,
              compare: bool = False) -> Figure:
    """The learning-curve figure of one run or several, not yet saved (``plot_runs`` saves it).

    One run: its curve, and for eval_mean a band of ± the evaluation episodes' std where progress.csv
    has eval_std. Several: each run as a thin line, their mean (``mean_ci_band``) as a thick one with
    the 95 % band around it — the runs are taken as seeds of one setting. ``compare``: runs of
    different settings instead, each its own labelled line, no mean and no band. The x axis is env
    steps: a run with an action repeat k logs agent steps, drawn at k times their step
    (``curves.env_steps_per_step``), so that it lines up with runs without one.
    The caller closes the figure (``matplotlib.pyplot.close(fig)``).
    """
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    repeats = [env_steps_per_step(r) for r in runs]       # agent steps -> env steps for runs with a repeat
    curves = [(s * k, v) for (s, v), k in zip((read_curve(r, metric) for r in runs), repeats)]
    fig, ax = plt.subplots(figsize=(7, 4.2), dpi=120)
    if compare:                     # label each by its path below the runs' common folder (sweep: SETTING/sN)
        paths = [Path(r).resolve() for r in runs]
        common = Path(os.path.commonpath(paths))
        for path, (s, v) in zip(paths, curves):
            ax.plot(s, v, lw=1.6, label=str(path.relative_to(common)) if path != common else path.name)
    elif len(curves) == 1:
        ax.plot(*curves[0], lw=1.8, label=Path(runs[0]).name)
        if metric == "eval_mean" and _has_column(runs[0], "eval_std"):   # shade ± std over eval episodes
            std_steps, std_values = read_curve(runs[0], "eval_std")
            std_at = dict(zip((std_steps * repeats[0]).tolist(), std_values.tolist()))
            steps, mean = curves[0]
            has_std = np.array([s in std_at for s in steps.tolist()], bool)   # (steps,): a row may lack a std
            std = np.array([std_at[s] for s in steps[has_std].tolist()])
            ax.fill_between(steps[has_std], mean[has_std] - std, mean[has_std] + std, alpha=0.2,
                            label="± std over evaluation episodes")
    else:
        for s, v in curves:
            ax.plot(s, v, lw=0.6, alpha=0.35, color="tab:blue")
        grid, mean, half, label = mean_ci_band(curves)
        ax.plot(grid, mean, lw=2, color="tab:blue", label=f"mean of {len(curves)} runs")
        ax.fill_between(grid, mean - half, mean + half, alpha=0.25, color="tab:blue", label=label)
    ax.set_xlabel("environment steps" if set(repeats) == {1} else
                  "environment steps (a run's steps × its action_repeat)")
    ax.set_ylabel({"eval_mean": "greedy evaluation return",
                   "eval_success": "greedy success rate"}.get(metric, metric))
    ax.set_title(title or ", ".join(sorted({Path(r).name for r in runs}))[:80])
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    return fig


def plot_runs(runs: Sequence[str | os.PathLike], out: str | os.PathLike, metric: str = "eval_mean",
              title: str | None = None, compare: bool = False) -> Path:
    """Draw the runs (``draw_runs``) and save the figure as a PNG at ``out`` (``save_figure``: atomically,
    so a failed write leaves the old file); -> that path.

    A sweep folder, given alone, is drawn by ``plot_sweep`` instead (and its summary written)."""
    import matplotlib.pyplot as plt

    if any(is_sweep(r) for r in runs):
        if len(runs) != 1:
            raise TinyRLError("a sweep folder is plotted on its own: tinyrl plot SWEEP_DIR")
        return plot_sweep(runs[0], out, metric=metric, title=title)[0]
    out = Path(out)
    if not out.parent.is_dir():
        raise TinyRLError(f"cannot write {out}: the folder {out.parent} does not exist")
    fig = draw_runs(runs, metric, title, compare)
    try:
        return save_figure(fig, out)
    finally:
        plt.close(fig)


def save_figure(fig: Figure, out: str | os.PathLike) -> Path:
    """Save ``fig`` at ``out`` in the format its suffix names (none: ``out``.png); -> the path written.

    The file is replaced atomically (``tinyrl.checkpoint.atomic_write``): a failed write (a full disk)
    leaves the old file whole and no temporary file, and its OSError names ``out``. An extension
    matplotlib cannot write (curve.xyz) is a TinyRLError."""
    out = Path(out)
    if not out.suffix:                      # as matplotlib does for a name without one
        out = out.with_suffix(".png")
    try:
        atomic_write(out, lambda f: fig.savefig(f, format=out.suffix[1:].lower()))
    except ValueError as e:                 # an extension matplotlib cannot write, e.g. curve.xyz
        raise TinyRLError(f"cannot write {out}: {e}") from None
    return out


# ----------------------------------------------------------------------------------------------------
# Sweeps (tinyrl.sweep): every setting's seeds as a mean with its 95 % confidence interval
# ----------------------------------------------------------------------------------------------------
def is_sweep(path: str | os.PathLike) -> bool:
    """True for a sweep folder (it holds sweep.json), False for a run folder."""
    return (Path(path) / "sweep.json").is_file()


def mean_ci_band(curves: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray, str]:
    """Runs on their common step grid (the steps all of them logged), with the band that suits the
    number of runs n at each step: x̄ ± t_{0.975, n−1} · SE below 30 runs, x̄ ± 1.96 SE from 30 on
    (``tinyrl.stats.interval95``); -> steps, mean, half-width (NaN for one run), the band's label."""
    common = sorted(set.intersection(*(set(s.tolist()) for s, _ in curves)))
    if not common:
        raise TinyRLError("the runs share no logged step; were they evaluated at the same interval?")
    grid = np.array(common)
    table = np.stack([v[np.searchsorted(s, grid)] for s, v in curves])     # (runs, steps)
    intervals = [interval95(table[:, j]) for j in range(grid.size)]          # one per step, across runs
    mean = np.array([i.mean for i in intervals])
    half = np.array([i.half_width for i in intervals])
    return grid, mean, half, band_label(len(curves))


def draw_sweep(sweep_dir: str | os.PathLike, metric: str = "eval_mean", baseline: str | os.PathLike | None = None,
               threshold: float | None = None, title: str | None = None) -> Figure:
    """The figure of a sweep, not yet saved: per setting (one colour each) every seed as a thin line and
    their mean as a thick one inside its 95 % band (``mean_ci_band``; the legend says which band); the
    uniform random policy's mean as a dashed line (``baseline``, default SWEEP_DIR/baseline.json if
    there is one) and ``threshold`` as a dotted one. Seeds without an evaluation yet are left out; seeds
    still training are drawn dashed and left out of the mean and band."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sweep_dir = Path(sweep_dir)
    spec = load_sweep(sweep_dir)
    baseline_path = Path(baseline) if baseline else sweep_dir / "baseline.json"
    base = read_baseline(baseline_path) if baseline or baseline_path.is_file() else None
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    fig, ax = plt.subplots(figsize=(7.5, 4.5), dpi=120)
    drawn = 0
    for i, setting in enumerate(spec["settings"]):
        colour = colours[i % len(colours)]
        curves: list = []                        # finished runs make the band; unfinished are only drawn
        partial: list = []
        for r in sweep_runs(sweep_dir, spec):
            if r.setting == setting["name"] and (r.path / "progress.csv").is_file():
                try:
                    curve = read_curve(r.path, metric)
                except TinyRLError:              # no evaluation yet
                    continue
                finished = int(curve[0][-1]) == config_steps(r.path)   # evaluated at its last step
                (curves if finished else partial).append(curve)
        for s, v in partial:
            ax.plot(s, v, lw=0.6, alpha=0.35, color=colour, ls="--")
        if partial:
            ax.plot([], [], lw=0.6, color=colour, ls="--", label=f"{setting['name']}: {len(partial)} unfinished, "
                                                                  "not in the mean")
        if not curves:
            drawn += bool(partial)
            continue
        drawn += 1
        for s, v in curves:
            ax.plot(s, v, lw=0.6, alpha=0.35, color=colour)
        if len(curves) == 1:
            ax.plot(*curves[0], lw=2, color=colour, label=f"{setting['name']}: one seed, no band")
            continue
        grid, mean, half, label = mean_ci_band(curves)
        ax.plot(grid, mean, lw=2, color=colour, label=f"{setting['name']}: mean of {len(curves)} seeds")
        ax.fill_between(grid, mean - half, mean + half, alpha=0.2, color=colour, label=label)
    if not drawn:
        plt.close(fig)
        raise TinyRLError(f"no run of {sweep_dir} has a '{metric}' value yet")
    if base is not None:
        name = base.get("policy", BASELINES["random"])
        ax.axhline(base["mean"], color="0.3", ls="--", lw=1.2, label=f"{name} policy: {base['mean']:.1f}")
    if threshold is not None:
        ax.axhline(threshold, color="0.5", ls=":", lw=1.2, label=f"threshold {threshold:g}")
    ax.set_xlabel("environment steps")
    ax.set_ylabel({"eval_mean": "greedy evaluation return",
                   "eval_success": "greedy success rate"}.get(metric, metric))
    ax.set_title(title or f"{spec['algo']} on {spec['env']}, {len(spec['seeds'])} seeds")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize="small")
    fig.tight_layout()
    return fig


def plot_sweep(sweep_dir: str | os.PathLike, out: str | os.PathLike | None = None, metric: str = "eval_mean",
               baseline: str | os.PathLike | None = None, threshold: float | None = None,
               title: str | None = None) -> tuple[Path, dict, str]:
    """Draw the sweep (``draw_sweep``) to ``out`` (default SWEEP_DIR/curve.png) and write its table,
    SWEEP_DIR/summary.json and summary.md (``tinyrl.sweep.report.write_summary``); -> (png, summary, Markdown)."""
    import matplotlib.pyplot as plt

    fig = draw_sweep(sweep_dir, metric, baseline, threshold, title)
    try:
        out = save_figure(fig, out or Path(sweep_dir) / "curve.png")
    finally:
        plt.close(fig)
    summary, text = write_summary(sweep_dir, threshold=threshold, baseline=baseline, metric=metric)
    return out, summary, text
