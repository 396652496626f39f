/* Hot loops of the planner in C (loaded by kinorrt/kernels.py through ctypes).
 *
 * kr_edge: the certified fast path of EdgeChecker.poly_valid for one polynomial edge. It
 *   calls the model's generated kr_batch_poly, scales the coefficients to tau = s / tf,
 *   and decides with 8-piece Bernstein coefficients only: returns 1 (valid: every bounded
 *   row's hull inside its bounds, every obstacle cleared by its hull), 0 (a value of the
 *   curve at tau = j / 8 lies strictly inside an obstacle: a real collision), 2, 3 or 4 (a
 *   value at tau = j / 8 leaves the domain, a state bound or an input bound: the cause
 *   poly_valid records), or -1 (undecided or bad input: the Python checker decides).
 * kr_exact_h / kr_exact_keep / kr_exact_est: ExactCost.h, can_matter_h and estimate
 *   (kinorrt/planner_exact.py) for a batch of edges.
 * kr_choose / kr_choose_at: ChooseParent (exact test; delayed: heuristic arrival times),
 *   steering through the model's kr_batch_* and checking edges with kr_edge.
 * kr_rewire / kr_rewire_at: Rewire's candidates and their fixed-steering batch.
 * kr_within: NearestIndex's brute-force radius scan.
 * Each replaces a numpy path of the same result (kinorrt/kernels.py,
 * kinorrt/planner_kernels.py, tests/test_kernels.py). All matrices are row-major doubles,
 * laid out as the Python side documents.
 */
#include <math.h>
#include <stdlib.h>
#include <string.h>

typedef int (*batch_fn)(long long, const double **, double **);

typedef struct {
    long long n, m, k1, ku1;          /* states, inputs, coefficients of x(s) and u(s) */
    long long nrows, nurows, d;       /* bounded state rows (positions first), input rows */
    long long ns, nb;                 /* spheres, boxes */
    const long long *rows, *urows;
    const double *lo, *hi, *ulo, *uhi;
    const double *sc, *sr2;           /* (ns, d), (ns,) */
    const double *glo, *ghi, *blo, *bhi, *br;   /* (nb, d) grown boxes, boxes, (nb,) */
    const double *S8, *S8u;           /* (k1, 8 k1), (ku1, 8 ku1) power -> 8 pieces */
    const double *S2;                 /* (2 k1 - 1, 8 (2 k1 - 1)) the same for degree 2k */
    const unsigned char *dom_only;    /* (d,): position row bounded by the domain alone */
} EdgeParams;

#define KMAX 16                       /* coefficients per row (checked by the caller) */
#define RMAX 64                       /* bounded rows */

/* hull of row a (k1 coefficients) on 8 pieces: W (8 k1), min, max; 0 if a value is not
 * finite (NaN or infinite: the Python checker raises its error) */
static int hull8(const double *a, const double *S, long long k1, double *W,
                 double *mn, double *mx) {
    long long q, k, w = 8 * k1;
    double lo = INFINITY, hi = -INFINITY, all = 0.0;
    for (q = 0; q < w; q++) {
        double v = 0.0;
        for (k = 0; k < k1; k++) v += a[k] * S[k * w + q];
        W[q] = v;
        all += v - v;                  /* NaN once any v is NaN or infinite */
        if (v < lo) lo = v;
        if (v > hi) hi = v;
    }
    *mn = lo; *mx = hi;
    return all == 0.0;
}

/* whether a value of the row at tau = q / 8 (8-piece coefficients W) lies outside [lo, hi] */
static int leaves(const double *W, long long k1, double lo, double hi) {
    long long q;
    for (q = 0; q <= 8; q++) {
        double v = q < 8 ? W[q * k1] : W[8 * k1 - 1];
        if (v < lo || v > hi) return 1;
    }
    return 0;
}

enum { KR_OBSTACLE = 0, KR_VALID = 1, KR_DOMAIN = 2, KR_STATE = 3, KR_INPUT = 4 };

