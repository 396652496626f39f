#include "kernels.h"

/* ---------------------------------------------------------------- K(t) table search */
/* The certified arrival-time search over a K(t) table: the C passes of
 * kinorrt/steering/ktable.py (KTable.coefficients, .locate, .certify; the method and what it
 * proves are in that module's docstring). The same floating-point operations in the same
 * order as the twin (compiled without fused multiply-adds; libm's exp), so the two agree bit
 * for bit. The table's arrays are arguments (KtabParams), nothing is model-specific. */

/* (F, F', F'') at tau = u in cell c: t(u) + sum_j f_j T_j(u) and its derivatives */
static double kt_eval(const KtabParams *p, const double *fc, long long c, double u,
                      double *d1, double *d2)
{
    double lh = p->lh[c];
    double t = exp(p->lm[c] + lh * u);
    double p0 = fc[0], p1 = 0.0, p2 = 0.0;
    double a0 = 1.0, a1 = 0.0, a2 = 0.0, b0 = u, b1 = 1.0, b2 = 0.0;
    for (long long j = 1; j <= p->d; j++) {
        double cj = fc[j];
        p0 += cj * b0;
        p1 += cj * b1;
        p2 += cj * b2;
        double n0 = 2.0 * u * b0 - a0;
        double n1 = 2.0 * b0 + 2.0 * u * b1 - a1;
        double n2 = 4.0 * b1 + 2.0 * u * b2 - a2;
        a0 = b0; a1 = b1; a2 = b2; b0 = n0; b1 = n1; b2 = n2;
    }
    *d1 = t * lh + p1;
    *d2 = (t * lh) * lh + p2;
    return t + p0;
}

/* F at tau = u in cell c (Clenshaw; the locate pass's samples) */
static double kt_value(const KtabParams *p, const double *fc, long long c, double u)
{
    double b1 = 0.0, b2 = 0.0;
    for (long long j = p->d; j > 0; j--) {
        double b0 = fc[j] + (2.0 * u) * b1 - b2;
        b2 = b1;
        b1 = b0;
    }
    return exp(p->lm[c] + p->lh[c] * u) + (fc[0] + u * b1 - b2);
}

/* Newton with backtracking from u in cell c; returns F, sets u, F', F'' */
static double kt_newton(const KtabParams *p, const double *fc, long long c, double *uio,
                        double *f1o, double *f2o)
{
    double u = *uio, F1, F2;
    double F = kt_eval(p, fc, c, u, &F1, &F2);
    for (long long it = 0; it < p->newton; it++) {
        if (!(F2 > 0)) break;
        double step = F1 / F2;
        int moved = 0;
        for (int k = 0; k < 5; k++) {
            double un = fmin(1.0, fmax(-1.0, u - step));
            if (un == u) break;
            double G1, G2;
            double G = kt_eval(p, fc, c, un, &G1, &G2);
            if (G <= F) {
                u = un; F = G; F1 = G1; F2 = G2; moved = 1;
                break;
            }
            step = 0.5 * step;
        }
        if (!moved || fabs(step) < 1e-14) break;
    }
    *uio = u; *f1o = F1; *f2o = F2;
    return F;
}

#define KT_PB 8      /* pairs per block of the product */
#define KT_QB 128    /* columns per chunk of the product */
#define KT_CB 8      /* cells per chunk of the bounds pass */
#define KT_LOW 3     /* the cheap cell bound's Chebyshev coefficients (ktable_twin.LOW) */
#define KT_RQ (32.0 * 2.220446049250313e-16)   /* ktable_twin.RQ */

/* f[k][q] = sum_m q_m T[m][q] for the pairs of a block, columns q0.. of a table of R columns,
 * m ascending for every element from 0.0 (as the twin) */
