"""The certified tf search below the graded switch time t_s (models with unstable modes) and
its safety net, in Python; the same steps as the generated C (codegen/walk_small.py).

Below t_s (`kinorrt.codegen.graded`, "The search") the scaled frame's rows hold W = Gs_r^-1
as dense numbers in mixed coordinates, whose rounding costs eps |W| |a|^2 with cond W ~ t^-6
on the cart-pole: a row's J there can be far from the cost (pair 5165 of the cart-pole's
nearby pff sweep: 1.6e13 at t = 1.3e-3 where the cost is 6.8e12). So below t_s (the
manifest's ``t_graded``):

- an exact probe's J and dJ/dt (the incumbent, the polish's secant) come from the graded
  closed form ``<kind>_cost`` (cost and dcost; 1e-8 relative there, tests/codegen/
  test_small_tf.py), the row only supplies the bounds' data;
- a table anchor below t_s (artifacts with ``tab_graded``) takes J and dJ/dt from the graded
  closed form too, its row (tabulated at generation time by the same float blocks as the
  probe's, codegen/walk_frame.rows_table) supplying the bounds' other data: as sound as the
  exact probe at that time, without the row's evaluation. The prescan takes no grid time
  below t_s (its J is a row's); artifacts without ``tab_graded`` take no table time there.

The safety net: a candidate whose final ``<kind>_cost`` differs from the search's incumbent J
(the best probed cost) by more than ``net_rel`` (1e-6) relative is not certified (NaN cost,
as at the probe limit): an incumbent that is not a true cost is never returned as certified.
"""
from __future__ import annotations

import math


def t_graded(p: dict) -> float:
    """The time below which the probe's J comes from the graded closed form (0: nowhere)."""
    return float(p.get("t_graded", 0.0))


def graded_data(d: tuple, t: float, tg: float, cost) -> tuple:
    """The frame probe's data d (J, dJ/dt, ...) with J and dJ/dt from cost(t) -> (J, dJ/dt)
    below tg (NaN: not evaluable, J = inf)."""
    if not (t < tg) or cost is None:
        return d
    J, g = cost(t)
    return (J if J == J else math.inf, g) + tuple(d[2:])


def snap_floor(p: dict, graded: bool) -> float:
    """The grid times a table anchor may take are those >= this: 0 when the artifact's table
    anchors take the graded J below t_s (``tab_graded``) and the graded cost is at hand, else
    t_s."""
    return 0.0 if graded and p.get("tab_graded") else t_graded(p)


def snap_ok(tab, j: int, tg: float) -> int:
    """A table index the search may take (j, or -1 below t_s)."""
    return j if j >= 0 and not (tab.grid[j] < tg) else -1


def net_ok(final: float, incumbent: float, p: dict) -> bool:
    """The safety net: the final cost agrees with the incumbent to net_rel relative (True
    without net_rel: artifacts before it)."""
    rel = p.get("net_rel")
    if rel is None:
        return True
    return bool(abs(final - incumbent) <= rel * abs(incumbent))
