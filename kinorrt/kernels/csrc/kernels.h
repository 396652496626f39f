/* The C boundary of kinorrt's kernels: every struct, constant, count and exported function
 * that Python (kinorrt/kernels/layout.py, through ctypes) sees. The unit is this header
 * followed by edge.c, cert.c, exact.c, choose.c, rewire.c, scan.c, grid.c, step.c and layout.c
 * (kinorrt/kernels/build.py), each of which includes only this header. The library's
 * kr_layout (layout.c) reports sizeof / offsetof of every field below and the value of
 * every constant, and Python refuses a library whose layout differs from its declarations
 * (the numpy paths run instead). All matrices are row-major doubles.
 *
 * kr_edge: the certified fast path of EdgeChecker.poly_valid for one polynomial edge (edge.c).
 * kr_cert: CertifiedSampling.valid (kinorrt/world/linear.py) for one edge of a model whose A
 *   is not nilpotent (cert.c).
 * kr_exact_h / kr_exact_keep / kr_exact_est: ExactCost.h, can_matter_h and estimate
 *   (kinorrt/planners/exact.py) for a batch of edges (exact.c).
 * kr_choose / kr_choose_at: ChooseParent (exact test; delayed: heuristic arrival times),
 *   steering through the model's kr_batch_* and checking edges with kr_edge (choose.c).
 * kr_rewire / kr_rewire_at: Rewire's candidates and their fixed-steering batch (rewire.c).
 * kr_within: NearestIndex's brute-force radius scan (scan.c).
 * kr_grid_build / kr_grid_insert / kr_grid_within / kr_grid_nearest: GridIndex's uniform
 *   grid (grid.c).
 * kr_step_choose / kr_step_run / kr_step_rewire: kino-informed's ChooseParent (grid query, branch and
 *   bound, kr_choose) and Rewire (branch and bound, kr_rewire) over the tree's arrays;
 *   kr_step_grow: the chosen node added to the tree, the grid and the bounds, then
 *   kr_step_rewire (step.c).
 * kr_ktable_bounds / kr_ktable_locate / kr_ktable_certify: the K(t) table search's passes
 *   (kinorrt/steering/ktable.py; ktable.c).
 * Each replaces a numpy path of the same result (tests/kernels/test_kernels.py).
 */
#ifndef KINORRT_KERNELS_H
#define KINORRT_KERNELS_H

#include <math.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>

#define KMAX 16                       /* coefficients per row of an edge (checked by Python) */
#define RMAX 64                       /* bounded rows of an edge */
#define HMAX 64                       /* coefficients of ExactCost's h */
#define BLK 64                        /* edges per block of the vectorised loops */
#define NOUT_MAX 16                   /* outputs of a steering function */
#define CERT_N 16                     /* states, inputs, positions of kr_cert's models */
#define CERT_SPLIT 4                  /* children of a split sample (linear.py's SPLIT) */
#define KT_NMAX 64                    /* entries of a K(t) table's z (checked by Python) */
#define KT_CMAX 4096                  /* cells of a K(t) table (checked by Python) */
#define KT_STACK 256                  /* pieces pending in one cell's branch and bound */
#define KT_DMAX 64                    /* a K(t) table's degree + 1 (checked by Python) */

/* the model's generated kr_batch_<name>(K, inputs, outputs); nonzero on failure */
typedef int (*batch_fn)(long long, const double **, double **);
/* the Python checker's verdict on an edge kr_edge left undecided: 1 valid, 0 not, -1 error */
typedef int (*edge_cb)(long long row, const double *lam, double tf);

