"""Sampling and Shrink for the planners.

Kino-RRT* samples only the sampled part ``x1`` (``model.sampled``); Kinodynamic RRT* samples
the full state. Both draw uniformly from the problem's sampling box (position components
default to the domain in `kinorrt.problem.load`), with an optional goal bias that returns the
goal's (sampled part of the) state instead. Shrink works in the sampled subspace: a sample
farther than ``step`` from the nearest node is moved onto the segment towards it, at
distance ``step`` (the paper's Shrink). For full-state samples the same fraction is applied
along the full-state segment, so the non-sampled components are interpolated too.

The two sample spaces (`kinorrt.planners.parts.SampleSpace`): `SubspaceSpace` (Kino-RRT*:
samples of the sampled part, parent edges by PFF steering that fix the new node's free state)
and `FullSpace` (Kinodynamic RRT*: full-state samples, fixed parent edges).
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.errors import UsageError
from kinorrt.steering.protocol import SteerKind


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
        self.width = self.upper - self.lower

    @property
    def dim(self) -> int:
        return int(self.lower.shape[0])

    def sample(self) -> np.ndarray:
        if self.goal_bias > 0.0 and self.rng.random() < self.goal_bias:
            return self.goal.copy()
        return self.lower + self.width * self.rng.random(self.lower.shape[0])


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


class SubspaceSpace:
    """Kino-RRT*: samples ``z`` of the sampled part (``x`` is ``z``); parent edges steer with
    ``parent_kind`` (PFF, "pffs" with a terminal penalty) to z, and the new node's full state
    is the edge's end state."""
    full = False
    free_z = None      # a sample whose positions are known free (InformedSpace), or None

    def __init__(self, sampler: Sampler, sampled, pff_kind: SteerKind):
        self.sampler = sampler
        self.parent_kind = pff_kind
        self.parent_rows = np.asarray(sampled, dtype=np.int64)

    def sample(self):
        z = self.sampler.sample()
        return z, z

    def extend(self, x_near, xr, z_near, zr, step):
        z = shrink(z_near, zr, z_near, zr, step)[1]
        return z, z

    def parent_target(self, x):
        return x

    def node_state(self, x, b, q):
        return b.xf[q]


class FullSpace:
    """Kinodynamic RRT*: full-state samples; fixed parent edges to the sample itself."""
    full = True
    parent_kind = SteerKind.FIXED
    free_z = None

    def __init__(self, sampler: Sampler, sampled, n: int):
        self.sampler = sampler
        self._zsel = _selector(sampled)
        self.parent_rows = np.arange(n)

    def sample(self):
        x = self.sampler.sample()
        return x, x[self._zsel]

    def extend(self, x_near, xr, z_near, zr, step):
        return shrink(x_near, xr, z_near, zr, step)

    def parent_target(self, x):
        return x[self.parent_rows]

    def node_state(self, x, b, q):
        return x


def _selector(sampled):
    """The sampled components as a basic slice (a view, no copy) when they are a prefix."""
    sampled = np.asarray(sampled, dtype=np.int64)
    d = len(sampled)
    return slice(0, d) if np.array_equal(sampled, np.arange(d)) else sampled
