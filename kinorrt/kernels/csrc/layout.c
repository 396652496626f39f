#include "kernels.h"

/* ---------------------------------------------------------------- layout table */
/* kr_layout: sizeof and offsetof of every field of kernels.h's structs and the value of its
 * constants and counts, which kinorrt/kernels/build.py compares with the Python declarations
 * (kinorrt/kernels/layout.py) before it uses the library. */
#define SIZE(S) {#S, (long long)sizeof(S)}
#define AT(S, f) {#S "." #f, (long long)offsetof(S, f)}
#define VALUE(c) {#c, (long long)(c)}

static const kr_entry LAYOUT[] = {
    SIZE(EdgeParams), AT(EdgeParams, n), AT(EdgeParams, m), AT(EdgeParams, k1),
    AT(EdgeParams, ku1), AT(EdgeParams, nrows), AT(EdgeParams, nurows), AT(EdgeParams, d),
    AT(EdgeParams, ns), AT(EdgeParams, nb), AT(EdgeParams, np), AT(EdgeParams, rows),
    AT(EdgeParams, urows),
    AT(EdgeParams, lo), AT(EdgeParams, hi), AT(EdgeParams, ulo), AT(EdgeParams, uhi),
    AT(EdgeParams, sc), AT(EdgeParams, sr2), AT(EdgeParams, glo), AT(EdgeParams, ghi),
    AT(EdgeParams, blo), AT(EdgeParams, bhi), AT(EdgeParams, br), AT(EdgeParams, S8),
    AT(EdgeParams, S8u), AT(EdgeParams, S2), AT(EdgeParams, dom_only),
    AT(EdgeParams, pstart), AT(EdgeParams, pa), AT(EdgeParams, pb), AT(EdgeParams, plo),
    AT(EdgeParams, phi),
    SIZE(CertParams), AT(CertParams, n), AT(CertParams, m), AT(CertParams, d),
    AT(CertParams, ns), AT(CertParams, nb), AT(CertParams, np), AT(CertParams, nurows),
    AT(CertParams, coarse), AT(CertParams, levels), AT(CertParams, max_samples),
    AT(CertParams, taylor), AT(CertParams, hrho), AT(CertParams, rate),
    AT(CertParams, traj_growth), AT(CertParams, anchor_log), AT(CertParams, h), AT(CertParams, dmu), AT(CertParams, dpos),
    AT(CertParams, tol), AT(CertParams, pos), AT(CertParams, urows), AT(CertParams, pstart),
    AT(CertParams, A), AT(CertParams, B), AT(CertParams, c), AT(CertParams, AT),
    AT(CertParams, Hc), AT(CertParams, URB), AT(CertParams, dinv), AT(CertParams, dx),
    AT(CertParams, urow), AT(CertParams, lower), AT(CertParams, upper), AT(CertParams, dlo),
    AT(CertParams, dhi), AT(CertParams, slo), AT(CertParams, shi), AT(CertParams, ulo),
    AT(CertParams, uhi), AT(CertParams, sc), AT(CertParams, sr), AT(CertParams, blo),
    AT(CertParams, bhi), AT(CertParams, br), AT(CertParams, pa), AT(CertParams, pb),
    SIZE(ExactParams), AT(ExactParams, n), AT(ExactParams, r), AT(ExactParams, E),
    AT(ExactParams, N), AT(ExactParams, b2), AT(ExactParams, pieces), AT(ExactParams, grid),
    AT(ExactParams, M), AT(ExactParams, T), AT(ExactParams, cst), AT(ExactParams, bern1),
    AT(ExactParams, bern), AT(ExactParams, vgrid), AT(ExactParams, ncoarse),
    AT(ExactParams, reach), AT(ExactParams, coarse),
    SIZE(ChooseParams), AT(ChooseParams, ex), AT(ChooseParams, ep), AT(ChooseParams, steer),
    AT(ChooseParams, poly), AT(ChooseParams, undecided), AT(ChooseParams, n),
    AT(ChooseParams, tw), AT(ChooseParams, nout), AT(ChooseParams, widths),
    AT(ChooseParams, at),
    SIZE(kr_entry), AT(kr_entry, name), AT(kr_entry, value),
    SIZE(GridParams), AT(GridParams, start), AT(GridParams, sid), AT(GridParams, head),
    AT(GridParams, next), AT(GridParams, nc), AT(GridParams, sxy), AT(GridParams, X),
    AT(GridParams, g), AT(GridParams, sa), AT(GridParams, sb), AT(GridParams, q),
    AT(GridParams, r), AT(GridParams, r2), AT(GridParams, limit), AT(GridParams, cap), AT(GridParams, dim), AT(GridParams, out), AT(GridParams, hope), AT(GridParams, pos), AT(GridParams, nout),
    SIZE(TreeParams), AT(TreeParams, states), AT(TreeParams, lam), AT(TreeParams, cost),
    AT(TreeParams, edge_cost), AT(TreeParams, tf), AT(TreeParams, penalty),
    AT(TreeParams, parent), AT(TreeParams, depth), AT(TreeParams, first_child),
    AT(TreeParams, next_sibling), AT(TreeParams, prev_sibling), AT(TreeParams, kind),
    AT(TreeParams, optimal), AT(TreeParams, dim),
    SIZE(GoalParams), AT(GoalParams, state), AT(GoalParams, tol), AT(GoalParams, cost),
    AT(GoalParams, pen), AT(GoalParams, tf), AT(GoalParams, lam), AT(GoalParams, xf),
    AT(GoalParams, kind), AT(GoalParams, status), AT(GoalParams, opt),
    AT(GoalParams, region), AT(GoalParams, connect), AT(GoalParams, fixed_code), AT(GoalParams, no_edge),
    AT(GoalParams, unknown), AT(GoalParams, valid), AT(GoalParams, invalid),
    SIZE(GrowParams), AT(GrowParams, tp), AT(GrowParams, cp), AT(GrowParams, gl),
    AT(GrowParams, gobuf), AT(GrowParams, go), AT(GrowParams, res), AT(GrowParams, sel),
    AT(GrowParams, counts), AT(GrowParams, info), AT(GrowParams, i), AT(GrowParams, kind),
    AT(GrowParams, insert), AT(GrowParams, small), AT(GrowParams, cap), AT(GrowParams, m),
    AT(GrowParams, safety),
    VALUE(KMAX), VALUE(RMAX), VALUE(HMAX), VALUE(NOUT_MAX), VALUE(ROW_WIDTH(0)),
    VALUE(CERT_N), VALUE(CERT_SPLIT),
    VALUE(KR_OBSTACLE), VALUE(KR_VALID), VALUE(KR_DOMAIN), VALUE(KR_STATE), VALUE(KR_INPUT),
    VALUE(KR_UNRESOLVED), VALUE(KR_UNEVALUABLE),
    VALUE(C_STEER), VALUE(C_CAND), VALUE(C_CHECK), VALUE(C_REJ_KERNEL), VALUE(C_REJ_CB),
    VALUE(C_KERNEL), VALUE(C_PRUNED), VALUE(C_REJ_DOMAIN), VALUE(C_REJ_STATE),
    VALUE(C_REJ_INPUT), VALUE(C_NAN), VALUE(C_N),
    VALUE(STEP_ROOM), VALUE(STEP_EMPTY), VALUE(STEP_DOOMED), VALUE(STEP_SMALL),
    VALUE(STEP_NONE), VALUE(STEP_CHOSEN), VALUE(STEP_SCANNED), VALUE(STEP_GROWN),
    {NULL, 0}
};

const kr_entry *kr_layout(void) { return LAYOUT; }
