/* kr_cert: the compiled twin of CertifiedSampling.valid (kinorrt/world/linear.py) for one
 * edge of a model whose A is not nilpotent: the same first grid, evaluation, margins,
 * verdicts (EdgeChecker.sample_verdict's tests in its order of causes) and splits, in one
 * call. Returns KR_VALID, KR_DOMAIN, KR_STATE, KR_INPUT, KR_OBSTACLE (a sample itself is
 * invalid: the cause the twin counts), KR_UNRESOLVED (a sample still undecided after
 * `levels` splits or `max_samples` samples), KR_UNEVALUABLE (a value is not finite, or the
 * forward evaluation would grow beyond traj_growth), or -1 (no memory, or the model's
 * two-sided evaluation failed: the Python twin decides).
 *
 * Evaluation (linear.py's module docstring): with `ends` (models with unstable modes, given
 * x1) the first grid comes from the model's generated kr_batch_traj_ends at anchors and
 * steps of e^{+-Hc dt} between them; else the costates
 * backward from lam by powers of e^{A^T dt} (doubling), the states forward from x0 one step
 * at a time with the state rows of e^{Hc dt}. A split sample's children are e^{Hc o} applied
 * to its own [x; mu; 1]. expm is the twin's: scaling to |M / 2^s|_inf <= 1/2 (one norm for
 * a stack), the lowest Taylor degree whose remainder is below 2^-56, Horner, s squarings. */
#include "kernels.h"

#define CERT_NMAX (2 * CERT_N + 1)          /* [x; mu; 1] */

static const double OFFSETS[CERT_SPLIT] = {-0.75, -0.25, 0.25, 0.75};

/* C = A B, all q x q (row-major); C must not alias A or B. Each C_ij sums A_ik B_kj in
 * increasing k; exact zeros of A (the block structure of e^{Hc t}) are skipped. */
static void matmul(const double *A, const double *B, long long q, double *C) {
    long long i, j, k;
    for (i = 0; i < q * q; i++) C[i] = 0.0;
    for (i = 0; i < q; i++)
        for (k = 0; k < q; k++) {
            double a = A[i * q + k];
            if (a == 0.0) continue;
            const double *b = B + k * q;
            double *c = C + i * q;
            for (j = 0; j < q; j++) c[j] += a * b[j];
        }
}

static double inf_norm(const double *M, long long q, double scale) {
    double best = 0.0;
    long long i, j;
    for (i = 0; i < q; i++) {
        double s = 0.0;
        for (j = 0; j < q; j++) s += fabs(M[i * q + j] * scale);
        if (s > best) best = s;
    }
    return best;
}

/* E = e^{scale M} (q x q) with the scaling of a stack whose largest inf-norm is norm */
static void expm(const double *M, long long q, double scale, double norm, long long taylor,
                 double *E) {
    double X[CERT_NMAX * CERT_NMAX], T[CERT_NMAX * CERT_NMAX];
    long long i, s = 0, m = 0, k;
    if (norm > 0.5) s = (long long)ceil(log2(norm / 0.5));
    if (s < 0) s = 0;
    double inv = 1.0 / ldexp(1.0, (int)s), x = norm / ldexp(1.0, (int)s), term = 1.0;
    for (i = 0; i < q * q; i++) X[i] = (M[i] * scale) * inv;
    while (m < taylor && term * x * 1.65 > ldexp(1.0, -56)) {
        m += 1;
        term *= x / (double)m;
    }
    if (m < 1) m = 1;
    for (i = 0; i < q * q; i++) E[i] = X[i] * (1.0 / (double)m);
    for (i = 0; i < q; i++) E[i * q + i] += 1.0;
    for (k = m - 1; k > 0; k--) {
        matmul(X, E, q, T);
        for (i = 0; i < q * q; i++) E[i] = T[i] * (1.0 / (double)k);
        for (i = 0; i < q; i++) E[i * q + i] += 1.0;
    }
    for (k = 0; k < s; k++) {
        matmul(E, E, q, T);
        memcpy(E, T, sizeof(double) * q * q);
    }
}

