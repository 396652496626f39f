#include "kernels.h"

/* ---------------------------------------------------------------- uniform grid index */
/* GridIndex (kinorrt/world/grid.py): points X (dim, cap) row-major, binned into a uniform
 * grid G of cells of side g[2 dim] from the corner g[0..dim) (g[dim..2 dim): 1 / side),
 * nc[a] cells along axis a (coordinates clamped to the first / last cell). The points of
 * the last build are stored by cell (counting sort): cell c holds the ids sid[start[c] ..
 * start[c + 1]) and their coordinates, contiguous, in the rows of sxy (m, dim); points added
 * since are in per-cell linked lists head[c] (-1: empty), next[id]. A point within r of q
 * lies in the cells of q +- r along every axis (binning is monotone), so within scans
 * those; nearest scans shells of cells around q's cell until the next shell cannot hold a
 * nearer point. Squared distances are summed in the order of NearestIndex._d2. */

static long long grid_bin(const double *g, const long long *nc, long long dim, long long a,
                          double x) {
    double f = floor((x - g[a]) * g[dim + a]);
    if (!(f >= 0.0)) return 0;              /* also NaN */
    if (f >= (double)(nc[a] - 1)) return nc[a] - 1;
    return (long long)f;
}

static long long grid_cell(const double *g, const long long *nc, long long dim,
                           const double *X, long long cap, long long j) {
    long long a, cell = 0;
    for (a = 0; a < dim; a++) cell = cell * nc[a] + grid_bin(g, nc, dim, a, X[a * cap + j]);
    return cell;
}

/* the stored part: ids [0, n) by cell into start (ncells + 1), sid (n), sxy (n, dim); the
 * lists head (ncells) emptied; tmp: n scratch entries */
long long kr_grid_build(GridParams *gp, long long n, long long *tmp) {
    const double *X = gp->X, *g = gp->g;
    const long long *nc = gp->nc;
    long long a, c, j, ncells = 1, dim = gp->dim, cap = gp->cap;
    long long *start = gp->start, *sid = gp->sid, *head = gp->head;
    double *sxy = gp->sxy;
    for (a = 0; a < dim; a++) ncells *= nc[a];
    for (c = 0; c <= ncells; c++) start[c] = 0;
    for (j = 0; j < n; j++) {
        tmp[j] = grid_cell(g, nc, dim, X, cap, j);
        start[tmp[j] + 1]++;
    }
    for (c = 0; c < ncells; c++) { start[c + 1] += start[c]; head[c] = -1; }
    for (j = 0; j < n; j++) {           /* ids ascending within a cell; start[c] advances */
        long long k = start[tmp[j]]++;
        sid[k] = j;
        for (a = 0; a < dim; a++) sxy[k * dim + a] = X[a * cap + j];
    }
    for (c = ncells; c > 0; c--) start[c] = start[c - 1];     /* undo the advance */
    start[0] = 0;
    return n;
}

/* add the ids [lo, hi) to the lists */
long long kr_grid_insert(GridParams *gp, long long lo, long long hi) {
    long long j;
    for (j = lo; j < hi; j++) {
        long long cell = grid_cell(gp->g, gp->nc, gp->dim, gp->X, gp->cap, j);
        gp->next[j] = gp->head[cell];
        gp->head[cell] = j;
    }
    return hi - lo;
}

static double grid_d2row(const double *p, long long dim, const double *q) {
    long long i;
    double t = p[0] - q[0], d2 = t * t;
    for (i = 1; i < dim; i++) { t = p[i] - q[i]; d2 += t * t; }
    return d2;
}

static double grid_d2col(const double *X, long long cap, long long dim, long long j,
                         const double *q) {
    long long i;
    double t = X[j] - q[0], d2 = t * t;
    for (i = 1; i < dim; i++) { t = X[i * cap + j] - q[i]; d2 += t * t; }
    return d2;
}

/* ids (ascending, in out) with squared distance <= r2 from q (r >= sqrt(r2) the cell
 * range); returns their count (when it exceeds nout, the room in out and pos, nothing else
 * is done: the caller grows them and asks again). With scores sa and sb (not NULL):
 * *hope = how many of them have sa[id] + sb[id] < limit, and when none has, the ids are
 * left unsorted (the caller drops them); otherwise, with pos not NULL, the positions in
 * out (ascending) of those *hope ids go to pos. */