static void kt_product(const double *qbuf, long long nb, long long M, const double *T,
                       long long R, long long q0, long long nq, double *f, long long ldf)
{
    for (long long b = 0; b < nb; b++)
        for (long long q = 0; q < nq; q++) f[b * ldf + q] = 0.0;
    long long m = 0;
    /* four m per sweep: fk[q] + q0 T0 + q1 T1 + ... rounds exactly as four sweeps */
    for (; m + 4 <= M; m += 4) {
        const double *T0 = T + m * R + q0, *T1 = T0 + R, *T2 = T1 + R, *T3 = T2 + R;
        for (long long b = 0; b < nb; b++) {
            double a0 = qbuf[m * KT_PB + b], a1 = qbuf[(m + 1) * KT_PB + b];
            double a2 = qbuf[(m + 2) * KT_PB + b], a3 = qbuf[(m + 3) * KT_PB + b];
            double *fk = f + b * ldf;
            for (long long q = 0; q < nq; q++)
                fk[q] = (((fk[q] + a0 * T0[q]) + a1 * T1[q]) + a2 * T2[q]) + a3 * T3[q];
        }
    }
    for (; m < M; m++) {
        const double *Tm = T + m * R + q0;
        for (long long b = 0; b < nb; b++) {
            double qm = qbuf[m * KT_PB + b];
            double *fk = f + b * ldf;
            for (long long q = 0; q < nq; q++) fk[q] += qm * Tm[q];
        }
    }
}

/* the d + 1 coefficients of cell c of one pair (monomials q): the same sums as the product */
static void kt_cell(const KtabParams *p, const double *q, long long c, double *fc)
{
    long long D = p->d + 1, R = p->nc * D, M = p->M;
    const double *T = p->T + c * D;
    for (long long j = 0; j < D; j++) fc[j] = 0.0;
    long long m = 0;
    for (; m + 4 <= M; m += 4) {
        const double *T0 = T + m * R, *T1 = T0 + R, *T2 = T1 + R, *T3 = T2 + R;
        double a0 = q[m], a1 = q[m + 1], a2 = q[m + 2], a3 = q[m + 3];
        for (long long j = 0; j < D; j++)
            fc[j] = (((fc[j] + a0 * T0[j]) + a1 * T1[j]) + a2 * T2[j]) + a3 * T3[j];
    }
    for (; m < M; m++) {
        const double *Tm = T + m * R;
        double a = q[m];
        for (long long j = 0; j < D; j++) fc[j] += a * Tm[j];
    }
}