/* an upper bound of (e^{h rho} - 1 - h rho) / h (linear.py's _g) */
static double gfun(double h, double rho) {
    double x = h * rho;
    if (x < 0.1) return 0.5 * h * rho * rho * exp(x);
    return (expm1(x) - x) / h;
}

/* whether the centre p (d) with margin mg hits an obstacle (World._hits) */
static int hits(const CertParams *p, const double *P, double mg) {
    long long d = p->d, j, i, f;
    for (j = 0; j < p->ns; j++) {
        double e = 0.0, rad = p->sr[j] + mg;
        if (rad < 0.0) rad = 0.0;
        for (i = 0; i < d; i++) {
            double v = P[i] - p->sc[j * d + i];
            e += v * v;
        }
        if (e < rad * rad) return 1;
    }
    for (j = 0; j < p->nb; j++) {
        double d2 = 0.0, gmax = -INFINITY;
        for (i = 0; i < d; i++) {
            double a = p->blo[j * d + i] - P[i], b = P[i] - p->bhi[j * d + i];
            double g = a > b ? a : b;
            double o = g > 0.0 ? g : 0.0;
            d2 += o * o;
            if (g > gmax) gmax = g;
        }
        if ((d2 > 0.0 ? sqrt(d2) : gmax) < p->br[j] + mg) return 1;
    }
    for (j = 0; j < p->np; j++) {
        double g = -INFINITY;
        for (f = p->pstart[j]; f < p->pstart[j + 1]; f++) {
            double v = 0.0;
            for (i = 0; i < d; i++) v += P[i] * p->pa[f * d + i];
            v -= p->pb[f];
            if (v > g) g = v;
        }
        if (g < mg) return 1;
    }
    return 0;
}

/* the samples of one level: times, states, controls, costates */
typedef struct {
    long long K;
    double *t, *X, *U, *M;
    unsigned char *und;
} Level;

static int level_alloc(Level *L, long long K, long long n, long long m) {
    double *buf = malloc(sizeof(double) * (size_t)(K * (1 + 2 * n + m) + 1));
    unsigned char *und = malloc((size_t)K + 1);
    if (!buf || !und) { free(buf); free(und); return 0; }
    L->K = K;
    L->t = buf; L->X = buf + K; L->M = L->X + K * n; L->U = L->M + K * n;
    L->und = und;
    return 1;
}

static void level_free(Level *L) {
    free(L->t);
    free(L->und);
    L->t = NULL; L->und = NULL;
}

static void controls(const CertParams *p, Level *L) {
    long long n = p->n, m = p->m, k, j, i;
    for (k = 0; k < L->K; k++)
        for (j = 0; j < m; j++) {
            double s = 0.0;
            for (i = 0; i < n; i++) s += L->M[k * n + i] * p->URB[j * n + i];
            L->U[k * m + j] = s;
        }
}

/* the first grid evaluated forward (no `ends`; CertifiedSampling.coarse): 0 if it would
 * grow beyond traj_growth */