long long kr_grid_within(const GridParams *gp) {
    const long long *start = gp->start, *sid = gp->sid, *head = gp->head, *next = gp->next,
                    *nc = gp->nc;
    const double *sxy = gp->sxy, *X = gp->X, *g = gp->g, *q = gp->q, *sa = gp->sa,
                 *sb = gp->sb;
    long long cap = gp->cap, dim = gp->dim, *out = gp->out, nout = gp->nout;
    double r = gp->r, r2 = gp->r2, limit = gp->limit;
    long long lo[KMAX], hi[KMAX], c[KMAX], a, m = 0;
    if (dim > KMAX) return -1;
    for (a = 0; a < dim; a++) {
        lo[a] = grid_bin(g, nc, dim, a, q[a] - r);
        hi[a] = grid_bin(g, nc, dim, a, q[a] + r);
        c[a] = lo[a];
    }
    for (;;) {
        long long cell = 0, j, k;
        for (a = 0; a < dim; a++) cell = cell * nc[a] + c[a];
        for (k = start[cell]; k < start[cell + 1]; k++)
            if (grid_d2row(sxy + k * dim, dim, q) <= r2) {
                if (m < nout) out[m] = sid[k];
                m++;
            }
        for (j = head[cell]; j >= 0; j = next[j])
            if (grid_d2col(X, cap, dim, j, q) <= r2) {
                if (m < nout) out[m] = j;
                m++;
            }
        for (a = dim - 1; a >= 0; a--) {          /* odometer over the cells */
            if (++c[a] <= hi[a]) break;
            c[a] = lo[a];
        }
        if (a < 0) break;
    }
    if (m > nout) return m;             /* out (and pos) too short: the caller grows them */
    if (sa != NULL && sb != NULL) {
        long long i, h = 0;
        for (i = 0; i < m; i++) h += sa[out[i]] + sb[out[i]] < limit;
        *gp->hope = h;
        if (!h) return m;
    }
    {                                   /* shell sort (Ciura's gaps), in place */
        static const long long gaps[] = {701, 301, 132, 57, 23, 10, 4, 1};
        long long gi, i, j;
        for (gi = 0; gi < 8; gi++) {
            long long h = gaps[gi];
            for (i = h; i < m; i++) {
                long long v = out[i];
                for (j = i; j >= h && out[j - h] > v; j -= h) out[j] = out[j - h];
                out[j] = v;
            }
        }
    }
    if (sa != NULL && sb != NULL && gp->pos != NULL) {
        long long i, h = 0;
        for (i = 0; i < m; i++)
            if (sa[out[i]] + sb[out[i]] < limit) gp->pos[h++] = i;
    }
    return m;
}

/* the id nearest to q (ties: the lower id), its squared distance in *d2_out; -1 if empty.
 * Shell k: the cells at Chebyshev index distance k from q's cell; with q inside the grid's
 * box their points are farther than (k - 1) side from q (points binned by clamping lie
 * beyond the box, farther still), so the search stops before shell k once (k - 1) side
 * exceeds the best distance. A q outside the box scans every cell. */
long long kr_grid_nearest(const GridParams *gp, double *d2_out) {
    const long long *start = gp->start, *sid = gp->sid, *head = gp->head, *next = gp->next,
                    *nc = gp->nc;
    const double *sxy = gp->sxy, *X = gp->X, *g = gp->g, *q = gp->q;
    long long cap = gp->cap, dim = gp->dim;
    long long cq[KMAX], lo[KMAX], hi[KMAX], c[KMAX], a, k, kmax = 0, best = -1;
    double best_d2 = INFINITY, side = g[2 * dim];
    int inside = 1;
    if (dim > KMAX) return -1;
    for (a = 0; a < dim; a++) {
        double f = (q[a] - g[a]) * g[dim + a];
        if (!(f >= 0.0 && f <= (double)nc[a])) inside = 0;
        cq[a] = grid_bin(g, nc, dim, a, q[a]);
        if (nc[a] > kmax) kmax = nc[a];
    }
    for (k = 0; k <= kmax; k++) {
        double gap = (double)(k - 1) * side;
        if (inside && best >= 0 && gap > 0.0 && gap * gap > best_d2 * (1.0 + 1e-9))
            break;
        for (a = 0; a < dim; a++) {
            lo[a] = cq[a] - k < 0 ? 0 : cq[a] - k;
            hi[a] = cq[a] + k > nc[a] - 1 ? nc[a] - 1 : cq[a] + k;
            c[a] = lo[a];
        }
        for (;;) {
            int shell = 0;                    /* on the shell: some axis at offset k */
            for (a = 0; a < dim; a++)
                if (c[a] - cq[a] == k || cq[a] - c[a] == k) { shell = 1; break; }
            a = dim - 1;
            if (shell) {
                long long cell = 0, j, s;
                for (a = 0; a < dim; a++) cell = cell * nc[a] + c[a];
                for (s = start[cell]; s < start[cell + 1]; s++) {
                    double d2 = grid_d2row(sxy + s * dim, dim, q);
                    j = sid[s];
                    if (d2 < best_d2 || (d2 == best_d2 && j < best)) { best_d2 = d2; best = j; }
                }
                for (j = head[cell]; j >= 0; j = next[j]) {
                    double d2 = grid_d2col(X, cap, dim, j, q);
                    if (d2 < best_d2 || (d2 == best_d2 && j < best)) { best_d2 = d2; best = j; }
                }
                a = dim - 1;
                if (++c[a] <= hi[a]) continue;
            } else if (c[a] < cq[a] + k && cq[a] + k <= hi[a]) {
                c[a] = cq[a] + k;             /* interior: jump to the shell's far side */
                continue;
            }
            c[a] = lo[a];
            for (a = a - 1; a >= 0; a--) {
                if (++c[a] <= hi[a]) break;
                c[a] = lo[a];
            }
            if (a < 0) break;
        }
    }
    *d2_out = best_d2;
    return best;
}