/* EdgeChecker.kernel_params (kinorrt/world/geometry.py) for a model's degrees */
typedef struct {
    long long n, m, k1, ku1;          /* states, inputs, coefficients of x(s) and u(s) */
    long long nrows, nurows, d;       /* bounded state rows (positions first), input rows */
    long long ns, nb, np;             /* spheres, boxes, polytopes */
    const long long *rows, *urows;
    const double *lo, *hi, *ulo, *uhi;
    const double *sc, *sr2;           /* (ns, d), (ns,) */
    const double *glo, *ghi, *blo, *bhi, *br;   /* (nb, d) grown boxes, boxes, (nb,) */
    const double *S8, *S8u;           /* (k1, 8 k1), (ku1, 8 ku1) power -> 8 pieces */
    const double *S2;                 /* (2 k1 - 1, 8 (2 k1 - 1)) the same for degree 2k */
    const unsigned char *dom_only;    /* (d,): position row bounded by the domain alone */
    const long long *pstart;          /* (np + 1,): polytope j owns faces pstart[j]..[j+1] */
    const double *pa, *pb;            /* (faces, d) unit normals, (faces,): a.p < b inside */
    const double *plo, *phi;          /* (np, d) the polytopes' bounding boxes */
} EdgeParams;

/* CertifiedSampling.kernel_params (kinorrt/world/linear.py): the model's constants, the
 * twin's limits and the checker's world and bounds (EdgeChecker.sample_params: bounds with
 * their tolerance, obstacles as World._hits tests them) */
typedef struct {
    long long n, m, d, ns, nb, np, nurows;   /* states, inputs, positions, obstacles, inputs
                                                with a finite bound */
    long long coarse, levels, max_samples, taylor;
    double hrho, rate, traj_growth;          /* rate: the largest unstable rate of A */
    double anchor_log;                       /* ln of the growth from a two-sided anchor */
    double h, dmu, dpos, tol;                /* |Hb|_2, max D_ii (costate, positions) */
    const long long *pos, *urows, *pstart;   /* (d,), (nurows,), (np + 1,) */
    const double *A, *B, *c, *AT;            /* (n, n), (n, m), (n,), A^T */
    const double *Hc;                        /* (2n+1, 2n+1): [x; mu; 1]' = Hc [x; mu; 1] */
    const double *URB;                       /* (m, n): u = URB mu */
    const double *dinv, *dx, *urow;          /* (2n,) 1 / D_ii, (n,) D_ii, (m,) */
    const double *lower, *upper, *dlo, *dhi; /* (d,) the domain, and with its tolerance */
    const double *slo, *shi;                 /* (n,) state bounds, NULL: none */
    const double *ulo, *uhi;                 /* (nurows,) */
    const double *sc, *sr;                   /* (ns, d), (ns,) spheres */
    const double *blo, *bhi, *br;            /* (nb, d) boxes, (nb,) rounding radii */
    const double *pa, *pb;                   /* (faces, d), (faces,): a.p < b inside */
} CertParams;

/* ExactCost.kernel_params (kinorrt/planners/exact.py). h is stored by columns:
 * h[m * K + k] is coefficient m of edge k (as ExactCost.h). */
typedef struct {
    long long n, r, E, N, b2, pieces, grid;
    const double *M;      /* (n, E r): x0 -> W */
    const double *T;      /* (r, E r): target -> W */
    const double *cst;    /* (E r,) */
    const double *bern1;  /* (N + 1, N + 1): P -> Bernstein on [0, 1] */
    const double *bern;   /* (pieces (N + 1), N + 1): P -> Bernstein on the pieces */
    const double *vgrid;  /* (grid, N + 1): h -> c at the GRID times */
    long long ncoarse, reach;
    const long long *coarse;  /* the GRID indices tried first, ascending */
} ExactParams;

/* one ChooseParent or Rewire kernel: its exact test, edge check and steering function */
typedef struct {
    const ExactParams *ex;         /* NULL for the delayed variants */
    const EdgeParams *ep;          /* NULL for Rewire */
    batch_fn steer, poly;
    edge_cb undecided;
    long long n, tw, nout;         /* states, target width, steering outputs */
    const long long *widths;       /* widths of the steering outputs: tf, cost, running,
                                      penalty, lam (n), xf (n), ... (<kind>_opt) or cost,
                                      running, penalty, lam, xf, ... (<kind>_cost) */
    long long at;                  /* 1: steer is <kind>_cost, at given arrival times */
} ChooseParams;