int kr_edge(batch_fn poly, const EdgeParams *p, const double *x0, const double *lam,
            double tf) {
    double cx[KMAX * RMAX], cu[KMAX * RMAX], A[RMAX][KMAX], W[RMAX][8 * KMAX];
    double hmin[RMAX], hmax[RMAX], pw[KMAX], tfa = tf;
    const double *in[3] = {x0, lam, &tfa};
    double *out[2] = {cx, cu};
    long long n = p->n, k1 = p->k1, d = p->d, r, k, j, q, i;
    if (!(tf >= 0.0 && tf < INFINITY) || k1 > KMAX || p->ku1 > KMAX || p->nrows > RMAX ||
        n * k1 > KMAX * RMAX || p->m * p->ku1 > KMAX * RMAX || p->nurows > RMAX)
        return -1;
    if (poly(1, in, out)) return -1;
    pw[0] = 1.0;
    for (k = 1; k < KMAX; k++) pw[k] = pow(tf, (double)k);
    int bad = 0;
    for (r = 0; r < p->nrows; r++) {                   /* state rows: hull inside bounds */
        for (k = 0; k < k1; k++) A[r][k] = cx[k * n + p->rows[r]] * pw[k];
        if (!hull8(A[r], p->S8, k1, W[r], &hmin[r], &hmax[r])) return -1;
        if (!(p->lo[r] <= hmin[r] && hmax[r] <= p->hi[r])) bad = 1;
    }
    if (bad) {      /* the first row with a value outside (EdgeChecker.poly_valid's cause) */
        for (r = 0; r < p->nrows; r++)
            if (leaves(W[r], k1, p->lo[r], p->hi[r]))
                return r >= d ? KR_STATE : p->dom_only[r] ? KR_DOMAIN : -1;
        return -1;
    }
    if (p->nurows) {                                   /* input rows */
        double Wu[RMAX][8 * KMAX], au[KMAX], a, b;
        for (r = 0; r < p->nurows; r++) {
            for (k = 0; k < p->ku1; k++) au[k] = cu[k * p->m + p->urows[r]] * pw[k];
            if (!hull8(au, p->S8u, p->ku1, Wu[r], &a, &b)) return -1;
            if (!(p->ulo[r] <= a && b <= p->uhi[r])) bad = 1;
        }
        if (bad) {
            for (r = 0; r < p->nurows; r++)
                if (leaves(Wu[r], p->ku1, p->ulo[r], p->uhi[r])) return KR_INPUT;
            return -1;
        }
    }
    int open = 0;
    for (j = 0; j < p->ns; j++) {                      /* spheres */
        const double *c = p->sc + j * d;
        double e = 0.0, r2 = p->sr2[j];
        for (i = 0; i < d; i++) {
            if (c[i] < hmin[i]) e += (hmin[i] - c[i]) * (hmin[i] - c[i]);
            else if (c[i] > hmax[i]) e += (c[i] - hmax[i]) * (c[i] - hmax[i]);
        }
        if (!(e < r2)) continue;                       /* the hull box clears it */
        for (q = 0; q <= 8; q++) {                     /* values at tau = q / 8 */
            double e2 = 0.0;
            for (i = 0; i < d; i++) {
                double v = (q < 8 ? W[i][q * k1] : W[i][8 * k1 - 1]) - c[i];
                e2 += v * v;
            }
            if (e2 < r2) return 0;
        }
        /* f = |p - c|^2 - r^2 in the power basis, then on 8 pieces */
        long long k2 = 2 * k1 - 1, w = 8 * k2;
        double f[2 * KMAX], fmin = INFINITY, endmin = INFINITY;
        for (k = 0; k < k2; k++) f[k] = 0.0;
        for (i = 0; i < d; i++) {
            double pc[KMAX];
            for (k = 0; k < k1; k++) pc[k] = A[i][k];
            pc[0] -= c[i];
            for (k = 0; k < k1; k++)
                for (q = 0; q < k1; q++) f[k + q] += pc[k] * pc[q];
        }
        f[0] -= r2;
        for (q = 0; q < w; q++) {
            double v = 0.0;
            for (k = 0; k < k2; k++) v += f[k] * p->S2[k * w + q];
            if (v < fmin) fmin = v;
            if ((q % k2 == 0 || q == w - 1) && v < endmin) endmin = v;
        }
        if (endmin < 0.0) return 0;
        if (!(fmin >= 0.0)) open = 1;
    }
    for (j = 0; j < p->nb; j++) {                      /* boxes */
        const double *gl = p->glo + j * d, *gh = p->ghi + j * d;
        const double *bl = p->blo + j * d, *bh = p->bhi + j * d;
        int ov = 1;
        for (i = 0; i < d; i++)
            if (!(hmax[i] > gl[i] && hmin[i] < gh[i])) { ov = 0; break; }
        if (!ov) continue;
        for (q = 0; q <= 8; q++) {                     /* values at tau = q / 8 */
            double d2 = 0.0, gmax = -INFINITY;
            for (i = 0; i < d; i++) {
                double x = q < 8 ? W[i][q * k1] : W[i][8 * k1 - 1];
                double g = bl[i] - x > x - bh[i] ? bl[i] - x : x - bh[i];
                if (g > 0.0) d2 += g * g;
                if (g > gmax) gmax = g;
            }
            if ((d2 > 0.0 ? sqrt(d2) : gmax) < p->br[j]) return 0;
        }
        for (q = 0; q < 8 && !open; q++) {             /* piece hulls against the grown box */
            int hit = 1;
            for (i = 0; i < d; i++) {
                double a = INFINITY, b = -INFINITY;
                for (k = 0; k < k1; k++) {
                    double v = W[i][q * k1 + k];
                    if (v < a) a = v;
                    if (v > b) b = v;
                }
                if (!(b > gl[i] && a < gh[i])) { hit = 0; break; }
            }
            if (hit) open = 1;
        }
    }
    return open ? -1 : 1;
}

