"""The cell bound of the certified tf search (`kinorrt.codegen.walk`, stable and oscillating
models with table probes): a lower bound of the cost on a whole span [t_j, t_m] of the
table's time grid from the table data at its upper end t_m, no costate and no exact probe.

The bound
---------
For t in [t_j, t_m] the Gramian is monotone, G(t) <= G(t_m) (its integrand e^{Ar} BRB e^{A^T r}
is positive semi-definite), so G_rr(t)^-1 >= W := G_rr(t_m)^-1 and the energy
E(t) = r(t)^T G_rr(t)^-1 r(t) >= ||r(t)||_W^2 (r: the rows of the table probe, all of them for
the fixed final state, the sampled ones for PFF, whose minimum over the free final state is
this Schur complement; J = t + E). The residual moves with the free response only:
with sigma = t_m - t and v0 = A x0 + c,

    r(t) = r_m + [int_t^{t_m} e^{As} v0 ds]_r = r_m + sigma u + rho,   u = F_r v0,
    rho = F_r int_{-sigma}^0 (e^{A tau} - I) v0 dtau,  |(e^{A tau} - I) v0| <= |tau| N_l(sigma) |A v0|

(F_r: the rows of e^{A t_m}; N_l(h) >= sup_{0 <= tau <= h} ||e^{-A tau}||, the left growth
table), so ||rho||_W <= sigma^2 / 2 s2 N_l(D) |A v0| with s2 = ||W^{1/2} F_r||_2; writing
instead int (e^{As} - e^{A t_m}) v0 ds with ||e^{As}|| <= N_r(t_m) gives s1 N_r(D) in place of
s2 N_l(D), s1 = ||W^{1/2}||_2 N_r(t_m) (N_r: the right growth table). By the triangle
inequality in the W-norm, for every t in the span (D = t_m - t_j):

    J(t) >= t_j + max(0, sqrt(q) - rem)^2,
    q = min_{0 <= sigma <= D} ||r_m + sigma u||_W^2 = min of E + 2 sigma be + sigma^2 ga,
    rem = D^2 / 2 min(s1 N_r(D), s2 N_l(D)) |A v0|,

E = ||r_m||_W^2, be = u^T W r_m, ga = u^T W u: three numbers per grid time (two residuals
and two quadratic forms with the table's F_r, g_r, W_r), the minimum of the quadratic in closed
form. The bound only decreases as the span grows (q, rem and t_j all move one way), so the
longest span a grid time certifies is found by doubling and bisection over j on these three
numbers. s1, s2 are tabulated per grid time (`cell_table`; eigenvalues raised by their
rounding and MARGIN). Rounding: q is lowered by 16 eps (E + 2 D |be| + D^2 |ga|), |A v0| raised
by 1e-14 |A| |v0|, the bound by PROBE_REL relative; E itself carries a table probe's
rounding (eps times the Gramian's scaled condition, within EPS_REL as for the anchors).

The second-order remainder (per kind, `second_pays`: tabulated as "cell_second"). Taylor's
formula with integral remainder, e^{-As} = I - sA + A^2 int_0^s (s - tau) e^{-A tau} dtau, gives
the residual's motion exactly to second order,

    r(t_m - sigma) = r_m + sigma u - sigma^2 / 2 u2 + F_r rho3,   u2 = F_r A v0,
    |rho3| <= sigma^3 / 6 N_l(sigma) |A^2 v0|,

so ||r(t)||_W >= ||r_m + sigma u||_W - sigma^2 / 2 ||u2||_W - sigma^3 / 6 s2 N_l(sigma) |A^2 v0|
and the span's bound may take z = sqrt(q) - D^2 (||u2||_W / 2 + D / 6 s2 N_l(D) |A^2 v0|) where
it is larger. ||u2||_W is one more product with the table's F_r and W_r per grid time, raised
by its rounding: the quadratic form's by 2 (nr + 2) eps sqrt(nr) s1^2 |u2|^2 (|u2|^T |W| |u2| <=
sqrt(nr) lmax(W) |u2|^2 <= sqrt(nr) s1^2 |u2|^2), A v0's by s2 1e-14 |A| |v0|, u2's own by
2 n^1.5 eps s1 |A v0|; |A^2 v0| by 1e-14 |A| |A v0|. Where ||W^(1/2) F_r A|| is a small part of
s2 |A| (clohessy_wiltshire: 0.16; the first-order remainder pays the worst direction of both)
it lets a grid time certify spans twice as long; on spring_mass_2d (0.5) it cost more than
it saved, and is not evaluated there.

It follows the cost: on the tiny-t ramp E ~ |d|^2 / t^3 and one grid time certifies the span
down to where E falls to the threshold (an anchor's dual bound with a fixed costate reaches a
factor 2^(1/3) at most there); where J is a few times the threshold it certifies several
cells of the uniform grid at a time, where the anchors' Taylor reaches are 1-5 cells.

Tables of more than CELL_ROWS rows (`kinorrt.codegen.walk`) carry no cell data: there a
table energy costs more than the anchors it saves. clohessy_wiltshire's fixed final state
(6 rows) has them since the second-order remainder: its anchors per candidate 82 -> 13.

The trim
--------
Each interval taken from the stack is first trimmed at its ends (`kinorrt.steering.cells`,
``kr_trim`` in codegen/walk_cells_c.py, one per generated file over each kind's table struct
``kr_<kind>_ctab``): the lower end tries the span from its cell up to a grid time a step of
cells above (the step doubled after each success; a failure ends that side), the upper end
steps down span by span, each the longest the grid time at its top certifies, until one is
shorter than CELL_RUN cells. What is left is searched by the anchors as before, a trimmed end
(a grid time) being a valid place for a table anchor.
"""
from __future__ import annotations