static int coarse(const CertParams *p, const double *x0, const double *lam, double tf,
                  Level *L) {
    long long n = p->n, q = 2 * n + 1, T = L->K, k, i, j, cnt, d;
    double dt = L->t[1] - L->t[0];
    double P[CERT_N * CERT_N], Q[CERT_N * CERT_N], E[CERT_NMAX * CERT_NMAX];
    if (2.0 * p->rate * tf > p->traj_growth) return 0;
    expm(p->Hc, q, dt, inf_norm(p->Hc, q, dt), p->taylor, E);
    for (i = 0; i < n; i++)                            /* e^{A^T dt}: the state block's T */
        for (j = 0; j < n; j++) P[i * n + j] = E[j * q + i];
    /* rows j of X as scratch: e^{A^T j dt} lam by doubling (CertifiedSampling.costates) */
    double *rows = L->X;
    for (i = 0; i < n; i++) rows[i] = lam[i];
    cnt = 1;
    while (cnt < T) {
        for (k = 0; k < cnt && cnt + k < T; k++)
            for (i = 0; i < n; i++) {
                double s = 0.0;
                for (j = 0; j < n; j++) s += rows[k * n + j] * P[i * n + j];
                rows[(cnt + k) * n + i] = s;
            }
        cnt *= 2;
        if (cnt < T) {
            matmul(P, P, n, Q);
            memcpy(P, Q, sizeof(double) * n * n);
        }
    }
    for (k = 0; k < T; k++)
        for (i = 0; i < n; i++) L->M[k * n + i] = rows[(T - 1 - k) * n + i];
    /* the states as a prefix scan (CertifiedSampling.states): Y_0 = x0, Y_k = Gam mu_{k-1}
     * + gam, then Y_k += Phi^d Y_{k-d} for d = 1, 2, 4, ... (k descending: Y_{k-d} old) */
    double *Y = L->X;
    for (i = 0; i < n; i++) Y[i] = x0[i];
    for (k = 1; k < T; k++) {
        const double *mu = L->M + (k - 1) * n;
        for (i = 0; i < n; i++) {
            double s = 0.0;
            for (j = 0; j < n; j++) s += mu[j] * E[i * q + n + j];
            Y[k * n + i] = s + E[i * q + 2 * n];
        }
    }
    for (i = 0; i < n; i++)
        for (j = 0; j < n; j++) P[i * n + j] = E[i * q + j];
    for (d = 1; d < T; d *= 2) {
        for (k = T - 1; k >= d; k--) {
            double v[CERT_N];
            const double *y = Y + (k - d) * n;
            for (i = 0; i < n; i++) {
                double s = 0.0;
                for (j = 0; j < n; j++) s += y[j] * P[i * n + j];
                v[i] = s;
            }
            for (i = 0; i < n; i++) Y[k * n + i] = Y[k * n + i] + v[i];
        }
        if (2 * d < T) {
            matmul(P, P, n, Q);
            memcpy(P, Q, sizeof(double) * n * n);
        }
    }
    controls(p, L);
    return 1;
}

/* y_k = E y_from on the state rows and the costate rows of [x; mu; 1] */
static void ystep(const CertParams *p, const double *E, const double *x, const double *mu,
                 double *xo, double *mo) {
    long long n = p->n, q = 2 * n + 1, i, l;
    for (i = 0; i < n; i++) {
        double a = 0.0, b = 0.0, s = 0.0;
        for (l = 0; l < n; l++) a += E[i * q + l] * x[l];
        for (l = 0; l < n; l++) b += E[i * q + n + l] * mu[l];
        xo[i] = a + b + E[i * q + 2 * n];
        for (l = 0; l < n; l++) s += E[(n + i) * q + n + l] * mu[l];
        mo[i] = s;
    }
}

/* the first grid from both ends (kr_batch_traj_ends) at the anchors, every 2 q + 1-th
 * sample and the last (CertifiedSampling.anchors), the others by steps of e^{+-Hc dt} from
 * the nearest anchor (CertifiedSampling.anchored); 0 if it fails */