/* ---------------------------------------------------------------- exact cost test */
/* h is stored by columns: h[m * K + k] is coefficient m of edge k (as ExactCost.h). Loops run
 * over blocks of BLK edges innermost, so the compiler vectorises them. */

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

#define WMAX 256
#define HMAX 64
#define BLK 64

/* h (N + 1, K) of the edges x0[k * sx] -> tg[k * st] (a stride 0 repeats one row) */
void kr_exact_h(const ExactParams *p, long long K, const double *x0, long long sx,
                const double *tg, long long st, double *h) {
    long long n = p->n, r = p->r, E = p->E, N1 = p->N + 1, er = E * r, k0, kk, a, l, e, f, i, m;
    double (*X)[BLK] = malloc(sizeof(double) * BLK * (size_t)(n + r + er + N1));
    double (*W)[BLK] = X + n + r, (*H)[BLK] = W + er;
    for (k0 = 0; k0 < K; k0 += BLK) {
        long long nb = K - k0 < BLK ? K - k0 : BLK;
        for (kk = 0; kk < nb; kk++) {               /* start and target by columns */
            const double *x = x0 + (k0 + kk) * sx, *t = tg + (k0 + kk) * st;
            for (a = 0; a < n; a++) X[a][kk] = x[a];
            for (a = 0; a < r; a++) X[n + a][kk] = t[a];
        }
        for (l = 0; l < er; l++) {
            double *w = W[l];
            for (kk = 0; kk < nb; kk++) w[kk] = p->cst[l];
            for (a = 0; a < n + r; a++) {
                const double c = a < n ? p->M[a * er + l] : p->T[(a - n) * er + l];
                const double *xa = X[a];
                if (c != 0.0) for (kk = 0; kk < nb; kk++) w[kk] += c * xa[kk];
            }
        }
        for (m = 0; m < N1; m++) for (kk = 0; kk < nb; kk++) H[m][kk] = 0.0;
        for (e = 0; e < E; e++)
            for (f = 0; f < E; f++)
                for (i = 0; i < r; i++) {
                    const double *we = W[e * r + i], *wf = W[f * r + i];
                    double *hm = H[e + f];
                    for (kk = 0; kk < nb; kk++) hm[kk] += we[kk] * wf[kk];
                }
        for (kk = 0; kk < nb; kk++) H[p->b2 + 1][kk] += 1.0;
        for (m = 0; m < N1; m++)
            for (kk = 0; kk < nb; kk++) h[m * K + k0 + kk] = H[m][kk];
    }
    free(X);
}

/* est[k]: the least value of c at the coarse GRID times of edge k and at the GRID times
 * within `reach` indices of the best of them */