/* pass 1 (ktable_twin.bounds): the monomials q, each cell's error e and lower bound lb */
void kr_ktable_bounds(const KtabParams *p, long long K, const double *raw, double *qout,
                      double *e, double *lb)
{
    long long N = p->N, nc = p->nc, M = p->M, L1 = KT_LOW + 1, R3 = p->nc * L1;
    double *qbuf = malloc(sizeof(double) * (size_t)(KT_PB * M));
    double *low = malloc(sizeof(double) * (size_t)(KT_PB * R3));
    double z[KT_PB][KT_NMAX], za[KT_PB][KT_NMAX];
    if (!qbuf || !low) {               /* no memory: every pair uncertified (NaN bounds) */
        for (long long i = 0; i < K * nc; i++) { e[i] = INFINITY; lb[i] = NAN; }
        for (long long i = 0; i < K * M; i++) qout[i] = NAN;
        free(qbuf); free(low);
        return;
    }
    for (long long k0 = 0; k0 < K; k0 += KT_PB) {
        long long nb = K - k0 < KT_PB ? K - k0 : KT_PB;
        for (long long b = 0; b < nb; b++) {
            const double *r = raw + (k0 + b) * N;
            for (long long i = 0; i < N; i++) z[b][i] = 0.0;
            for (long long l = 0; l < N; l++)
                for (long long i = 0; i < N; i++) z[b][i] += r[l] * p->zmap[i * N + l];
            if (p->exact_z) {
                for (long long i = 0; i < N; i++) za[b][i] = fabs(z[b][i]);
            } else {
                double s[KT_NMAX];
                for (long long i = 0; i < N; i++) s[i] = 0.0;
                for (long long l = 0; l < N; l++)
                    for (long long i = 0; i < N; i++) s[i] += fabs(r[l]) * p->zabs[i * N + l];
                for (long long i = 0; i < N; i++) za[b][i] = fabs(z[b][i]) + s[i] * p->gz;
            }
            double *qk = qout + (k0 + b) * M;
            for (long long m = 0; m < M; m++) {
                double v = z[b][p->iu0[m]] * z[b][p->iu1[m]];
                qbuf[m * KT_PB + b] = v;
                qk[m] = v;
            }
        }
        /* cells in chunks of KT_CB, ascending; a pair's cells stop at the first c with
         * lo_c >= U (U: the least upper bound UB of its cells so far; ktable_twin.bounds) */
        double U[KT_PB];
        long long stop[KT_PB], left = nb;
        for (long long b = 0; b < nb; b++) { U[b] = INFINITY; stop[b] = nc; }
        for (long long c0c = 0; c0c < nc && left > 0; c0c += KT_CB) {
            long long c1 = c0c + KT_CB < nc ? c0c + KT_CB : nc;
            kt_product(qbuf, nb, M, p->TL, R3, c0c * L1, (c1 - c0c) * L1, low + c0c * L1, R3);
            for (long long b = 0; b < nb; b++) {
                if (stop[b] < nc) continue;
                long long k = k0 + b;
                double *ek = e + k * nc, *lk = lb + k * nc;
                for (long long c = c0c; c < c1; c++) {
                    if (p->lo[c] >= U[b]) { stop[b] = c; left--; break; }
                    double ec = 0.0, s1 = 0.0;
                    for (long long i = 0; i < N; i++) ec += (za[b][i] * za[b][i]) * p->Wd[c * N + i];
                    for (long long i = 0; i < N; i++) s1 += za[b][i] * p->Sc[c * N + i];
                    ec += (p->cab[c] * s1) * s1;
                    const double *fl = low + b * R3 + c * L1;
                    double tail = fl[KT_LOW] + (p->gsm[c] * s1) * s1;
                    if (!p->exact_z) {
                        double sd = 0.0;
                        for (long long i = 0; i < N; i++)
                            sd += (za[b][i] - fabs(z[b][i])) * p->Sc[c * N + i];
                        ec += p->cabs[c] * ((2.0 * s1 + sd) * sd);
                        tail += p->smax[c] * ((2.0 * s1 + sd) * sd);
                    }
                    if (p->bad[c]) ec = INFINITY;
                    double f0 = fl[0], f1 = fl[1], f2 = fl[2];
                    double a2 = 2.0 * f2, bb = f1 + p->tm1[c], c0 = (f0 - f2) + p->tm0[c];
                    double gm = (c0 - bb) + a2, gp = (c0 + bb) + a2;
                    double v = gm < gp ? gm : gp;
                    if (a2 > 0 && fabs(bb) < 2.0 * a2) {
                        double gv = c0 - (bb * bb) / (4.0 * a2);
                        if (gv < v) v = gv;
                    }
                    double mag = ((fabs(f0) + fabs(f1)) + fabs(f2)) + (p->tm0[c] + fabs(p->tm1[c]));
                    double l2 = (v - (tail + ec) * p->infl) - KT_RQ * mag;
                    ek[c] = ec;
                    lk[c] = l2 > p->lo[c] ? l2 : p->lo[c];
                    double ub = ((p->tm0[c] + (f0 - f2)) + tail) + ec;
                    if (ub < U[b]) U[b] = ub;
                }
            }
        }
        for (long long b = 0; b < nb; b++) {      /* cells not computed: J >= t only */
            long long k = k0 + b;
            for (long long c = stop[b]; c < nc; c++) { e[k * nc + c] = INFINITY; lb[k * nc + c] = p->lo[c]; }
        }
    }
    free(qbuf);
    free(low);
}