static int coarse_ends(const CertParams *p, batch_fn ends, const double *x0,
                       const double *x1, double tf, Level *L) {
    long long n = p->n, m = p->m, N = L->K - 1, k, j, qn = 2 * n + 1;
    double dt = L->t[1] - L->t[0];
    long long qs = p->h * dt > 0.0 ? (long long)floor(p->anchor_log / (p->h * dt)) : N;
    if (qs < 0) qs = 0;
    long long stride = 2 * qs + 1, Ka = N / stride + 1;
    if ((Ka - 1) * stride != N) Ka++;
    long long *idx = malloc(sizeof(long long) * (size_t)Ka);
    double *in = malloc(sizeof(double) * (size_t)(Ka * (2 * n + 2) + 1));
    double *out = malloc(sizeof(double) * (size_t)(Ka * (2 * n + m) + 1));
    if (!idx || !in || !out) { free(idx); free(in); free(out); return 0; }
    for (j = 0; j < Ka; j++) idx[j] = j * stride < N ? j * stride : N;
    double *a = in, *b = in + Ka * n, *tt = in + 2 * Ka * n, *ts = tt + Ka;
    for (j = 0; j < Ka; j++) {
        memcpy(a + j * n, x0, sizeof(double) * n);
        memcpy(b + j * n, x1, sizeof(double) * n);
        tt[j] = tf;
        ts[j] = L->t[idx[j]];
    }
    const double *ins[4] = {a, b, tt, ts};
    double *outs[3] = {out, out + Ka * n, out + Ka * (n + m)};
    int bad = ends(Ka, ins, outs);
    if (!bad) {
        for (j = 0; j < Ka; j++) {
            memcpy(L->X + idx[j] * n, outs[0] + j * n, sizeof(double) * n);
            memcpy(L->U + idx[j] * m, outs[1] + j * m, sizeof(double) * m);
            memcpy(L->M + idx[j] * n, outs[2] + j * n, sizeof(double) * n);
        }
        if (Ka < N + 1) {
            double E[CERT_NMAX * CERT_NMAX], Ei[CERT_NMAX * CERT_NMAX];
            expm(p->Hc, qn, dt, inf_norm(p->Hc, qn, dt), p->taylor, E);
            expm(p->Hc, qn, -dt, inf_norm(p->Hc, qn, -dt), p->taylor, Ei);
            for (j = 0; j + 1 < Ka; j++) {
                long long lo = idx[j], hi = idx[j + 1], mid = lo + (hi - lo) / 2, i2, l;
                for (k = lo + 1; k <= mid; k++)
                    ystep(p, E, L->X + (k - 1) * n, L->M + (k - 1) * n, L->X + k * n,
                         L->M + k * n);
                for (k = hi - 1; k > mid; k--)
                    ystep(p, Ei, L->X + (k + 1) * n, L->M + (k + 1) * n, L->X + k * n,
                         L->M + k * n);
                for (k = lo + 1; k < hi; k++)
                    for (i2 = 0; i2 < m; i2++) {
                        double s2 = 0.0;
                        for (l = 0; l < n; l++) s2 += L->M[k * n + l] * p->URB[i2 * n + l];
                        L->U[k * m + i2] = s2;
                    }
            }
        }
    }
    free(idx);
    free(in);
    free(out);
    return !bad;
}

/* EdgeChecker.sample_verdict of one level with linear.py's margins at radius rho: a cause
 * (KR_DOMAIN ...), or -2 with L->und set (1: the neighbourhood is not proven valid) */