void kr_exact_est(const ExactParams *p, long long K, const double *h, double *est) {
    long long N1 = p->N + 1, k0, kk, g, m, c, d;
    for (k0 = 0; k0 < K; k0 += BLK) {
        long long nb = K - k0 < BLK ? K - k0 : BLK, arg[BLK];
        double best[BLK], acc[BLK];
        for (kk = 0; kk < nb; kk++) { best[kk] = INFINITY; arg[kk] = p->coarse[0]; }
        for (c = 0; c < p->ncoarse; c++) {
            g = p->coarse[c];
            const double *vg = p->vgrid + g * N1;
            for (kk = 0; kk < nb; kk++) acc[kk] = 0.0;
            for (m = 0; m < N1; m++) {
                const double v = vg[m], *hm = h + m * K + k0;
                for (kk = 0; kk < nb; kk++) acc[kk] += v * hm[kk];
            }
            for (kk = 0; kk < nb; kk++)
                if (acc[kk] < best[kk]) { best[kk] = acc[kk]; arg[kk] = g; }
        }
        for (kk = 0; kk < nb; kk++) {
            double b = best[kk];
            for (d = -p->reach; d <= p->reach; d++) {
                g = arg[kk] + d;
                if (g < 0 || g >= p->grid) continue;
                const double *vg = p->vgrid + g * N1;
                double v = 0.0;
                for (m = 0; m < N1; m++) v += vg[m] * h[m * K + k0 + kk];
                if (v < b) b = v;
            }
            est[k0 + kk] = b;
        }
    }
}

/* keep[k] = 1 unless the Bernstein coefficients of P_k on [0, 1], or on every piece, are all
 * >= 0, where P_k(u) = h_k(s u) / s^b2 - s u^b2 at the slack s = slack[k] (1 + safety) +
 * 1e-12. Edge k is column rows[k] of h (Kh columns; rows NULL: column k). */
void kr_exact_keep(const ExactParams *p, long long K, const double *h, long long Kh,
                   const long long *rows, const double *slack, double safety,
                   unsigned char *keep) {
    long long N1 = p->N + 1, b2 = p->b2, k0, kk, m, q, j;
    double P[HMAX][BLK], acc[BLK];
    unsigned char neg[BLK];
    for (k0 = 0; k0 < K; k0 += BLK) {
        long long nb = K - k0 < BLK ? K - k0 : BLK;
        double sv[BLK], pw[BLK];
        for (kk = 0; kk < nb; kk++) {               /* P_m = s^(m - b2) h_m */
            sv[kk] = slack[k0 + kk] * (1.0 + safety) + 1e-12;
            pw[kk] = 1.0;
            neg[kk] = 0;
        }
        for (j = 0; j < b2; j++) for (kk = 0; kk < nb; kk++) pw[kk] *= sv[kk];
        for (kk = 0; kk < nb; kk++) pw[kk] = 1.0 / pw[kk];
        for (m = 0; m < N1; m++) {
            if (rows) for (kk = 0; kk < nb; kk++) P[m][kk] = h[m * Kh + rows[k0 + kk]] * pw[kk];
            else for (kk = 0; kk < nb; kk++) P[m][kk] = h[m * Kh + k0 + kk] * pw[kk];
            for (kk = 0; kk < nb; kk++) pw[kk] *= sv[kk];
        }
        for (kk = 0; kk < nb; kk++) P[b2][kk] -= sv[kk];
        for (q = 0; q < N1; q++) {                  /* Bernstein on [0, 1] */
            const double *b = p->bern1 + q * N1;
            for (kk = 0; kk < nb; kk++) acc[kk] = 0.0;
            for (m = 0; m < N1; m++) {
                const double c = b[m];
                for (kk = 0; kk < nb; kk++) acc[kk] += c * P[m][kk];
            }
            for (kk = 0; kk < nb; kk++) neg[kk] |= !(acc[kk] >= 0.0);
        }
        for (kk = 0; kk < nb; kk++) {               /* the others on the pieces */
            if (neg[kk]) {
                int any = 0;
                for (q = 0; q < p->pieces * N1 && !any; q++) {
                    const double *b = p->bern + q * N1;
                    double v = 0.0;
                    for (m = 0; m < N1; m++) v += b[m] * P[m][kk];
                    any = !(v >= 0.0);
                }
                neg[kk] = (unsigned char)any;
            }
            keep[k0 + kk] = neg[kk];
        }
    }
}

