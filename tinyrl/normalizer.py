"""Running per-dimension input normalisation, as in Hindsight Experience Replay.

Goal-conditioned networks see inputs whose dimensions differ by orders of magnitude (joint angles in
radians, gripper positions in metres, velocities); a running mean and standard deviation per dimension
bring them to a common scale. Andrychowicz et al., 2017, "Hindsight Experience Replay",
arXiv:1707.01495, appendix A (experiment details): inputs are normalised with running statistics and
then clipped to [−5, 5]. The reference code, openai/baselines, keeps the statistics in
``baselines/her/normalizer.py`` and sets, in ``baselines/her/experiment/config.py``, ``clip_obs`` = 200
(raw observations and goals are clipped to ±200 before anything else), ``norm_eps`` = 0.01 and
``norm_clip`` = 5; this class uses the same three defaults.

For each dimension j, over every row x fed to ``update`` (after the first clip):

    sum_j   = Σ x_j               sumsq_j = Σ x_j²               count = number of rows
    μ_j     = sum_j / count
    σ_j     = sqrt(max(ε², sumsq_j / count − μ_j²))              (the population std, floored at ε)
    x̂_j     = clip((clip(x_j, ±clip_obs) − μ_j) / σ_j, −clip, clip)

Why the two clips and the floor:
- ``clip_obs`` (200) keeps a single wild reading (a simulator glitch) from dragging μ and σ for the
  rest of training.
- the floor ε (0.01) stops a dimension that never moves (a fixed joint; the goal's z in FetchReach's
  early episodes) from being divided by ~0 and blown up to huge values.
- ``clip`` (5) bounds what the network sees, so early statistics from few samples cannot produce inputs
  far outside the range the weights were initialised for.

The sums are kept in float64: sumsq / count − μ² subtracts two nearly equal numbers when |μ| ≫ σ, and
float32 would lose σ entirely there. With inputs clipped to ±200, float64 keeps σ accurate far below ε.
"""

from __future__ import annotations

import numpy as np


class Normalizer:
    """Running mean/std over inputs of size ``dim``; ``normalizer(x)`` maps (..., dim) -> float32 (..., dim).

    dim       int    size of one input row
    clip      float  normalised inputs are clipped to [−clip, clip]           (HER: 5)
    eps       float  floor ε on the standard deviation                        (HER: 0.01)
    clip_obs  float  raw inputs are clipped to [−clip_obs, clip_obs] before anything else (HER: 200)

    State: ``sum`` (dim,) float64, ``sumsq`` (dim,) float64, ``count`` (int). ``update`` also refreshes a
    float32 copy of μ and of 1/σ, so ``__call__`` (on the hot path: 2 × 256 rows per gradient step)
    costs a clip, a subtract, a multiply and a clip, with no float64 work.
    """

    def __init__(self, dim: int, clip: float = 5.0, eps: float = 1e-2, clip_obs: float = 200.0) -> None:
        if int(dim) <= 0:
            raise ValueError(f"normalizer: dim must be a positive input size, got {dim}")
        if not (clip > 0 and eps > 0 and clip_obs > 0):
            raise ValueError(f"normalizer: clip, eps and clip_obs must be positive, got clip={clip}, "
                             f"eps={eps}, clip_obs={clip_obs}")
        self.dim, self.clip, self.eps, self.clip_obs = int(dim), float(clip), float(eps), float(clip_obs)
        self.sum = np.zeros(self.dim, np.float64)
        self.sumsq = np.zeros(self.dim, np.float64)
        self.count = 0
        self._refresh()

    @property
    def mean(self) -> np.ndarray:
        """μ = sum / count, (dim,) float64; zeros before any update."""
        if self.count == 0:
            return np.zeros(self.dim)
        return self.sum / self.count

    @property
    def std(self) -> np.ndarray:
        """σ = sqrt(max(ε², sumsq / count − μ²)), (dim,) float64; ones before any update."""
        if self.count == 0:
            return np.ones(self.dim)
        mean = self.sum / self.count
        # σ² = E[x²] − E[x]², floored at ε² (a constant dimension gives 0, or a tiny negative by rounding)
        return np.sqrt(np.maximum(self.eps ** 2, self.sumsq / self.count - mean ** 2))

    def _refresh(self) -> None:
        """Cache μ and 1/σ in float32 for ``__call__``; called after every change to the sums."""
        self._mean32 = self.mean.astype(np.float32)            # (dim,)
        self._inv_std32 = (1.0 / self.std).astype(np.float32)  # (dim,)

    def _check(self, x, what: str) -> np.ndarray:
        x = np.asarray(x)
        if x.ndim == 0 or x.shape[-1] != self.dim:
            raise ValueError(f"normalizer {what}: input has shape {x.shape}, expected (..., {self.dim}) "
                             f"(the last axis is the input size)")
        return x

    def update(self, x) -> None:
        """Add rows to the running sums. x: (N, dim) or one row (dim,). NaN/inf are rejected, not stored."""
        x = self._check(x, "update")
        if x.ndim > 2:
            raise ValueError(f"normalizer update: input has shape {x.shape}, expected (N, {self.dim}) "
                             f"or ({self.dim},)")
        if not np.all(np.isfinite(x)):
            raise ValueError("normalizer update: input contains NaN or inf; one bad row would poison μ and "
                             "σ for the rest of training")
        rows = np.clip(x.reshape(-1, self.dim).astype(np.float64), -self.clip_obs, self.clip_obs)  # (N, dim)
        # sum_j += Σ_n x_nj,  sumsq_j += Σ_n x_nj²                 (N, dim) -> (dim,)
        self.sum += rows.sum(axis=0)
        self.sumsq += np.square(rows).sum(axis=0)
        self.count += rows.shape[0]
        self._refresh()

    def __call__(self, x) -> np.ndarray:
        """x̂ = clip((clip(x, ±clip_obs) − μ) / σ, −clip, clip); (..., dim) -> float32 (..., dim).

        The input is never modified: the first clip makes the copy the other steps work in."""
        x = self._check(x, "input")
        out = np.clip(np.asarray(x, np.float32), -self.clip_obs, self.clip_obs)   # new array, float32
        out -= self._mean32                                    # (..., dim) − (dim,): broadcast over rows
        out *= self._inv_std32
        np.clip(out, -self.clip, self.clip, out=out)
        return out

    def state_dict(self) -> dict:
        return {"sum": self.sum.copy(), "sumsq": self.sumsq.copy(), "count": np.array(self.count)}

    def load_state_dict(self, state: dict) -> None:
        missing = [k for k in ("sum", "sumsq", "count") if k not in state]
        if missing:
            raise ValueError(f"normalizer state is missing {missing}; it has {sorted(state)}")
        for key in ("sum", "sumsq"):
            if np.shape(state[key]) != (self.dim,):
                raise ValueError(f"normalizer state: {key} has shape {np.shape(state[key])}, expected "
                                 f"({self.dim},); it was saved for inputs of another size")
        if np.shape(state["count"]) != () or int(state["count"]) < 0:
            raise ValueError(f"normalizer state: count must be a non-negative scalar, got {state['count']!r}")
        self.sum = np.array(state["sum"], np.float64)
        self.sumsq = np.array(state["sumsq"], np.float64)
        self.count = int(state["count"])
        self._refresh()