static int verdict(const CertParams *p, Level *L, double rho, double *mpos, double *mst,
                   double *min_) {
    long long n = p->n, m = p->m, d = p->d, K = L->K, k, i, j;
    double g = gfun(p->h, rho);
    int state = p->slo != NULL, inputs = p->nurows > 0;
    for (k = 0; k < K; k++) {                          /* margins */
        const double *x = L->X + k * n, *u = L->U + k * m, *mu = L->M + k * n;
        double xd[CERT_N], z = 0.0, xp = 0.0, md = 0.0;
        for (i = 0; i < n; i++) {
            double a = 0.0, b = 0.0;
            for (j = 0; j < n; j++) a += x[j] * p->A[i * n + j];
            for (j = 0; j < m; j++) b += u[j] * p->B[i * m + j];
            xd[i] = a + b + p->c[i];
            double w = xd[i] * p->dinv[i];
            z += w * w;
        }
        for (i = 0; i < n; i++) {
            double a = 0.0;
            for (j = 0; j < n; j++) a += mu[j] * p->A[j * n + i];
            double w = a * p->dinv[n + i];
            z += w * w;
            md += a * a;
        }
        z = sqrt(z);
        double gz = g * z;
        for (i = 0; i < d; i++) xp += xd[p->pos[i]] * xd[p->pos[i]];
        mpos[k] = sqrt(xp) * rho + p->dpos * gz;
        if (state)
            for (i = 0; i < n; i++) mst[k * n + i] = fabs(xd[i]) * rho + p->dx[i] * gz;
        if (inputs) {
            double dm = sqrt(md) * rho + p->dmu * gz;
            for (j = 0; j < m; j++) min_[k * m + j] = p->urow[j] * dm;
        }
    }
    int any = 0;
    for (k = 0; k < K; k++) {                          /* the domain, inflated */
        const double *x = L->X + k * n;
        double mg = mpos[k];
        unsigned char u = 0;
        for (i = 0; i < d; i++) {
            double v = x[p->pos[i]];
            if (!(v >= (p->lower[i] + mg) - p->tol && v <= (p->upper[i] - mg) + p->tol)) {
                u = 1;
                break;
            }
        }
        L->und[k] = u;
        any |= u;
    }
    if (any)
        for (k = 0; k < K; k++)
            for (i = 0; i < d; i++) {
                double v = L->X[k * n + p->pos[i]];
                if (!(v >= p->dlo[i] && v <= p->dhi[i])) return KR_DOMAIN;
            }
    if (state) {
        for (k = 0; k < K * n; k++) {
            i = k % n;
            if (!(L->X[k] >= p->slo[i] && L->X[k] <= p->shi[i])) return KR_STATE;
        }
        for (k = 0; k < K; k++)
            for (i = 0; i < n && !L->und[k]; i++) {
                double v = L->X[k * n + i], e = mst[k * n + i];
                if (!(v - e >= p->slo[i] && v + e <= p->shi[i])) L->und[k] = 1;
            }
    }
    if (inputs) {
        for (k = 0; k < K; k++)
            for (j = 0; j < p->nurows; j++) {
                double v = L->U[k * m + p->urows[j]];
                if (!(v >= p->ulo[j] && v <= p->uhi[j])) return KR_INPUT;
            }
        for (k = 0; k < K; k++)
            for (j = 0; j < p->nurows && !L->und[k]; j++) {
                double v = L->U[k * m + p->urows[j]], e = min_[k * m + p->urows[j]];
                if (!(v - e >= p->ulo[j] && v + e <= p->uhi[j])) L->und[k] = 1;
            }
    }
    double P[CERT_N];
    int hit_any = 0;
    for (k = 0; k < K; k++) {                          /* obstacles, inflated: bit 2 */
        for (i = 0; i < d; i++) P[i] = L->X[k * n + p->pos[i]];
        if (hits(p, P, mpos[k])) {
            L->und[k] |= 2;
            hit_any = 1;
        }
    }
    if (hit_any)                                       /* a hit sample itself inside */
        for (k = 0; k < K; k++)
            if (L->und[k] & 2) {
                for (i = 0; i < d; i++) P[i] = L->X[k * n + p->pos[i]];
                if (hits(p, P, 0.0)) return KR_OBSTACLE;
            }
    return -2;
}

static int all_finite(const Level *L, long long n, long long m) {
    long long i, N = L->K * (2 * n + m);
    double s = 0.0;
    for (i = 0; i < N; i++) s += L->X[i] - L->X[i];   /* X, M, U are contiguous */
    return s == 0.0;
}