/* ---------------------------------------------------------------- ChooseParent */
typedef int (*edge_cb)(long long row, const double *lam, double tf);

/* a < b with NaN above everything (the order of numpy's sort) */
static int before(double a, double b) { return a < b || (b != b && a == a); }

/* entry i before entry j in the order (key, index): numpy's stable sort of 0..k-1 */
static int first(const double *key, long long i, long long j) {
    return before(key[i], key[j]) || (!before(key[j], key[i]) && i < j);
}

/* sort idx[0..k) in the order (key, index) (merge sort; tmp holds k entries) */
static void sort_by_key(long long *idx, long long k, const double *key, long long *tmp) {
    long long w, i;
    for (w = 1; w < k; w *= 2) {
        for (i = 0; i < k; i += 2 * w) {
            long long a = i, am = i + w < k ? i + w : k, b = am, bm = i + 2 * w < k ? i + 2 * w : k,
                      o = i;
            while (a < am && b < bm) tmp[o++] = first(key, idx[b], idx[a]) ? idx[b++] : idx[a++];
            while (a < am) tmp[o++] = idx[a++];
            while (b < bm) tmp[o++] = idx[b++];
        }
        memcpy(idx, tmp, (size_t)k * sizeof(long long));
    }
}

/* bring the m entries of idx[pos..k) first in the order (key, index) to idx[pos..pos+m),
 * in that order (selection: m passes; the rest stays in some order) */
static void select_first(long long *idx, long long pos, long long m, long long k,
                         const double *key) {
    long long i, j;
    for (i = pos; i < pos + m && i < k; i++) {
        long long b = i, t;
        for (j = i + 1; j < k; j++)
            if (first(key, idx[j], idx[b])) b = j;
        t = idx[i]; idx[i] = idx[b]; idx[b] = t;
    }
}

#define SELECT_MAX 24      /* candidates ordered by selection before one full sort */

typedef struct {
    const ExactParams *ex;
    const EdgeParams *ep;
    batch_fn steer, poly;
    edge_cb undecided;
    long long n, tw, nout;
    const long long *widths;       /* widths of the steering outputs: tf, cost, running,
                                      penalty, lam (n), xf (n), ... (<kind>_opt) or cost,
                                      running, penalty, lam, xf, ... (<kind>_cost) */
    long long at;                  /* 1: steer is <kind>_cost, at given arrival times */
} ChooseParams;

/* one chosen edge: tf, cost, running, penalty, lam (n), xf (n) */
#define ROW_WIDTH(n) (4 + 2 * (n))

/* counts: steer calls, candidates steered, edges checked, rejected by the kernel's obstacle
 * test, rejected by the callback, kernel-decided checks, pruned by the exact test */
enum { C_STEER, C_CAND, C_CHECK, C_REJ_KERNEL, C_REJ_CB, C_KERNEL, C_PRUNED, C_REJ_DOMAIN,
       C_REJ_STATE, C_REJ_INPUT, C_N };

/* Steer the candidates rows[0..m) (x0 rows) to tg (at the arrival times tfs[rows] when
 * cp->at); the valid one of least total c0 + cost below *best: its row in x0, its edge
 * (ROW_WIDTH) copied to out, *best set; or -1 (-2 if a called function failed). */