/* one chosen edge: tf, cost, running, penalty, lam (n), xf (n) */
#define ROW_WIDTH(n) (4 + 2 * (n))

/* kr_edge's verdicts */
enum { KR_OBSTACLE = 0, KR_VALID = 1, KR_DOMAIN = 2, KR_STATE = 3, KR_INPUT = 4,
       KR_UNRESOLVED = 5, KR_UNEVALUABLE = 6 };

/* the counts kr_choose* and kr_rewire* add to: steer calls, candidates steered, edges
 * checked, rejected by kr_edge's obstacle test, rejected by the callback, checks kr_edge
 * decided, pruned by the exact test, rejected by kr_edge for the domain, a state bound, an
 * input bound, candidates with a NaN cost (never accepted); C_N of them */
enum { C_STEER, C_CAND, C_CHECK, C_REJ_KERNEL, C_REJ_CB, C_KERNEL, C_PRUNED, C_REJ_DOMAIN,
       C_REJ_STATE, C_REJ_INPUT, C_NAN, C_N };

/* kr_step_choose's outcomes (step.c) */
enum { STEP_ROOM = 0, STEP_EMPTY = 1, STEP_DOOMED = 2, STEP_SMALL = 3, STEP_NONE = 4,
       STEP_CHOSEN = 5, STEP_SCANNED = 6, STEP_GROWN = 7 };

/* one entry of the layout table: "Struct" -> sizeof, "Struct.field" -> offsetof,
 * "CONSTANT" -> its value; the table ends with a NULL name */
typedef struct {
    const char *name;
    long long value;
} kr_entry;

/* GridIndex's grid (grid.c; kinorrt/world/grid.py sets every field): the points stored by
 * cell (start, sid, sxy), the lists (head, next), the binning (g, nc), the points X (dim,
 * cap), the query point q with its radius r (r2 = r * r), the scores sa, sb (or NULL) and
 * their limit, and the outputs. */
typedef struct {
    long long *start, *sid, *head, *next;
    const long long *nc;
    double *sxy;
    const double *X, *g, *sa, *sb, *q;
    double r, r2, limit;
    long long cap, dim;
    long long *out, *hope, *pos;
    long long nout;
} GridParams;

/* the planner's Tree (kinorrt/planners/tree.py): its node arrays, n = dim states per row
 * (kinorrt.kernels.step.TreeArrays sets every field) */
typedef struct {
    double *states, *lam, *cost, *edge_cost, *tf, *penalty;
    long long *parent, *depth, *first_child, *next_sibling, *prev_sibling;
    signed char *kind;
    unsigned char *optimal;
    long long dim;
} TreeParams;

/* the planner's GoalEdges (kinorrt/planners/goal.py) for kr_step_grow: the goal state and
 * tolerance (n,), its per-node arrays and codes; region: 0 a node needs a goal edge, 1
 * unless it lies in the tolerance box, 2 it lies in the region (decided by the caller);
 * connect: 1 set the node's goal edge (FIXED mode), 0 leave it to the caller
 * (kinorrt.kernels.step.GoalArrays sets every field) */
typedef struct {
    const double *state, *tol;
    double *cost, *pen, *tf, *lam, *xf;
    signed char *kind, *status;
    unsigned char *opt;
    long long region, connect, fixed_code, no_edge, unknown, valid, invalid;
} GoalParams;

/* kr_step_grow's other arguments, for kr_step_run to grow the node it chose in the same
 * call (kinorrt.kernels.step.GrowArrays): the tree, the Rewire kernel, the goal, the lb_go
 * of the waiting samples (gobuf) and of the nodes (go), Rewire's outputs (sel, res with
 * room for cap rows), counts and info (3), node i, the parent kind, insert, small, safety;
 * m: kr_step_grow's result */
typedef struct {
    const TreeParams *tp;
    const ChooseParams *cp;
    const GoalParams *gl;
    const double *gobuf;
    double *go, *res;
    long long *sel, *counts, *info;
    long long i, kind, insert, small, cap, m;
    double safety;
} GrowParams;

