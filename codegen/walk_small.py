"""C of the certified tf search below the graded switch time t_s and of its safety net (the
twin and the method: `kinorrt.steering.walk_small`).

Below t_s (``t_graded``, models with unstable modes: `kinorrt.codegen.graded`, "The search")
an exact probe's J and dJ/dt come from ``<kind>_cost`` (the graded closed form), not from the
scaled frame's row; so do a table anchor's (``tab_graded``: its row is the probe's blocks
tabulated in float, codegen/walk_frame.rows_table, and supplies only the bounds' other data,
as the probe's row does). The prescan takes no grid time below t_s (its J is a row's). The
safety net:
a candidate whose final ``<kind>_cost`` differs from the incumbent (the best probed J) by more
than NET_REL relative is not certified (NaN cost, as at the probe limit).
"""
from __future__ import annotations


def _c_double(v: float) -> str:
    """A finite positive C double literal (repr: the shortest that round-trips; walk_c's
    _c_double is not imported, walk_c imports this module)."""
    v = float(v)
    assert v > 0 and v < float("inf"), v
    return repr(v)

NET_REL = 1e-6     # the safety net's relative tolerance between the final cost and the incumbent


def parameters(params: dict, t_s: float | None) -> dict:
    """The search parameters with the net (certified searches) and, below t_s (None: the
    graded path is not switched), the graded probe."""
    if params.get("method") != "certified":
        return params
    params["net_rel"] = NET_REL
    if t_s is not None and "frame" in params:
        params["t_graded"] = float(t_s)
        params["tab_graded"] = True
    return params


def decl_c(k: str) -> str:
    """The incumbent the batch compares with (set at the end of ``kr_<k>_walk``)."""
    return f"static casadi_real kr_{k}_inc;   /* the incumbent J (the safety net) */\n"


def set_c(k: str) -> str:
    return f"  kr_{k}_inc = s->best;\n"


def net_c(k: str, p: dict) -> str:
    """In ``kr_batch_<k>_opt``, after the final cost call (res[1]: the cost)."""
    if "net_rel" not in p:
        return ""
    return (f"    if (!(fabs(*res[1] - kr_{k}_inc) <= {_c_double(p['net_rel'])} * "
            f"fabs(kr_{k}_inc))) kr_{k}_uncertified = 1;   /* the safety net */\n")


def graded_c(k: str, p: dict, cs: list) -> str:
    """``kr_<k>_graded(s, t, jg)``: below t_s, J and dJ/dt from ``<k>_cost`` into jg and jg
    returned (else NULL), for the exact probe and the table anchor (after the state's type)."""
    if "t_graded" not in p:
        return ""
    return f"""
/* below t_s: J, dJ/dt from the graded closed form {k}_cost (codegen/walk_small.py) */
static const casadi_real* kr_{k}_graded(kr_{k}_state* s, casadi_real t, casadi_real* jg) {{
  const casadi_real* ca[{cs[0] + 1}]; casadi_real* cr[{max(cs[1], 6) + 1}]; int i;
  if (!(t < {_c_double(p["t_graded"])})) return 0;
  for (i = 0; i < {cs[0] + 1}; ++i) ca[i] = 0;
  for (i = 0; i < {max(cs[1], 6) + 1}; ++i) cr[i] = 0;
  ca[0] = s->x0; ca[1] = s->xt; ca[2] = &t; cr[0] = jg; cr[5] = jg + 1;
  if ({k}_cost(ca, cr, kr_{k}_iw, kr_{k}_w, 0)) jg[0] = NAN;
  return jg;
}}
"""


def anchor_c(k: str, p: dict, t: str) -> str:
    """The jp argument of ``kr_<k>_from_row`` for an anchor at time t (an exact probe's, or
    with ``tab_graded`` a table anchor's): kr_<k>_graded's, NULL without t_s; needs a local
    casadi_real jg[2]."""
    if "t_graded" not in p:
        return "0"
    return f"kr_{k}_graded(s, {t}, jg)"


def snap_c(k: str, p: dict) -> str:
    """In ``kr_<k>_snap``, before its return of j: no grid time below t_s (without
    ``tab_graded``)."""
    if "t_graded" not in p or p.get("tab_graded"):
        return ""
    return f"  if (kr_{k}_tg[j] < {_c_double(p['t_graded'])}) return -1;\n"


def prescan_c(k: str, p: dict) -> str:
    """First in the prescan's loop: no grid time below t_s."""
    if "t_graded" not in p:
        return ""
    return f"    if (kr_{k}_tg[j] < {_c_double(p['t_graded'])}) continue;\n"