static long long first_valid(const ChooseParams *cp, const long long *rows, long long m,
                             const double *x0, const double *tg, const double *tfs,
                             const double *c0, double *best, double *out, long long *counts) {
    long long n = cp->n, tw = cp->tw, i, q, o, width = 0, found = -1;
    for (o = 0; o < cp->nout; o++) width += cp->widths[o];
    double *xin = malloc(sizeof(double) * (size_t)(m * (n + tw) + m * width + 2 * m));
    long long *ord = malloc(sizeof(long long) * (size_t)(2 * m));
    if (!xin || !ord) { free(xin); free(ord); return -2; }
    double *tin = xin + m * n, *res = tin + m * tw, *tot = res + m * width, *tfin = tot + m;
    const double *in[3] = {xin, tin, tfin};
    double *outs[16];
    long long off = 0;
    for (o = 0; o < cp->nout && o < 16; o++) { outs[o] = res + off; off += m * cp->widths[o]; }
    for (i = 0; i < m; i++) {
        memcpy(xin + i * n, x0 + rows[i] * n, sizeof(double) * (size_t)n);
        memcpy(tin + i * tw, tg, sizeof(double) * (size_t)tw);
        if (cp->at) tfin[i] = tfs[rows[i]];
    }
    counts[C_STEER] += 1;
    counts[C_CAND] += m;
    if (cp->steer(m, in, outs)) { free(xin); free(ord); return -2; }
    const long long a = cp->at ? -1 : 0;        /* outs index of tf (-1: the input) */
    const double *tf = cp->at ? tfin : outs[0], *cost = outs[a + 1], *lam = outs[a + 4];
    for (i = 0; i < m; i++) { tot[i] = c0[rows[i]] + cost[i]; ord[i] = i; }
    sort_by_key(ord, m, tot, ord + m);
    for (i = 0; i < m; i++) {
        q = ord[i];
        if (!(tot[q] < *best)) break;
        const double *l = lam + q * n;
        int ok;
        counts[C_CHECK] += 1;
        ok = kr_edge(cp->poly, cp->ep, x0 + rows[q] * n, l, tf[q]);
        if (ok >= 0) {
            counts[C_KERNEL] += 1;
            if (ok == KR_OBSTACLE) counts[C_REJ_KERNEL] += 1;
            else if (ok == KR_DOMAIN) counts[C_REJ_DOMAIN] += 1;
            else if (ok == KR_STATE) counts[C_REJ_STATE] += 1;
            else if (ok == KR_INPUT) counts[C_REJ_INPUT] += 1;
            ok = ok == KR_VALID;
        } else {
            ok = cp->undecided(rows[q], l, tf[q]);
            if (ok < 0) { free(xin); free(ord); return -2; }
            if (!ok) counts[C_REJ_CB] += 1;
        }
        if (ok) {
            *best = tot[q];
            found = rows[q];
            out[0] = tf[q];
            out[1] = cost[q];
            out[2] = outs[a + 2][q];
            out[3] = outs[a + 3][q];
            memcpy(out + 4, lam + q * n, sizeof(double) * (size_t)n);
            memcpy(out + 4 + n, outs[a + 5] + q * n, sizeof(double) * (size_t)n);
            break;
        }
    }
    free(xin);
    free(ord);
    return found;
}

static int by_index(const void *a, const void *b) {
    long long x = *(const long long *)a, y = *(const long long *)b;
    return (x > y) - (x < y);
}

/* ChooseParent with the exact test (kinorrt.planner_connect._choose_exact): candidates
 * x0 (K, n) to the target tg (tw,), costs-to-come c0; candidates in increasing c0 +
 * estimate steered in batches of chunk, 2 chunk, ... until one is valid; the rest that the
 * exact test lets beat it steered in one more batch. Returns the chosen row (its steering
 * outputs in out, then its total), -1 for none, -2 on a failure of a called function. */
long long kr_choose(const ChooseParams *cp, long long K, const double *x0, const double *tg,
                    const double *c0, long long chunk, double safety, double *out,
                    long long *counts) {
    const ExactParams *ex = cp->ex;
    long long N1 = ex->N + 1, i, pos = 0, size = chunk, found = -1, nr = 0,
              width = ROW_WIDTH(cp->n);
    double *h = malloc(sizeof(double) * (size_t)(K * N1 + 3 * K));
    double *key = h + K * N1, *slack = key + K, *est = slack + K;
    long long *order = malloc(sizeof(long long) * (size_t)(3 * K));
    long long *tmp = order + K, *rest = tmp + K;
    unsigned char *keep = malloc((size_t)K + 1);
    double best = INFINITY;
    kr_exact_h(ex, K, x0, cp->n, tg, 0, h);
    kr_exact_est(ex, K, h, est);
    for (i = 0; i < K; i++) { key[i] = c0[i] + est[i]; order[i] = i; }
    int sorted = 0;                /* only the batches steered need to be in order */
    while (found == -1 && pos < K) {
        long long m = K - pos < size ? K - pos : size;
        if (!sorted && pos + m > SELECT_MAX) {
            sort_by_key(order + pos, K - pos, key, tmp);
            sorted = 1;
        } else if (!sorted) {
            select_first(order, pos, m, K, key);
        }
        found = first_valid(cp, order + pos, m, x0, tg, NULL, c0, &best, out, counts);
        pos += size;
        size *= 2;
    }
    if (found >= 0 && pos < K) {
        for (i = pos; i < K; i++)
            if (c0[order[i]] < best) { rest[nr] = order[i]; slack[nr] = best - c0[order[i]]; nr++; }
        if (nr) {
            long long kept = 0;
            kr_exact_keep(ex, nr, h, K, rest, slack, safety, keep);
            for (i = 0; i < nr; i++) if (keep[i]) rest[kept++] = rest[i];
            counts[C_PRUNED] += nr - kept;
            nr = kept;
        }
        if (nr) {
            double *out2 = malloc(sizeof(double) * (size_t)width), b2 = best;
            long long better;
            qsort(rest, (size_t)nr, sizeof(long long), by_index);   /* rest.sort() */
            better = first_valid(cp, rest, nr, x0, tg, NULL, c0, &b2, out2, counts);
            if (better >= 0) {
                memcpy(out, out2, sizeof(double) * (size_t)width);
                found = better;
                best = b2;
            } else if (better == -2) found = -2;
            free(out2);
        }
    }
    if (found >= 0) out[width] = best;
    free(h);
    free(order);
    free(keep);
    return found;
}