/* a K(t) table (kinorrt/steering/ktable.py KTable; kinorrt/kernels/ktable.py sets it) */
typedef struct {
    long long N, M, nc, d, samples, newton, max_evals, exact_z;
    double rnd, hmin, gz, infl;
    const long long *iu0, *iu1, *bad;
    const double *zmap, *T, *Wd, *Sc, *cab, *lo, *hi, *lm, *lh, *edges, *tmax;
    const double *TL, *gsm, *smax, *tm0, *tm1, *zabs, *cabs;
} KtabParams;

const kr_entry *kr_layout(void);
void kr_ktable_bounds(const KtabParams *p, long long K, const double *raw, double *q,
                      double *e, double *lb);
void kr_ktable_locate(const KtabParams *p, long long K, const double *q, const double *e,
                      const double *lb, double *out);
void kr_ktable_certify(const KtabParams *p, long long K, const double *q, const double *e,
                       const double *lb, const double *thr, long long *ok);
int kr_edge(batch_fn poly, const EdgeParams *p, const double *x0, const double *lam,
            double tf);
int kr_cert(batch_fn ends, const CertParams *p, const double *x0, const double *lam,
            const double *x1, double tf, long long *samples);
int kr_exact_h(const ExactParams *p, long long K, const double *x0, long long sx,
               const double *tg, long long st, double *h);
void kr_exact_est(const ExactParams *p, long long K, const double *h, double *est);
void kr_exact_keep(const ExactParams *p, long long K, const double *h, long long Kh,
                   const long long *rows, const double *slack, double safety,
                   unsigned char *keep);
long long kr_choose(const ChooseParams *cp, long long K, const double *x0, const double *tg,
                    const double *c0, long long chunk, double safety, double *out,
                    long long *counts);
long long kr_choose_at(const ChooseParams *cp, long long K, const double *x0, const double *tg,
                       const double *c0, const double *tf, double *out, long long *counts);
long long kr_rewire(const ChooseParams *cp, long long K, const double *x0, const double *start,
                    const double *c0, double ci, long long j, long long small, double safety,
                    const double *goal, long long *sel, double *res, long long cap,
                    long long *counts);
long long kr_rewire_at(const ChooseParams *cp, long long K, const double *x0,
                       const double *start, const double *c0, double ci, long long j,
                       const double *dist, double speed, double min_tf, const double *goal,
                       double goal_dist, long long *sel, double *res, long long cap,
                       double *tf_out, long long *counts);
long long kr_within(const double *X, long long cap, long long dim, long long lo, long long hi,
                    const double *q, double r2, long long *out);
long long kr_grid_build(GridParams *gp, long long n, long long *tmp);
long long kr_grid_insert(GridParams *gp, long long lo, long long hi);
long long kr_grid_within(const GridParams *gp);
long long kr_grid_nearest(const GridParams *gp, double *d2_out);
long long kr_step_choose(const GridParams *gp, const ChooseParams *cp, const double *states,
                         const double *cost, long long small, long long chunk, double safety,
                         const long long *sel, double step, double *out, long long *counts,
                         long long *info);
long long kr_step_run(GridParams *gp, const ChooseParams *cp, const double *states,
                      const double *cost, long long small, long long chunk, double safety,
                      const long long *sel, double step, double *out, long long *counts,
                      const double *Z, const double *lb, long long next, long long end,
                      double best, long long limit, long long *info, GrowParams *gw);
long long kr_step_rewire(const ChooseParams *cp, long long K, const long long *ids,
                         const double *states, const double *cost, const double *go,
                         double best, long long i, double ci, long long j, long long small,
                         double safety, const double *goal, long long *sel, double *res,
                         long long cap, long long *counts, long long *info);
long long kr_step_grow(const TreeParams *tp, GridParams *gp, const ChooseParams *cp,
                       const GoalParams *gl, const double *edge, long long i, long long j,
                       long long kind, double go_i, double *go, long long insert, long long K,
                       double best, long long small, double safety, long long *sel,
                       double *res, long long cap, long long *counts, long long *info);

#endif
