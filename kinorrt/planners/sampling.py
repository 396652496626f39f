"""Sampling and Shrink for the planners.

Kino-RRT* samples only the sampled part ``x1`` (``model.sampled``); Kinodynamic RRT* samples
the full state. Both draw uniformly from the problem's sampling box (position components
default to the domain in `kinorrt.problem.load`), with an optional goal bias that returns the
goal's (sampled part of the) state instead. Shrink works in the sampled subspace: a sample
farther than ``step`` from the nearest node is moved onto the segment towards it, at
distance ``step`` (the paper's Shrink). For full-state samples the same fraction is applied
along the full-state segment, so the non-sampled components are interpolated too.
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.errors import UsageError


class Sampler:
    """Uniform (goal-biased) samples from a box, drawn from an injected numpy Generator.

    full: sample every state component (Kinodynamic RRT*), else only ``sampled``.
    One uniform draw per call (plus one for the goal bias when it is positive), so a seed
    fixes the whole sequence."""

    def __init__(self, lower, upper, sampled, goal_state, rng: np.random.Generator,
                 full: bool, goal_bias: float = 0.0):
        lower = np.asarray(lower, dtype=float)
        upper = np.asarray(upper, dtype=float)
        sampled = np.asarray(sampled, dtype=np.int64)
        self.full = bool(full)
        if self.full:
            self.lower, self.upper = lower.copy(), upper.copy()
            self.goal = np.asarray(goal_state, dtype=float).copy()
        else:
            self.lower, self.upper = lower[sampled].copy(), upper[sampled].copy()
            self.goal = np.asarray(goal_state, dtype=float)[sampled].copy()
        if not (np.all(np.isfinite(self.lower)) and np.all(np.isfinite(self.upper))):
            raise UsageError("Sampler", f"expected a finite sampling box, got {self.lower} / "
                                          f"{self.upper}")
        self.rng = rng
        self.goal_bias = float(goal_bias)
        self._width = self.upper - self.lower

    @property
    def dim(self) -> int:
        return int(self.lower.shape[0])

    def sample(self) -> np.ndarray:
        if self.goal_bias > 0.0 and self.rng.random() < self.goal_bias:
            return self.goal.copy()
        return self.lower + self._width * self.rng.random(self.lower.shape[0])


def shrink(x_near, x_rand, sampled_near, sampled_rand, step: float):
    """The paper's Shrink in the sampled subspace.

    Returns (x_new, z_new): ``x_rand`` and its sampled part when the sampled-subspace
    distance is at most ``step``, else the point at distance ``step`` from ``x_near``
    towards ``x_rand`` (the same fraction applied to the full vectors). ``x_near`` /
    ``x_rand`` may be the sampled parts themselves (then x_new is z_new)."""
    d = sampled_rand - sampled_near
    dist = math.sqrt(float(d @ d))
    if dist <= step:
        return x_rand, sampled_rand
    f = step / dist
    z = sampled_near + f * d
    if x_rand is sampled_rand:
        return z, z
    return x_near + f * (x_rand - x_near), z
