/* kr_edge: the certified fast path of EdgeChecker.poly_valid for one polynomial edge. It
 *   calls the model's generated kr_batch_poly, scales the coefficients to tau = s / tf,
 *   and decides with 8-piece Bernstein coefficients only: returns KR_VALID (every bounded
 *   row's hull inside its bounds, every obstacle cleared by its hull; a polytope cleared on
 *   each piece by one face whose coefficients are all >= 0), KR_OBSTACLE (a value
 *   of the curve at tau = j / 8 lies strictly inside an obstacle: a real collision),
 *   KR_DOMAIN, KR_STATE or KR_INPUT (a value at tau = j / 8 leaves the domain, a state bound
 *   or an input bound: the cause poly_valid records), or -1 (undecided or bad input: the
 *   Python checker decides). */
#include "kernels.h"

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
            if (e2 < r2) return KR_OBSTACLE;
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
        if (endmin < 0.0) return KR_OBSTACLE;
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
            if ((d2 > 0.0 ? sqrt(d2) : gmax) < p->br[j]) return KR_OBSTACLE;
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
    for (j = 0; j < p->np; j++) {                      /* polytopes: a.p < b on all faces */
        const double *pl = p->plo + j * d, *ph = p->phi + j * d;
        long long f0 = p->pstart[j], f1 = p->pstart[j + 1], f;
        int ov = 1;
        for (i = 0; i < d; i++)
            if (!(hmax[i] > pl[i] && hmin[i] < ph[i])) { ov = 0; break; }
        if (!ov) continue;                             /* the hull box clears it */
        for (q = 0; q <= 8; q++) {                     /* values at tau = q / 8 */
            double g = -INFINITY;
            for (f = f0; f < f1; f++) {
                double v = -p->pb[f];
                for (i = 0; i < d; i++)
                    v += p->pa[f * d + i] * (q < 8 ? W[i][q * k1] : W[i][8 * k1 - 1]);
                if (v > g) g = v;
            }
            if (g < 0.0) return KR_OBSTACLE;
        }
        for (q = 0; q < 8 && !open; q++) {             /* a face clear on each piece */
            int clear = 0;
            for (f = f0; f < f1 && !clear; f++) {
                double mn = INFINITY;
                for (k = 0; k < k1; k++) {
                    double v = -p->pb[f];
                    for (i = 0; i < d; i++) v += p->pa[f * d + i] * W[i][q * k1 + k];
                    if (v < mn) mn = v;
                }
                if (mn >= 0.0) clear = 1;
            }
            if (!clear) open = 1;
        }
    }
    return open ? -1 : KR_VALID;
}