import math

import numpy as np

from kinorrt.codegen.walk_tables import KMIN, MARGIN

EPS = 2.0 ** -52


def _level(h: float, nt: int) -> int:
    """Smallest k with 2^(k + KMIN) >= h (clamped), as `kinorrt.steering.reach._level`."""
    m, e = math.frexp(h)
    k = (e - 1 if m == 0.5 else e) - KMIN
    return min(max(k, 0), nt - 1)


def _lmax(M: np.ndarray) -> float:
    """An upper bound of the largest eigenvalue of the symmetric M."""
    M = 0.5 * (M + M.T)
    lam = float(np.linalg.eigvalsh(M).max())
    return (max(lam, 0.0) + 4.0 * M.shape[0] * EPS * float(np.abs(M).sum())) * MARGIN


def cell_table(tab: dict, n: int, ntab_r: list) -> list:
    """Per grid time t_m of the table `tab` (`walk_tables.time_grid` with its "rows" and
    "table"), [s1_m, s2_m]: s1_m >= sqrt(lmax(W_m)) N_r(t_m), s2_m >= sqrt(lmax(F_r^T W_m F_r))
    (see the module docstring; om of a span [t_j, t_m] is (t_m - t_j) min(s1_m, s2_m
    N_l(t_m - t_j))); inf where no bound is given."""
    grid, rows = tab["grid"], tab["rows"]
    nr = len(rows)
    T = np.asarray(tab["table"], dtype=float)
    nt = len(ntab_r)
    out = []
    for m in range(len(grid)):
        F = T[m, :nr * n].reshape(nr, n)
        W = T[m, nr * n + nr:].reshape(nr, nr)
        if not (np.isfinite(F).all() and np.isfinite(W).all()):
            out.append([math.inf, math.inf])       # a row that is not evaluable: no bound
            continue
        FWF = F.T @ W @ F
        # its rounding: |F|^T |W| |F| eps (n + nr + 2) as an absolute allowance
        err = (n + nr + 2) * EPS * float((np.abs(F).T @ np.abs(W) @ np.abs(F)).max()) * n
        s1 = math.sqrt(_lmax(W)) * ntab_r[_level(grid[m], nt)] * MARGIN
        s2 = math.sqrt(_lmax(FWF) + err) * MARGIN
        out.append([float(v) if math.isfinite(v) else math.inf for v in (s1, s2)])
    return out


SECOND_RATIO = 0.3       # the second-order remainder where the median of this ratio is below


def second_pays(tab: dict, n: int, A: np.ndarray) -> bool:
    """Whether the second-order remainder is worth its cost (a third table product per
    grid time): the median over the uniform part's grid times (every 10th) of
    ||W^(1/2) F_r A||_2 / (s2 ||A||_2), the sigma^2 coefficient the exact term can gain
    against the first-order one, is below SECOND_RATIO (clohessy_wiltshire: 0.16;
    spring_mass_2d: 0.5, where its cost exceeded its gain). A choice of speed only: the
    bound holds either way."""
    rows, cs = tab["rows"], tab["cells"]
    nr = len(rows)
    T = np.asarray(tab["table"], dtype=float)
    na = float(np.linalg.norm(A, 2))
    ratios = []
    for m in range(tab["j0"], len(tab["grid"]), 10):
        F = T[m, :nr * n].reshape(nr, n)
        W = T[m, nr * n + nr:].reshape(nr, nr)
        if not (np.isfinite(F).all() and np.isfinite(W).all() and math.isfinite(cs[m][1])):
            continue
        lam, V = np.linalg.eigh(0.5 * (W + W.T))
        half = (V * np.sqrt(np.maximum(lam, 0.0))) @ V.T
        ratios.append(float(np.linalg.norm(half @ F @ A, 2)) / (cs[m][1] * na))
    return bool(ratios) and float(np.median(ratios)) < SECOND_RATIO
