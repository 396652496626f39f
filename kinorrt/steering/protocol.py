"""What a steering route declares, as types: the steering kinds (`SteerKind`), the shared
`Steering` protocol (dimensions, the sampled/free split, the kinds, the control weight R)
that the generated closed form (`kinorrt.steering.model.Model`) and the NLP steering
(`kinorrt.nlp.solver.NlpSteer`) both satisfy, and `ClosedFormSteering`, the batched calls
the planners make on a closed form, and `CompiledSteering`, a closed form whose batch loops
the C kernels can call.

The planners read these attributes directly (no ``getattr``/``hasattr`` probing):
`check_steering` verifies them once, when a planner is made, and raises a typed error naming
what is missing.
"""
from __future__ import annotations

from enum import Enum
from typing import Protocol, runtime_checkable

import numpy as np

from kinorrt.errors import ProblemError


class SteerKind(str, Enum):
    """The two-point boundary conditions of an edge (docs/ARCHITECTURE.md):

    * ``FIXED`` -- fixed final state, free final time;
    * ``PFF`` -- partially free final state: only the sampled part ``x1`` is fixed;
    * ``PFFS`` -- PFF with the terminal penalty ``1/2 x2^T S x2`` on the free part.

    A `str` enum: ``SteerKind.FIXED == "fixed"``, formatted and printed as its value, so it
    is a valid key of the generated functions (``f"{kind}_opt"``) and of JSON files. The
    member order is the tree's kind code (`code`)."""
    FIXED = "fixed"
    PFF = "pff"
    PFFS = "pffs"

    __str__ = str.__str__
    __format__ = str.__format__

    @property
    def code(self) -> int:
        """The int8 code of this kind in the tree arrays."""
        return _CODE[self]

    @classmethod
    def of_code(cls, code: int) -> "SteerKind":
        return _BY_CODE[int(code)]

    @classmethod
    def pff_of(cls, kinds) -> "SteerKind":
        """The PFF kind of a model with these kinds: PFFS when it has a terminal penalty."""
        return cls.PFFS if cls.PFFS in kinds else cls.PFF

    @property
    def target_is_full(self) -> bool:
        """Whether the target of this kind is the full state (else the sampled part)."""
        return self is SteerKind.FIXED


_BY_CODE = tuple(SteerKind)
_CODE = {k: i for i, k in enumerate(_BY_CODE)}
KIND_CODE = _CODE      # SteerKind (or its value) -> tree code, for the hot paths


@runtime_checkable
class Steering(Protocol):
    """Every steering route: the model's dimensions, which state components are sampled
    (``x1``, fixed by PFF steering) and free (``x2``), the kinds it solves, and the
    control weight of the running cost ``tf + int u^T R u dt``."""
    n: int
    m: int
    sampled: np.ndarray
    free: np.ndarray
    kinds: tuple
    R: np.ndarray


@runtime_checkable
class ClosedFormSteering(Steering, Protocol):
    """A closed-form route (the generated `Model`, or a test double): linear dynamics
    ``x' = A x + B u + c`` (``nilpotent`` when A is, then edges are polynomials), batched
    optimal-time steering, steering at given arrival times, and edge evaluation.

    Optional (`CLOSED_FORM_DEFAULTS`; read through `two_sided`, a route without it is not
    refused): ``two_sided`` (default False), True when the route evaluates an edge from both
    ends, ``trajectory_ends(x0, x1, tf, t) -> (x, u, mu)`` (models with unstable modes: the
    edge checks then use it with the edge's final state)."""
    A: np.ndarray
    B: np.ndarray
    c: np.ndarray
    nilpotent: bool

    def steer(self, kind: str, x0, target): ...

    def cost_at(self, kind: str, x0, target, tf): ...

    def trajectory(self, x0, lam, tf: float, t, x1=None) -> tuple[np.ndarray, np.ndarray]: ...

    def poly(self, x0, lam, tf: float) -> tuple[np.ndarray, np.ndarray]: ...


@runtime_checkable
class CompiledSteering(ClosedFormSteering, Protocol):
    """A closed form with compiled batch loops (the generated `Model` on its ctypes backend,
    or a route that hands on some of them): ``batch_function(name)`` is the address and
    output widths of ``kr_batch_<name>``, or None when that loop is not compiled;
    ``manifest["functions"][name]`` its signature. The C kernels (`kinorrt.kernels`,
    `kinorrt.planners.kernels`) run only on such a route."""
    manifest: dict
    poly_degrees: tuple

    def batch_function(self, name: str) -> tuple[int, list[int]] | None: ...


_STEERING_FIELDS = ("n", "m", "sampled", "free", "kinds", "R")
_CLOSED_FORM_FIELDS = _STEERING_FIELDS + ("A", "B", "c", "nilpotent", "steer", "cost_at",
                                          "trajectory", "poly")


CLOSED_FORM_DEFAULTS = {"two_sided": False}   # optional fields and the value of a route without


def two_sided(model) -> bool:
    """Whether a `ClosedFormSteering` evaluates edges from both ends (its ``two_sided``;
    False for a route that does not declare it)."""
    return bool(getattr(model, "two_sided", CLOSED_FORM_DEFAULTS["two_sided"]))


def check_steering(model, closed_form: bool = True, what: str = "model") -> None:
    """Raise a `ProblemError` naming the attributes ``model`` lacks to be a
    `ClosedFormSteering` (``closed_form``) or a `Steering` (a two-sided route without
    ``trajectory_ends`` too)."""
    need = _CLOSED_FORM_FIELDS if closed_form else _STEERING_FIELDS
    missing = [k for k in need if not hasattr(model, k)]
    if missing:
        proto = "ClosedFormSteering" if closed_form else "Steering"
        raise ProblemError(what, f"expected a {proto} (kinorrt.steering.protocol) with "
                                 f"{', '.join(need)}; {type(model).__name__} lacks "
                                 f"{', '.join(missing)}")
    if closed_form and two_sided(model) and not callable(getattr(model, "trajectory_ends", None)):
        raise ProblemError(f"{what}.two_sided", f"{type(model).__name__} declares two_sided "
                                                "= True: expected a method trajectory_ends(x0, "
                                                "x1, tf, t) -> (x, u, mu)")


def same_split(a: Steering, b: Steering) -> bool:
    """Whether two routes describe the same system: n, m, sampled and free components."""
    return (a.n, a.m) == (b.n, b.m) and list(a.sampled) == list(b.sampled) and \
        list(a.free) == list(b.free)