/* ---------------------------------------------------------------- radius query */
/* ids j in [lo, hi) (ascending) with |X[:, j] - q|^2 <= r2; X is (dim, cap) row-major.
 * The squared distance is summed in the order of NearestIndex._d2. Returns the count. */
long long kr_within(const double *X, long long cap, long long dim, long long lo, long long hi,
                    const double *q, double r2, long long *out) {
    long long j0, jj, i, c = 0;
    double d2[BLK];
    for (j0 = lo; j0 < hi; j0 += BLK) {
        long long nb = hi - j0 < BLK ? hi - j0 : BLK;
        const double *x = X + j0, q0 = q[0];
        for (jj = 0; jj < nb; jj++) { double t = x[jj] - q0; d2[jj] = t * t; }
        for (i = 1; i < dim; i++) {
            const double *xi = X + i * cap + j0, qi = q[i];
            for (jj = 0; jj < nb; jj++) { double t = xi[jj] - qi; d2[jj] += t * t; }
        }
        for (jj = 0; jj < nb; jj++) { out[c] = j0 + jj; c += d2[jj] <= r2; }
    }
    return c;
}

/* ---------------------------------------------------------------- Rewire candidates */
/* The rows k of x0 (K, n) with c0[k] > ci and k != j (nodes dearer than the new node);
 * when more than `small` remain, only those whose edge from `start` the exact test lets
 * cost less than c0[k] - ci. Their indices (ascending) go to sel; returns the count and
 * adds the exact test's prunes to *pruned. */
long long kr_rewire_select(const ExactParams *ex, long long K, const double *x0,
                           const double *start, const double *c0, double ci, long long j,
                           long long small, double safety, long long *sel, long long *pruned) {
    long long n = ex->n, m = 0, k, kept = 0, N1 = ex->N + 1;
    for (k = 0; k < K; k++)
        if (c0[k] > ci && k != j) sel[m++] = k;
    if (m <= small) return m;
    double *tg = malloc(sizeof(double) * (size_t)(m * n + m * N1 + m));
    double *h = tg + m * n, *slack = h + m * N1;
    unsigned char *keep = malloc((size_t)m);
    for (k = 0; k < m; k++) {
        memcpy(tg + k * n, x0 + sel[k] * n, sizeof(double) * (size_t)n);
        slack[k] = c0[sel[k]] - ci;
    }
    kr_exact_h(ex, m, start, 0, tg, n, h);
    kr_exact_keep(ex, m, h, m, NULL, slack, safety, keep);
    for (k = 0; k < m; k++) if (keep[k]) sel[kept++] = sel[k];
    *pruned += m - kept;
    free(tg);
    free(keep);
    return kept;
}

/* One fixed-steering batch (cp->steer) from start to the rows sel[0..m) of x0 and, when
 * goal is not NULL, to the goal (the last row), at the arrival times tf when cp->at. Output
 * o of row q goes to res[off_o + q * widths[o]], off_o = cap * (widths[0] + ... +
 * widths[o-1]). Returns m, or -2 if the steering failed. */