void kr_ktable_locate(const KtabParams *p, long long K, const double *q, const double *e,
                      const double *lb, double *out)
{
    long long nc = p->nc, M = p->M;
    unsigned char seen[KT_CMAX];
    double fc[KT_DMAX];
    (void)e;
    for (long long k = 0; k < K; k++) {
        const double *qk = q + k * M, *lk = lb + k * nc;
        double *o = out + k * 5;
        o[0] = NAN; o[1] = -1.0; o[2] = NAN; o[3] = NAN; o[4] = NAN;
        memset(seen, 0, (size_t)nc);
        double best = INFINITY, bu = 0.0, b1 = 0.0, b2 = 0.0;
        long long bc = -1;
        for (;;) {
            long long c = -1;
            double lmin = best;
            for (long long i = 0; i < nc; i++)
                if (!seen[i] && lk[i] < lmin) { c = i; lmin = lk[i]; }
            if (c < 0) break;
            seen[c] = 1;
            kt_cell(p, qk, c, fc);
            double sv = INFINITY, su = 0.0;
            for (long long s = 0; s < p->samples; s++) {
                double u = -1.0 + 2.0 * (double)s / (double)(p->samples - 1);
                double v = kt_value(p, fc, c, u);
                if (v < sv) { sv = v; su = u; }
            }
            if (!(sv < best)) continue;
            double u = su, F1, F2;
            double F = kt_newton(p, fc, c, &u, &F1, &F2);
            if (F < best) { best = F; bc = c; bu = u; b1 = F1; b2 = F2; }
        }
        if (bc < 0) continue;
        double u = bu, F = best, F1 = b1, F2 = b2;
        long long c = bc;
        long long nb = u == 1.0 ? bc + 1 : u == -1.0 ? bc - 1 : -1;
        if (nb >= 0 && nb < nc) {
            double v = -u, G1, G2;
            kt_cell(p, qk, nb, fc);
            double G = kt_newton(p, fc, nb, &v, &G1, &G2);
            if (G < F) { F = G; u = v; F1 = G1; F2 = G2; c = nb; }
        }
        double t = fmin(p->edges[c + 1], fmax(p->edges[c], exp(p->lm[c] + p->lh[c] * u)));
        o[0] = u; o[1] = (double)c; o[2] = t; o[3] = F1; o[4] = F2;
    }
}

/* every point of cell c proven >= thr (the branch and bound of ktable.py's _cell_ok) */
static int kt_cell_ok(const KtabParams *p, const double *fc, long long c, double e, double thr)
{
    double lh = p->lh[c], tb = p->hi[c], A[4] = {0.0, 0.0, 0.0, 0.0};
    long long D = p->d + 1;
    double l = p->lo[c] + fc[0];       /* the crude bound first */
    for (long long j = 1; j <= p->d; j++) l = l - fabs(fc[j]);
    if (l - e >= thr) return 1;
    for (long long j = 0; j < D; j++) {
        double aj = fabs(fc[j]);
        for (int k = 0; k < 4; k++) A[k] += aj * p->tmax[k * D + j];
    }
    double M3 = A[3] + ((tb * lh) * lh) * lh;
    double rf = p->rnd * (((A[0] + tb) + (A[1] + tb * lh)) + (A[2] + (tb * lh) * lh));
    double su[KT_STACK], sh[KT_STACK];
    long long top = 0, evals = 0;
    su[top] = 0.0; sh[top] = 1.0; top++;
    while (top > 0) {
        top--;
        double u = su[top], h = sh[top], F1, F2;
        if (++evals > p->max_evals) return 0;
        double F = kt_eval(p, fc, c, u, &F1, &F2);
        if (F + e + rf < thr) return 0;
        double q;
        if (F2 > 0 && fabs(F1) < F2 * h) q = -(F1 * F1) / (2.0 * F2);
        else q = -fabs(F1) * h + (0.5 * F2) * h * h;
        if (F + q - M3 * h * h * h / 6.0 - e - rf >= thr) continue;
        if (!(h > p->hmin) || top + 2 > KT_STACK) return 0;
        h = 0.5 * h;
        su[top] = u + h; sh[top] = h; top++;
        su[top] = u - h; sh[top] = h; top++;
    }
    return 1;
}

void kr_ktable_certify(const KtabParams *p, long long K, const double *q, const double *e,
                       const double *lb, const double *thr, long long *ok)
{
    long long nc = p->nc, M = p->M;
    double fc[KT_DMAX];
    for (long long k = 0; k < K; k++) {
        double th = thr[k];
        ok[k] = 0;
        if (!(th == th)) continue;
        int good = 1;
        for (long long c = 0; c < nc; c++) {
            if (p->lo[c] >= th || lb[k * nc + c] >= th) continue;
            double ec = e[k * nc + c];
            if (!isfinite(ec)) { good = 0; break; }
            kt_cell(p, q + k * M, c, fc);
            if (!kt_cell_ok(p, fc, c, ec, th)) {
                good = 0;
                break;
            }
        }
        ok[k] = good;
    }
}