int kr_cert(batch_fn ends, const CertParams *p, const double *x0, const double *lam,
            const double *x1, double tf, long long *samples) {
    long long n = p->n, m = p->m, q = 2 * n + 1, N, k, j, total = 0, level;
    Level L = {0}, C = {0};
    double *mp = NULL, *ms = NULL, *mi = NULL;
    int r = -1;
    *samples = 0;
    if (n > CERT_N || m > CERT_N || p->d > CERT_N || !(tf >= 0.0 && tf < INFINITY))
        return -1;
    double nf = ceil(0.5 * p->h * tf / p->hrho);
    N = p->coarse;
    if (nf > (double)N) {
        if (!(nf <= (double)p->max_samples)) return -1;   /* a huge grid: the twin decides */
        N = (long long)nf;
    }
    double rho = 0.5 * tf / (double)N;
    if (!level_alloc(&L, N + 1, n, m)) return -1;
    double step = tf / (double)N;                      /* np.linspace(0, tf, N + 1) */
    for (k = 0; k <= N; k++) L.t[k] = (double)k * step;
    L.t[N] = tf;
    if (ends) {
        if (!coarse_ends(p, ends, x0, x1, tf, &L)) goto done;
    } else if (!coarse(p, x0, lam, tf, &L)) {
        r = KR_UNEVALUABLE;
        goto done;
    }
    total = L.K;
    *samples = total;
    for (level = 0; level <= p->levels; level++) {
        if (!all_finite(&L, n, m)) { r = KR_UNEVALUABLE; goto done; }
        free(mp); free(ms); free(mi);
        mp = malloc(sizeof(double) * (size_t)(L.K + 1));
        ms = malloc(sizeof(double) * (size_t)(L.K * n + 1));
        mi = malloc(sizeof(double) * (size_t)(L.K * m + 1));
        if (!mp || !ms || !mi) goto done;
        int v = verdict(p, &L, rho, mp, ms, mi);
        if (v != -2) { r = v; goto done; }
        long long nu = 0;
        for (k = 0; k < L.K; k++) nu += L.und[k] != 0;
        if (!nu) { r = KR_VALID; goto done; }
        total += CERT_SPLIT * nu;
        if (level == p->levels || total > p->max_samples) { r = KR_UNRESOLVED; goto done; }
        /* CERT_SPLIT children of radius rho / CERT_SPLIT tile each undecided neighbourhood */
        double off[CERT_SPLIT], E[CERT_SPLIT][CERT_NMAX * CERT_NMAX];
        double T2[CERT_NMAX * CERT_NMAX];
        for (j = 0; j < CERT_SPLIT; j++) off[j] = rho * OFFSETS[j];
        /* CertifiedSampling.offsets: the inner two by expm (one norm), the outer two cubes */
        double norm = inf_norm(p->Hc, q, off[1]), v2 = inf_norm(p->Hc, q, off[2]);
        if (v2 > norm) norm = v2;
        expm(p->Hc, q, off[1], norm, p->taylor, E[1]);
        expm(p->Hc, q, off[2], norm, p->taylor, E[2]);
        matmul(E[1], E[1], q, T2);
        matmul(T2, E[1], q, E[0]);
        matmul(E[2], E[2], q, T2);
        matmul(T2, E[2], q, E[3]);
        long long K2 = 0;
        for (k = 0; k < L.K; k++)
            if (L.und[k])
                for (j = 0; j < CERT_SPLIT; j++) {
                    double tc = L.t[k] + off[j];
                    if (tc >= 0.0 && tc <= tf) K2++;
                }
        if (!level_alloc(&C, K2, n, m)) goto done;
        long long c2 = 0;
        for (k = 0; k < L.K; k++) {
            if (!L.und[k]) continue;
            const double *x = L.X + k * n, *mu = L.M + k * n;
            for (j = 0; j < CERT_SPLIT; j++) {
                double tc = L.t[k] + off[j];
                if (!(tc >= 0.0 && tc <= tf)) continue;
                C.t[c2] = tc;
                ystep(p, E[j], x, mu, C.X + c2 * n, C.M + c2 * n);
                c2++;
            }
        }
        controls(p, &C);
        level_free(&L);
        L = C;
        C.t = NULL; C.und = NULL;
        rho = rho / CERT_SPLIT;
    }
    r = KR_UNRESOLVED;
done:
    *samples = total;
    level_free(&L);
    level_free(&C);
    free(mp); free(ms); free(mi);
    return r;
}