static long long rewire_batch(const ChooseParams *cp, const double *x0, const double *start,
                              const long long *sel, long long m, const double *goal,
                              const double *tf, double *res, long long cap,
                              long long *counts) {
    long long n = cp->n, rows = m + (goal != NULL), k, o, off = 0;
    if (!rows) return 0;
    double *xin = malloc(sizeof(double) * (size_t)(2 * rows * n));
    if (!xin) return -2;
    double *tin = xin + rows * n, *outs[16];
    const double *in[3] = {xin, tin, tf};
    for (k = 0; k < rows; k++) {
        memcpy(xin + k * n, start, sizeof(double) * (size_t)n);
        memcpy(tin + k * n, k < m ? x0 + sel[k] * n : goal, sizeof(double) * (size_t)n);
    }
    for (o = 0; o < cp->nout && o < 16; o++) { outs[o] = res + off; off += cap * cp->widths[o]; }
    counts[C_STEER] += 1;
    counts[C_CAND] += rows;
    k = cp->steer(rows, in, outs);
    free(xin);
    return k ? -2 : m;
}

/* Rewire of a new node in one call: the candidates of kr_rewire_select (cp->ex is the
 * fixed-steering ExactParams), then their rewire_batch (fixed_opt) with the goal row last
 * when goal is not NULL, for cap >= K + 1 rows. Returns the number of candidates (their
 * indices in sel), or -2. counts: as kr_choose's. */
long long kr_rewire(const ChooseParams *cp, long long K, const double *x0, const double *start,
                    const double *c0, double ci, long long j, long long small, double safety,
                    const double *goal, long long *sel, double *res, long long cap,
                    long long *counts) {
    long long m = kr_rewire_select(cp->ex, K, x0, start, c0, ci, j, small, safety, sel,
                                   counts + C_PRUNED);
    return rewire_batch(cp, x0, start, sel, m, goal, NULL, res, cap, counts);
}

/* ---------------------------------------------------------------- delayed variants */
/* ChooseParent of the delayed variants: every candidate x0 (K, n) steered to tg at its
 * heuristic arrival time tf[k] (cp->steer is <kind>_cost, cp->at = 1), then checked in
 * increasing c0 + cost until one is valid. Returns its row (edge and total in out, as
 * kr_choose), -1 for none, -2 on a failure. */
long long kr_choose_at(const ChooseParams *cp, long long K, const double *x0, const double *tg,
                       const double *c0, const double *tf, double *out, long long *counts) {
    long long *rows = malloc(sizeof(long long) * (size_t)(K + 1)), i, found;
    double best = INFINITY;
    if (!rows) return -2;
    for (i = 0; i < K; i++) rows[i] = i;
    found = K ? first_valid(cp, rows, K, x0, tg, tf, c0, &best, out, counts) : -1;
    if (found >= 0) out[ROW_WIDTH(cp->n)] = best;
    free(rows);
    return found;
}

/* Rewire of the delayed variants: the rows k of x0 (K, n) with c0[k] > ci and k != j,
 * steered from start at the arrival times max(dist[k] / speed, min_tf) (cp->steer is
 * fixed_cost), and the goal (last row, when goal is not NULL) at max(goal_dist / speed,
 * min_tf). Output o of row q to res[off_o + q * widths[o]] as kr_rewire, the arrival times
 * to tf_out. Returns the number of candidates (indices in sel), or -2. */
long long kr_rewire_at(const ChooseParams *cp, long long K, const double *x0,
                       const double *start, const double *c0, double ci, long long j,
                       const double *dist, double speed, double min_tf, const double *goal,
                       double goal_dist, long long *sel, double *res, long long cap,
                       double *tf_out, long long *counts) {
    long long m = 0, k;
    for (k = 0; k < K; k++)
        if (c0[k] > ci && k != j) sel[m++] = k;
    for (k = 0; k < m + (goal != NULL); k++) {
        double t = (k < m ? dist[sel[k]] : goal_dist) / speed;
        tf_out[k] = (t != t || t > min_tf) ? t : min_tf;    /* np.maximum(t, min_tf) */
    }
    return rewire_batch(cp, x0, start, sel, m, goal, tf_out, res, cap, counts);
}
