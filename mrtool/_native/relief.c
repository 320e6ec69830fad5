/* The relief renderer's kernels: ray / depth-field intersection, filtered lookups, shading.
 *
 * Called only through mrtool.preview.relief (intersect(), ReliefShader), which builds the flattened
 * depth stack, shading stack and colour pyramid and validates them; docs/preview.md describes the
 * method. Everything is float64 arithmetic on float32 texels, in the order of the original
 * formulas, so the result does not depend on the thread count (pixels and rays are independent).
 *
 * The depth field
 * ---------------
 * Each depth layer is the bilinear interpolation of its texel centres, repeated toroidally (the same
 * surface the AO ground truth uses, docs/conventions.md). In a layer's cell coordinates
 * X = s W - 1/2, Y = (1 - t) H - 1/2, texel (row, col) sits at (X, Y) = (col, row) and cell (r, c)
 * spans [c, c + 1] x [r, r + 1]. A ray is parametrised by its depth d (0 = the polygon,
 * 1 = deepest): X(d) = X0 + kx d, Y(d) = Y0 + ky d. Along a ray, inside one cell, the bilinear patch
 * is a quadratic in d, so the first crossing is solved exactly; a stack of layers (Eq. 2, weights
 * summing to 1) is a sum of quadratics between the cell boundaries of all layers.
 *
 * Exact search (one depth layer): maximum-mipmap traversal (Tevs, Ihrke and Seidel 2008; here the
 * pyramid holds minimum *depth*, i.e. maximum height): level 0 holds each cell's shallowest corner
 * (a bilinear patch's extremes lie at its corners), each level above the minimum of 2x2 nodes. A
 * node whose shallowest point lies below the ray is skipped whole; at level 0 the quadratic is
 * solved. It never skips a crossing, however thin the feature.
 *
 * Linear search (Policarpo, Oliveira and Comba 2005): `steps` equal depth steps from the polygon to
 * d = 1, then `refine` bisections between the last sample above and the first below the surface.
 */
#include "common.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

/* Direction bias (texel units) when locating the cell of a point on a cell boundary, so that the
 * cell the ray is entering is taken. Far below any texel, far above float64 rounding of X ~ 1e5. */
#define CELL_BIAS 1e-7
/* Safety cap on traversal steps per ray (a grazing ray crosses at most a few thousand cells). */
#define MAX_ITER 200000

/* Python's min/max of two numbers (the first argument unless the second is strictly smaller /
 * larger), so NaN propagates as it did in the Python formulation. */
static inline double fmin2(double a, double b) { return b < a ? b : a; }
static inline double fmax2(double a, double b) { return b > a ? b : a; }

/* a modulo n in [0, n) (n > 0), like Python's % */
static inline int64_t wrap(int64_t a, int64_t n)
{
    if (a >= 0 && a < n) return a;
    int64_t r = a % n;
    return r < 0 ? r + n : r;
}

/* Columns c0, c1 and rows r0, r1 (wrapped) of the bilinear cell whose lower corner is the texel
 * (fx, fy) (already floored). */
static inline void corners(double fx, double fy, int64_t h, int64_t w, int64_t *c0, int64_t *c1,
                           int64_t *r0, int64_t *r1)
{
    *c0 = wrap((int64_t)fx, w);
    *r0 = wrap((int64_t)fy, h);
    *c1 = *c0 + 1 == w ? 0 : *c0 + 1;
    *r1 = *r0 + 1 == h ? 0 : *r0 + 1;
}

/* ---------------------------------------------------------------- the depth stack */

typedef struct {
    int mode;              /* 0 exact, 1 linear */
    int64_t nl;            /* layers */
    const float *dflat;    /* every layer's depth texels, row-major, concatenated */
    const int64_t *doff, *dh, *dw;
    const double *dwt, *dtile;  /* Eq. 2 weights (sum 1), tile factors */
    double dlow;           /* the combined depth's lower bound (no ray can hit above it) */
    const float *mflat;    /* one layer: its whole min-depth pyramid; a stack: one level per layer */
    const int64_t *moff, *mh, *mw;
    int64_t nlev;          /* one layer: levels of the pyramid; a stack: stored level + 1; 0 none */
    int64_t steps, refine; /* linear search */
} Stack;

/* Locate the cell of point (X, Y) (moving along (kx, ky)) and give the bilinear depth along the ray
 * inside it as A0 + A1 tau + A2 tau^2 (tau = depth travelled from d), plus the depth at which the
 * ray leaves the cell. */
static void cell_quadratic(const float *dflat, int64_t off, int64_t h, int64_t w, double X, double Y,
                           double kx, double ky, double d, double *A0, double *A1, double *A2,
                           double *d_exit)
{
    double bx = kx > 0 ? CELL_BIAS : (kx < 0 ? -CELL_BIAS : 0.0);
    double by = ky > 0 ? CELL_BIAS : (ky < 0 ? -CELL_BIAS : 0.0);
    double fx = floor(X + bx), fy = floor(Y + by);
    double u0 = X - fx, v0 = Y - fy;
    int64_t c0, c1, r0, r1;
    corners(fx, fy, h, w, &c0, &c1, &r0, &r1);
    float d00 = dflat[off + r0 * w + c0];
    float d10 = dflat[off + r0 * w + c1];
    float d01 = dflat[off + r1 * w + c0];
    float d11 = dflat[off + r1 * w + c1];
    /* the patch's coefficients in float32, as the texels are */
    float a = d00, b = d10 - d00, c = d01 - d00, e = d00 - d10 - d01 + d11;
    *A0 = a + b * u0 + c * v0 + e * u0 * v0;
    *A1 = b * kx + c * ky + e * (u0 * ky + v0 * kx);
    *A2 = e * kx * ky;
    double tx = INFINITY, ty = INFINITY;
    if (kx > 0) tx = (1.0 - u0) / kx;
    else if (kx < 0) tx = -u0 / kx;
    if (ky > 0) ty = (1.0 - v0) / ky;
    else if (ky < 0) ty = -v0 / ky;
    *d_exit = d + fmin2(tx, ty);
}

/* Smallest tau in [0, tau_max] with F0 + F1 tau + F2 tau^2 >= 0, or -1 if none. */
static double first_root(double F0, double F1, double F2, double tau_max)
{
    if (F0 >= 0.0) return 0.0;
    double lim = tau_max * (1.0 + 1e-12) + 1e-12;
    double best = -1.0;
    if (fabs(F2) < 1e-14) {
        if (F1 > 0.0) {
            double t = -F0 / F1;
            if (t <= lim) best = t;
        }
    } else {
        double disc = F1 * F1 - 4.0 * F2 * F0;
        if (disc >= 0.0) {
            double sq = sqrt(disc);
            double q = -0.5 * (F1 + (F1 >= 0.0 ? sq : -sq));
            best = INFINITY;
            if (q != 0.0) {
                double t1 = q / F2, t2 = F0 / q;
                if (t1 >= 0.0 && t1 <= lim && t1 < best) best = t1;
                if (t2 >= 0.0 && t2 <= lim && t2 < best) best = t2;
            }
            if (best == INFINITY) best = -1.0;
        }
    }
    if (best > tau_max) best = tau_max;
    return best;
}

/* Exact first crossing in [d_start, d_end) with the weighted sum of the layers, walking every
 * layer's cell boundaries; -1 if none (1.0 once the ray reaches the deepest depth). */
static double trace_stack_range(const Stack *S, const double *X0, const double *Y0, const double *kx,
                                const double *ky, double d_start, double d_end)
{
    double d = d_start;
    for (int it = 0; it < MAX_ITER; it++) {
        if (d >= 1.0) return 1.0;
        if (d >= d_end) return -1.0;
        double F0 = d, F1 = 1.0, F2 = 0.0;
        double seg = d_end < 1.0 ? d_end : 1.0;
        for (int64_t i = 0; i < S->nl; i++) {
            double A0, A1, A2, de;
            cell_quadratic(S->dflat, S->doff[i], S->dh[i], S->dw[i], X0[i] + kx[i] * d,
                           Y0[i] + ky[i] * d, kx[i], ky[i], d, &A0, &A1, &A2, &de);
            double wgt = S->dwt[i];
            F0 -= wgt * A0;
            F1 -= wgt * A1;
            F2 -= wgt * A2;
            if (de < seg) seg = de;
        }
        double tau = first_root(F0, F1, F2, seg - d);
        if (tau >= 0.0) return d + tau;
        d = seg;
    }
    return d;
}

/* Shallowest depth of the level-`level` node of one layer holding point (X, Y), and the depth at
 * which the ray leaves that node. */
static inline float node_min(const float *mflat, int64_t off, int64_t mw_, int64_t h, int64_t w,
                             int64_t level, double X, double Y, double kx, double ky, double d,
                             double *d_exit)
{
    double bx = kx > 0 ? CELL_BIAS : (kx < 0 ? -CELL_BIAS : 0.0);
    double by = ky > 0 ? CELL_BIAS : (ky < 0 ? -CELL_BIAS : 0.0);
    double fx = floor(X + bx), fy = floor(Y + by);
    int64_t cx = wrap((int64_t)fx, w), cy = wrap((int64_t)fy, h);
    int64_t nx = cx >> level, ny = cy >> level;
    int64_t size = (int64_t)1 << level;
    double x_lo = fx - (double)cx + (double)(nx * size);
    double x_hi = x_lo + (double)size;
    if (x_hi > fx - (double)cx + (double)w) x_hi = fx - (double)cx + (double)w;
    double y_lo = fy - (double)cy + (double)(ny * size);
    double y_hi = y_lo + (double)size;
    if (y_hi > fy - (double)cy + (double)h) y_hi = fy - (double)cy + (double)h;
    double tx = INFINITY, ty = INFINITY;
    if (kx > 0) tx = (x_hi - X) / kx;
    else if (kx < 0) tx = (x_lo - X) / kx;
    if (ky > 0) ty = (y_hi - Y) / ky;
    else if (ky < 0) ty = (y_lo - Y) / ky;
    *d_exit = d + fmin2(tx, ty);
    return mflat[off + ny * mw_ + nx];
}

/* Exact first crossing with a layer stack. With level >= 0, regions where the ray stays above
 * sum_i w_i min_i (each layer's shallowest point in its level-`level` node: a lower bound of the
 * Eq. 2 depth there) are stepped over whole; the rest is walked cell by cell. */
static double trace_stack(const Stack *S, int64_t level, const double *X0, const double *Y0,
                          const double *kx, const double *ky, double d_start)
{
    if (level < 0) return trace_stack_range(S, X0, Y0, kx, ky, d_start, 2.0);
    double d = d_start;
    for (int it = 0; it < MAX_ITER; it++) {
        if (d >= 1.0) return 1.0;
        double bound = 0.0, end = 2.0;
        for (int64_t i = 0; i < S->nl; i++) {
            double e;
            float m = node_min(S->mflat, S->moff[i], S->mw[i], S->dh[i], S->dw[i], level,
                               X0[i] + kx[i] * d, Y0[i] + ky[i] * d, kx[i], ky[i], d, &e);
            bound += S->dwt[i] * m;
            if (e < end) end = e;
        }
        if (d < bound) {
            d = bound < end ? bound : end;
            continue;
        }
        double r = trace_stack_range(S, X0, Y0, kx, ky, d, end);
        if (r >= 0.0) return r;
        d = end;
    }
    return d;
}

/* Exact first crossing with one bilinear layer, by maximum-mipmap traversal. */
static double trace_mip(const Stack *S, double X0, double Y0, double kx, double ky, double d_start)
{
    const float *mflat = S->mflat;
    const int64_t *moff = S->moff, *mw = S->mw;
    int64_t h = S->dh[0], w = S->dw[0], doff = S->doff[0];
    double d = d_start;
    int64_t top = S->nlev - 1;
    if (mflat[moff[top]] > d) d = mflat[moff[top]];  /* nothing is shallower than the global minimum */
    int64_t level = top > 0 ? top - 1 : 0;
    for (int it = 0; it < MAX_ITER; it++) {
        if (d >= 1.0) return 1.0;
        double X = X0 + kx * d, Y = Y0 + ky * d;
        if (level == 0) {
            double A0, A1, A2, de;
            cell_quadratic(S->dflat, doff, h, w, X, Y, kx, ky, d, &A0, &A1, &A2, &de);
            double end = de < 1.0 ? de : 1.0;
            double tau = first_root(d - A0, 1.0 - A1, -A2, end - d);
            if (tau >= 0.0) return d + tau;
            d = de;
            if (top > 0) level = 1;
            continue;
        }
        double d_exit;
        float m = node_min(mflat, moff[level], mw[level], h, w, level, X, Y, kx, ky, d, &d_exit);
        if (d < m) {
            if (m < d_exit) {
                d = m;
                level -= 1;
            } else {
                d = d_exit;
                if (level < top - 1) level += 1;
            }
        } else {
            level -= 1;
        }
    }
    return d;
}

/* Combined bilinear depth (Eq. 2) under the ray at depth parameter d. */
static double depth_at(const Stack *S, const double *X0, const double *Y0, const double *kx,
                       const double *ky, double d)
{
    double tot = 0.0;
    for (int64_t i = 0; i < S->nl; i++) {
        int64_t h = S->dh[i], w = S->dw[i];
        double X = X0[i] + kx[i] * d, Y = Y0[i] + ky[i] * d;
        double fx = floor(X), fy = floor(Y);
        double u = X - fx, v = Y - fy;
        int64_t c0, c1, r0, r1;
        corners(fx, fy, h, w, &c0, &c1, &r0, &r1);
        const float *p = S->dflat + S->doff[i];
        double val = ((1 - u) * (1 - v) * p[r0 * w + c0] + u * (1 - v) * p[r0 * w + c1]
                      + (1 - u) * v * p[r1 * w + c0] + u * v * p[r1 * w + c1]);
        tot += S->dwt[i] * val;
    }
    return tot;
}

/* Linear search from d_start to 1 in `steps` steps, then `refine` bisections. */
static double trace_linear(const Stack *S, const double *X0, const double *Y0, const double *kx,
                           const double *ky, double d_start)
{
    double lo = d_start, hi = 1.0, span = 1.0 - d_start;
    int found = 0;
    for (int64_t i = 1; i <= S->steps; i++) {
        double di = d_start + span * (double)i / (double)S->steps;
        if (di >= depth_at(S, X0, Y0, kx, ky, di)) {
            hi = di;
            found = 1;
            break;
        }
        lo = di;
    }
    if (!found) hi = 1.0;
    for (int64_t k = 0; k < S->refine; k++) {
        double mid = 0.5 * (lo + hi);
        if (mid >= depth_at(S, X0, Y0, kx, ky, mid)) hi = mid;
        else lo = mid;
    }
    return hi;
}

static double trace(const Stack *S, const double *X0, const double *Y0, const double *kx,
                    const double *ky, double d_start)
{
    if (S->mode == 1) return trace_linear(S, X0, Y0, kx, ky, d_start);
    if (S->nl == 1 && S->nlev > 0) return trace_mip(S, X0[0], Y0[0], kx[0], ky[0], d_start);
    double ds = d_start > S->dlow ? d_start : S->dlow;
    /* a stack: nlev - 1 is the pyramid level stored per layer in mflat (nlev = 0: no pyramid) */
    return trace_stack(S, S->nlev - 1, X0, Y0, kx, ky, ds);
}

/* Per-layer cell coordinates of the ray s(d) = s0 + sd d, t(d) = t0 + td d. */
static void ray_coeffs(const Stack *S, double s0, double t0, double sd, double td, double *X0,
                       double *Y0, double *kx, double *ky)
{
    for (int64_t i = 0; i < S->nl; i++) {
        double sc = S->dtile[i];
        double W = (double)S->dw[i], H = (double)S->dh[i];
        X0[i] = s0 * sc * W - 0.5;
        Y0[i] = (1.0 - t0 * sc) * H - 0.5;
        kx[i] = sd * sc * W;
        ky[i] = -td * sc * H;
    }
}

/* ---------------------------------------------------------------- arguments (common.h) */


static int fail_value(const char *msg)
{
    PyErr_SetString(PyExc_ValueError, msg);
    return -1;
}

/* The depth-stack arguments, in the order of mrtool.preview.relief.DepthStack.args() */
#define STACK_SPECS                                                                              \
    {"dflat", 'a', "f", 1, 0}, {"doff", 'a', "q", 1, 0}, {"dh", 'a', "q", 1, 0},                 \
    {"dw", 'a', "q", 1, 0}, {"dwt", 'a', "d", 1, 0}, {"dtile", 'a', "d", 1, 0},                  \
    {"dlow", 'd', NULL, 0, 0}, {"mflat", 'a', "f", 1, 0}, {"moff", 'a', "q", 1, 0},              \
    {"mh", 'a', "q", 1, 0}, {"mw", 'a', "q", 1, 0}, {"nlev", 'i', NULL, 0, 0}
#define N_STACK_SPECS 12

/* Fill S from the 12 stack arguments at a[0..11] and check that every offset and size stays inside
 * its flat array (the front builds them; this keeps a wrong call from reading out of bounds). */
static int stack_from_args(Stack *S, const mr_Arg *a, int mode, long long steps, long long refine)
{
    S->mode = mode;
    S->nl = MR_LEN(a[2]);
    S->dflat = a[0].view.buf;
    S->doff = a[1].view.buf;
    S->dh = a[2].view.buf;
    S->dw = a[3].view.buf;
    S->dwt = a[4].view.buf;
    S->dtile = a[5].view.buf;
    S->dlow = a[6].d;
    S->mflat = a[7].view.buf;
    S->moff = a[8].view.buf;
    S->mh = a[9].view.buf;
    S->mw = a[10].view.buf;
    S->nlev = a[11].i;
    S->steps = steps;
    S->refine = refine;
    if (mode != 0 && mode != 1) return fail_value("search mode must be 0 (exact) or 1 (linear)");
    if (steps < 1 || refine < 0) return fail_value("steps must be >= 1 and refine >= 0");
    if (S->nl < 1) return fail_value("the depth stack has no layer");
    if (MR_LEN(a[1]) != S->nl || MR_LEN(a[3]) != S->nl || MR_LEN(a[4]) != S->nl || MR_LEN(a[5]) != S->nl)
        return fail_value("doff, dh, dw, dwt and dtile need one entry per layer");
    int64_t nd = MR_LEN(a[0]), nm = MR_LEN(a[7]);
    for (int64_t i = 0; i < S->nl; i++) {
        if (S->dh[i] < 1 || S->dw[i] < 1 || S->doff[i] < 0 || S->doff[i] + S->dh[i] * S->dw[i] > nd)
            return fail_value("a depth layer lies outside dflat");
    }
    if (S->nlev < 0) return fail_value("nlev must be >= 0");
    if (S->nlev == 0) return 0;
    if (S->nl == 1) {
        /* one layer: nlev pyramid levels, level l of (mh[l], mw[l]) nodes covering 2^l cells */
        if (MR_LEN(a[8]) < S->nlev || MR_LEN(a[9]) < S->nlev || MR_LEN(a[10]) < S->nlev || S->nlev > 62)
            return fail_value("moff, mh and mw need one entry per pyramid level");
        for (int64_t l = 0; l < S->nlev; l++) {
            int64_t size = (int64_t)1 << l;
            if (S->moff[l] < 0 || S->moff[l] + S->mh[l] * S->mw[l] > nm
                || S->mh[l] * size < S->dh[0] || S->mw[l] * size < S->dw[0])
                return fail_value("a pyramid level lies outside mflat or does not cover the layer");
        }
        if (S->mh[S->nlev - 1] != 1 || S->mw[S->nlev - 1] != 1)
            return fail_value("the pyramid's top level must be a single node");
    } else {
        /* a stack: one level (nlev - 1) per layer */
        int64_t size = (int64_t)1 << (S->nlev - 1);
        if (MR_LEN(a[8]) != S->nl || MR_LEN(a[9]) != S->nl || MR_LEN(a[10]) != S->nl || S->nlev > 62)
            return fail_value("moff, mh and mw need one entry per layer");
        for (int64_t i = 0; i < S->nl; i++)
            if (S->moff[i] < 0 || S->moff[i] + S->mh[i] * S->mw[i] > nm
                || S->mh[i] * size < S->dh[i] || S->mw[i] * size < S->dw[i])
                return fail_value("a layer's pyramid level lies outside mflat or does not cover it");
    }
    return 0;
}

/* ---------------------------------------------------------------- intersect */

static const mr_ArgSpec INTERSECT_SPECS[] = {
    {"mode", 'i', NULL, 0, 0}, STACK_SPECS,
    {"s0", 'a', "d", 1, 0}, {"t0", 'a', "d", 1, 0}, {"sd", 'a', "d", 1, 0}, {"td", 'a', "d", 1, 0},
    {"steps", 'i', NULL, 0, 0}, {"refine", 'i', NULL, 0, 0}, {"out", 'a', "d", 1, 1},
    {"nthreads", 'i', NULL, 0, 0},
};
#define N_INTERSECT MR_NARGS(INTERSECT_SPECS)

static PyObject *py_intersect(PyObject *self, PyObject *args)
{
    (void)self;
    mr_Arg a[N_INTERSECT];
    if (mr_parse_args(args, INTERSECT_SPECS, N_INTERSECT, a) != 0) return NULL;
    const mr_Arg *r = a + 1 + N_STACK_SPECS;
    Stack S;
    if (stack_from_args(&S, a + 1, (int)a[0].i, r[4].i, r[5].i) != 0) goto fail;
    int64_t n = MR_LEN(r[0]);
    if (MR_LEN(r[1]) != n || MR_LEN(r[2]) != n || MR_LEN(r[3]) != n || MR_LEN(r[6]) != n) {
        fail_value("s0, t0, sd, td and out must have the same length");
        goto fail;
    }
    const double *s0 = r[0].view.buf, *t0 = r[1].view.buf, *sd = r[2].view.buf, *td = r[3].view.buf;
    double *out = r[6].view.buf;
    int nthreads = r[7].i < 1 ? 1 : (int)r[7].i;
    (void)nthreads;
    int64_t nl = S.nl;
    Py_BEGIN_ALLOW_THREADS
    MR_OMP_FOR(nthreads)
    for (int64_t k = 0; k < n; k++) {
        double co[4 * nl];
        double *X0 = co, *Y0 = co + nl, *kx = co + 2 * nl, *ky = co + 3 * nl;
        ray_coeffs(&S, s0[k], t0[k], sd[k], td[k], X0, Y0, kx, ky);
        out[k] = trace(&S, X0, Y0, kx, ky, 0.0);
    }
    Py_END_ALLOW_THREADS
    return mr_return(a, N_INTERSECT, 1);
fail:
    return mr_return(a, N_INTERSECT, 0);
}

/* ---------------------------------------------------------------- render */

/* Bilinear, wrapped lookup of a 3-channel level at texture point (s, t); adds o3 times it into out. */
static inline void bilerp3(const float *flat, int64_t off, int64_t h, int64_t w, double s, double t,
                           double *out, double o3)
{
    double x = s * (double)w - 0.5, y = (1.0 - t) * (double)h - 0.5;
    double fx = floor(x), fy = floor(y);
    double u = x - fx, v = y - fy;
    int64_t c0, c1, r0, r1;
    corners(fx, fy, h, w, &c0, &c1, &r0, &r1);
    double w00 = (1 - u) * (1 - v) * o3, w10 = u * (1 - v) * o3;
    double w01 = (1 - u) * v * o3, w11 = u * v * o3;
    const float *p = flat + off;
    for (int ch = 0; ch < 3; ch++)
        out[ch] += (w00 * p[(r0 * w + c0) * 3 + ch] + w10 * p[(r0 * w + c1) * 3 + ch]
                    + w01 * p[(r1 * w + c0) * 3 + ch] + w11 * p[(r1 * w + c1) * 3 + ch]);
}

/* Trilinear (mip-mapped) lookup: out = 3 channels at (s, t) for level of detail lod. offs, hs, ws:
 * the levels' offsets and sizes; nlev levels. */
static void trilerp3(const float *flat, const int64_t *offs, const int64_t *hs, const int64_t *ws,
                     int64_t nlev, double s, double t, double lod, double *out)
{
    out[0] = out[1] = out[2] = 0.0;
    if (!(lod > 0.0)) {
        bilerp3(flat, offs[0], hs[0], ws[0], s, t, out, 1.0);
        return;
    }
    if (lod >= (double)(nlev - 1)) {
        int64_t k = nlev - 1;
        bilerp3(flat, offs[k], hs[k], ws[k], s, t, out, 1.0);
        return;
    }
    int64_t k = (int64_t)lod;
    double f = lod - (double)k;
    bilerp3(flat, offs[k], hs[k], ws[k], s, t, out, 1.0 - f);
    bilerp3(flat, offs[k + 1], hs[k + 1], ws[k + 1], s, t, out, f);
}

/* out = (a, b, c) with a T + b B + c N = v (Cramer's rule); 0 if singular. */
static int solve3(const double *T, const double *B, const double *N, const double *v, double *out)
{
    double det = (T[0] * (B[1] * N[2] - B[2] * N[1]) - B[0] * (T[1] * N[2] - T[2] * N[1])
                  + N[0] * (T[1] * B[2] - T[2] * B[1]));
    if (fabs(det) < 1e-300) return 0;
    double inv = 1.0 / det;
    out[0] = (v[0] * (B[1] * N[2] - B[2] * N[1]) - B[0] * (v[1] * N[2] - v[2] * N[1])
              + N[0] * (v[1] * B[2] - v[2] * B[1])) * inv;
    out[1] = (T[0] * (v[1] * N[2] - v[2] * N[1]) - v[0] * (T[1] * N[2] - T[2] * N[1])
              + N[0] * (T[1] * v[2] - T[2] * v[1])) * inv;
    out[2] = (T[0] * (B[1] * v[2] - B[2] * v[1]) - B[0] * (T[1] * v[2] - T[2] * v[1])
              + v[0] * (T[1] * B[2] - T[2] * B[1])) * inv;
    return 1;
}

/* Barycentrics of where the ray o + l (dx, dy, dz) meets the plane of triangle (a, b, c)
 * (Moller-Trumbore; extrapolated outside the triangle). 0 if the ray is parallel to it. */
static int bary(const double *pos, int64_t a, int64_t b, int64_t c, const double *o, double dx,
                double dy, double dz, double *out)
{
    const double *A = pos + 3 * a, *Bv = pos + 3 * b, *Cv = pos + 3 * c;
    double e1x = Bv[0] - A[0], e1y = Bv[1] - A[1], e1z = Bv[2] - A[2];
    double e2x = Cv[0] - A[0], e2y = Cv[1] - A[1], e2z = Cv[2] - A[2];
    double qx = dy * e2z - dz * e2y, qy = dz * e2x - dx * e2z, qz = dx * e2y - dy * e2x;
    double det = e1x * qx + e1y * qy + e1z * qz;
    if (det == 0.0 || !isfinite(det)) return 0;
    double inv = 1.0 / det;
    double tx = o[0] - A[0], ty = o[1] - A[1], tz = o[2] - A[2];
    double u = (tx * qx + ty * qy + tz * qz) * inv;
    double rx = ty * e1z - tz * e1y, ry = tz * e1x - tx * e1z, rz = tx * e1y - ty * e1x;
    double v = (dx * rx + dy * ry + dz * rz) * inv;
    out[0] = 1.0 - u - v;
    out[1] = u;
    out[2] = v;
    return 1;
}

/* sin(horizon elevation) at texture point (s, t) (bilinear, wrapped) and azimuth az in units of
 * 45 degrees, [0, 8) (linear between the two nearest of the map's 8 azimuths); hz (h, w, 8) from
 * mrtool.ao.bake_ao_outputs. */
static double horizon_at(const float *hz, int64_t h, int64_t w, double s, double t, double az)
{
    double fa0 = floor(az);
    int64_t m0 = (int64_t)fa0;
    double fa = az - (double)m0;
    m0 = wrap(m0, 8);
    int64_t m1 = (m0 + 1) % 8;
    double x = s * (double)w - 0.5, y = (1.0 - t) * (double)h - 0.5;
    double fx = floor(x), fy = floor(y);
    double u = x - fx, v = y - fy;
    int64_t c0, c1, r0, r1;
    corners(fx, fy, h, w, &c0, &c1, &r0, &r1);
    double out = 0.0;
    int64_t ms[2] = {m0, m1};
    double wms[2] = {1.0 - fa, fa};
    for (int q = 0; q < 2; q++) {
        int64_t m = ms[q];
        out += wms[q] * ((1 - u) * (1 - v) * hz[(r0 * w + c0) * 8 + m] + u * (1 - v) * hz[(r0 * w + c1) * 8 + m]
                         + (1 - u) * v * hz[(r1 * w + c0) * 8 + m] + u * v * hz[(r1 * w + c1) * 8 + m]);
    }
    return out;
}

static const mr_ArgSpec RENDER_SPECS[] = {
    /* the scene: triangle index per pixel, mesh, camera, light */
    {"tri_id", 'a', "i", 2, 0}, {"pos", 'a', "d", 2, 0}, {"eye", 'a', "d", 1, 0},
    {"tris", 'a', "i", 2, 0}, {"uv", 'a', "d", 2, 0}, {"tan", 'a', "d", 2, 0},
    {"bit", 'a', "d", 2, 0}, {"nor", 'a', "d", 2, 0}, {"cam_r", 'a', "d", 1, 0},
    {"cam_u", 'a', "d", 1, 0}, {"cam_f", 'a', "d", 1, 0}, {"tanx", 'd', NULL, 0, 0},
    {"tany", 'd', NULL, 0, 0}, {"light", 'a', "d", 1, 0},
    /* the relief: search mode, depth stack, shading stack, colour pyramid */
    {"mode", 'i', NULL, 0, 0}, STACK_SPECS,
    {"sflat", 'a', "f", 1, 0}, {"soff", 'a', "q", 2, 0}, {"sh", 'a', "q", 2, 0},
    {"sw", 'a', "q", 2, 0}, {"snlev", 'a', "q", 1, 0}, {"stile", 'a', "d", 1, 0},
    {"swn", 'a', "d", 1, 0}, {"sk", 'a', "d", 1, 0}, {"sao", 'a', "d", 1, 0},
    {"cflat", 'a', "f", 1, 0}, {"coff", 'a', "q", 1, 0}, {"ch", 'a', "q", 1, 0},
    {"cw", 'a', "q", 1, 0}, {"cnlev", 'i', NULL, 0, 0},
    {"depth_scale", 'd', NULL, 0, 0}, {"tile", 'd', NULL, 0, 0}, {"steps", 'i', NULL, 0, 0},
    {"refine", 'i', NULL, 0, 0},
    /* what to compute */
    {"use_shadows", 'i', NULL, 0, 0}, {"use_ao", 'i', NULL, 0, 0},
    /* shading constants (mrtool.preview.shading) */
    {"ambient", 'd', NULL, 0, 0}, {"diffuse", 'd', NULL, 0, 0}, {"specular", 'd', NULL, 0, 0},
    {"shininess", 'd', NULL, 0, 0}, {"shadow_bias", 'd', NULL, 0, 0}, {"min_cos", 'd', NULL, 0, 0},
    {"background", 'd', NULL, 0, 0},
    /* outputs, the horizon map, threads */
    {"rgb", 'a', "f", 3, 1}, {"aov", 'a', "f", 3, 1}, {"counters", 'a', "q", 2, 1},
    {"hmap", 'a', "f", 3, 0}, {"nthreads", 'i', NULL, 0, 0},
};
#define N_RENDER MR_NARGS(RENDER_SPECS)

typedef struct {
    const int32_t *tri_id, *tris;
    const double *pos, *eye, *uv, *tan, *bit, *nor, *cam_r, *cam_u, *cam_f, *light;
    double tanx, tany;
    const float *sflat;
    const int64_t *soff, *sh, *sw, *snlev;
    const double *stile, *swn, *sk, *sao;
    int64_t ns, smaxlev;
    const float *cflat;
    const int64_t *coff, *ch, *cw;
    int64_t cnlev;
    double depth_scale, tile;
    int use_shadows, use_ao;
    double ambient, diffuse, specular, shininess, shadow_bias, min_cos, background;
    float *rgb, *aov;
    int64_t *counters;
    const float *hmap;
    int64_t hh, hw;
    int64_t h, w;
} Scene;

static inline void background_pixel(const Scene *P, int64_t i, int64_t j)
{
    float *px = P->rgb + (i * P->w + j) * 3, *ao = P->aov + (i * P->w + j) * 4;
    for (int q = 0; q < 3; q++) px[q] = (float)P->background;
    for (int q = 0; q < 4; q++) ao[q] = 0.0f;
}

/* Shade row i: relief intersection, self-shadow, normal (Eq. 1), AO (Eq. 6), colour. */
static void render_row(const Scene *P, const Stack *S, int64_t i, double *co)
{
    int64_t h = P->h, w = P->w, nl = S->nl;
    double *X0 = co, *Y0 = co + nl, *kx = co + 2 * nl, *ky = co + 3 * nl;
    double bc[3], bc1[3], T[3], B[3], N[3], D[3], sol[3], lsol[3], smp[3], nts[3];
    const double *uv = P->uv, *cam_r = P->cam_r, *cam_u = P->cam_u, *light = P->light;
    int64_t n_shadow = 0, n_shaded = 0;
    for (int64_t j = 0; j < w; j++) {
        int64_t f = P->tri_id[i * w + j];
        if (f < 0) {
            background_pixel(P, i, j);
            continue;
        }
        n_shaded += 1;
        int64_t a = P->tris[3 * f], b = P->tris[3 * f + 1], c = P->tris[3 * f + 2];
        double px = (double)j + 0.5, py = (double)i + 0.5;
        /* the view ray through the pixel centre, and its neighbours' for texture derivatives */
        double xx = (2.0 * px / (double)w - 1.0) * P->tanx;
        double yy = (1.0 - 2.0 * py / (double)h) * P->tany;
        for (int q = 0; q < 3; q++) D[q] = P->cam_f[q] + xx * cam_r[q] + yy * cam_u[q];
        if (!bary(P->pos, a, b, c, P->eye, D[0], D[1], D[2], bc)) {
            background_pixel(P, i, j);
            continue;
        }
        double s0 = (bc[0] * uv[2 * a] + bc[1] * uv[2 * b] + bc[2] * uv[2 * c]) * P->tile;
        double t0 = (bc[0] * uv[2 * a + 1] + bc[1] * uv[2 * b + 1] + bc[2] * uv[2 * c + 1]) * P->tile;
        double dsx = 0.0, dtx = 0.0, dsy = 0.0, dty = 0.0;
        double ex = 2.0 * P->tanx / (double)w;
        if (bary(P->pos, a, b, c, P->eye, D[0] + ex * cam_r[0], D[1] + ex * cam_r[1],
                 D[2] + ex * cam_r[2], bc1)) {
            dsx = (bc1[0] * uv[2 * a] + bc1[1] * uv[2 * b] + bc1[2] * uv[2 * c]) * P->tile - s0;
            dtx = (bc1[0] * uv[2 * a + 1] + bc1[1] * uv[2 * b + 1] + bc1[2] * uv[2 * c + 1]) * P->tile - t0;
        }
        double ey = -2.0 * P->tany / (double)h;
        if (bary(P->pos, a, b, c, P->eye, D[0] + ey * cam_u[0], D[1] + ey * cam_u[1],
                 D[2] + ey * cam_u[2], bc1)) {
            dsy = (bc1[0] * uv[2 * a] + bc1[1] * uv[2 * b] + bc1[2] * uv[2 * c]) * P->tile - s0;
            dty = (bc1[0] * uv[2 * a + 1] + bc1[1] * uv[2 * b + 1] + bc1[2] * uv[2 * c + 1]) * P->tile - t0;
        }
        double rho = sqrt(fmax2(dsx * dsx + dtx * dtx, dsy * dsy + dty * dty));
        for (int q = 0; q < 3; q++) {
            T[q] = (bc[0] * P->tan[3 * a + q] + bc[1] * P->tan[3 * b + q] + bc[2] * P->tan[3 * c + q]) / P->tile;
            B[q] = (bc[0] * P->bit[3 * a + q] + bc[1] * P->bit[3 * b + q] + bc[2] * P->bit[3 * c + q]) / P->tile;
            N[q] = bc[0] * P->nor[3 * a + q] + bc[1] * P->nor[3 * b + q] + bc[2] * P->nor[3 * c + q];
        }
        double nn = sqrt(N[0] * N[0] + N[1] * N[1] + N[2] * N[2]);
        double dn = sqrt(D[0] * D[0] + D[1] * D[1] + D[2] * D[2]);
        for (int q = 0; q < 3; q++) {
            D[q] /= dn;
            N[q] /= nn;
        }
        if (D[0] * N[0] + D[1] * N[1] + D[2] * N[2] > 0.0)
            for (int q = 0; q < 3; q++) N[q] = -N[q];  /* a back face: the relief lies behind it */
        /* texture scale along the normal: the relief's unit of depth is one texture unit */
        double cx_ = T[1] * B[2] - T[2] * B[1];
        double cy_ = T[2] * B[0] - T[0] * B[2];
        double cz_ = T[0] * B[1] - T[1] * B[0];
        double L = sqrt(sqrt(cx_ * cx_ + cy_ * cy_ + cz_ * cz_));
        for (int q = 0; q < 3; q++) N[q] *= L;
        if (!solve3(T, B, N, D, sol)) {
            background_pixel(P, i, j);
            continue;
        }
        /* sol = (ds, dt, dn) per unit ray length in texture units; dn < 0 goes into the relief */
        double dnrm = sol[2];
        double lim = -P->min_cos * sqrt(sol[0] * sol[0] + sol[1] * sol[1] + dnrm * dnrm);
        if (dnrm > lim) dnrm = lim;  /* grazing (or interpolated-normal back-facing) ray */
        double sd = -sol[0] * P->depth_scale / dnrm;
        double td = -sol[1] * P->depth_scale / dnrm;
        ray_coeffs(S, s0, t0, sd, td, X0, Y0, kx, ky);
        double dhit = trace(S, X0, Y0, kx, ky, 0.0);
        double sh_ = s0 + sd * dhit, th_ = t0 + td * dhit;
        float *aov = P->aov + (i * w + j) * 4;
        aov[0] = (float)sh_;
        aov[1] = (float)th_;
        aov[2] = (float)dhit;
        aov[3] = 1.0f;
        /* normal (Eq. 1) and AO (Eq. 6 per layer, multiplied) at the hit */
        nts[0] = nts[1] = nts[2] = 0.0;
        double ao = 1.0;
        for (int64_t li = 0; li < P->ns; li++) {
            const int64_t *lh = P->sh + li * P->smaxlev, *lw = P->sw + li * P->smaxlev;
            double sc = P->stile[li];
            double side = (double)(lw[0] > lh[0] ? lw[0] : lh[0]);
            double lod = log2(fmax2(rho * sc * side, 1e-12));
            trilerp3(P->sflat, P->soff + li * P->smaxlev, lh, lw, P->snlev[li], sh_ * sc, th_ * sc,
                     lod, smp);
            double nx = smp[0], ny = smp[1];
            double nz = sqrt(fmax2(0.0, 1.0 - nx * nx - ny * ny));
            double k = P->sk[li];
            nx *= k;
            ny *= k;
            double ln = sqrt(nx * nx + ny * ny + nz * nz);
            if (ln > 0.0) {
                double wn = P->swn[li] / ln;
                nts[0] += wn * nx;
                nts[1] += wn * ny;
                nts[2] += wn * nz;
            }
            if (P->use_ao && P->sao[li] > 0.0) ao *= smp[2];  /* AO maps arrive rescaled (Eq. 6) */
        }
        /* tangent frame, orthonormalised (Gram-Schmidt), for the shading normal */
        nn = sqrt(N[0] * N[0] + N[1] * N[1] + N[2] * N[2]);
        double n0 = N[0] / nn, n1 = N[1] / nn, n2 = N[2] / nn;
        double td_ = T[0] * n0 + T[1] * n1 + T[2] * n2;
        double t0_ = T[0] - td_ * n0, t1_ = T[1] - td_ * n1, t2_ = T[2] - td_ * n2;
        double tl = sqrt(t0_ * t0_ + t1_ * t1_ + t2_ * t2_);
        if (tl > 0.0) {
            t0_ /= tl;
            t1_ /= tl;
            t2_ /= tl;
        }
        double b0 = n1 * t2_ - n2 * t1_, b1 = n2 * t0_ - n0 * t2_, b2 = n0 * t1_ - n1 * t0_;
        if (b0 * B[0] + b1 * B[1] + b2 * B[2] < 0.0) {
            b0 = -b0;
            b1 = -b1;
            b2 = -b2;
        }
        double wx = nts[0] * t0_ + nts[1] * b0 + nts[2] * n0;
        double wy = nts[0] * t1_ + nts[1] * b1 + nts[2] * n1;
        double wz = nts[0] * t2_ + nts[1] * b2 + nts[2] * n2;
        double wl = sqrt(wx * wx + wy * wy + wz * wz);
        if (wl > 0.0) {
            wx /= wl;
            wy /= wl;
            wz /= wl;
        } else {
            wx = n0;
            wy = n1;
            wz = n2;
        }
        double ndl = wx * light[0] + wy * light[1] + wz * light[2];
        double vis = 0.0;
        if (ndl > 0.0) {
            vis = 1.0;
            if (P->use_shadows == 2 && solve3(T, B, N, light, lsol)) {
                if (lsol[2] <= 0.0) {
                    vis = 0.0;
                } else if (dhit > P->shadow_bias) {  /* as for rays: nothing is above the top */
                    /* the light in texture units (s, t, depth): the horizon map's frame */
                    double ll = sqrt(lsol[0] * lsol[0] + lsol[1] * lsol[1] + lsol[2] * lsol[2]);
                    double az = atan2(lsol[1], lsol[0]) / (0.25 * M_PI);
                    if (az < 0.0) az += 8.0;
                    n_shadow += 1;
                    if (lsol[2] / ll < horizon_at(P->hmap, P->hh, P->hw, sh_, th_, az)) vis = 0.0;
                }
            } else if (P->use_shadows == 1 && solve3(T, B, N, light, lsol)) {
                if (lsol[2] <= 0.0) {
                    vis = 0.0;  /* the light is below the polygon: the relief cannot see it */
                } else if (dhit > P->shadow_bias) {
                    /* from where the light ray enters the relief (d = 0) back to the hit */
                    double sl = -lsol[0] * P->depth_scale / lsol[2];
                    double tl2 = -lsol[1] * P->depth_scale / lsol[2];
                    double se = sh_ - sl * dhit, te = th_ - tl2 * dhit;
                    ray_coeffs(S, se, te, sl, tl2, X0, Y0, kx, ky);
                    double dl = trace(S, X0, Y0, kx, ky, 0.0);
                    n_shadow += 1;
                    if (dl < dhit - P->shadow_bias) vis = 0.0;
                }
            }
        }
        double spec = 0.0;
        if (vis > 0.0) {
            double hx = light[0] - D[0], hy = light[1] - D[1], hz = light[2] - D[2];
            double hl = sqrt(hx * hx + hy * hy + hz * hz);
            if (hl > 0.0) {
                double ndh = (wx * hx + wy * hy + wz * hz) / hl;
                if (ndh > 0.0) spec = P->specular * pow(ndh, P->shininess);
            }
        }
        double cside = (double)(P->cw[0] > P->ch[0] ? P->cw[0] : P->ch[0]);
        double lodc = log2(fmax2(rho * cside, 1e-12));
        trilerp3(P->cflat, P->coff, P->ch, P->cw, P->cnlev, sh_, th_, lodc, smp);
        double lit = P->ambient * ao + P->diffuse * ndl * vis;
        float *px3 = P->rgb + (i * w + j) * 3;
        for (int q = 0; q < 3; q++) px3[q] = (float)(smp[q] * lit + spec);
    }
    P->counters[2 * i] = n_shadow;
    P->counters[2 * i + 1] = n_shaded;
}

static PyObject *py_render(PyObject *self, PyObject *args)
{
    (void)self;
    mr_Arg a[N_RENDER];
    if (mr_parse_args(args, RENDER_SPECS, N_RENDER, a) != 0) return NULL;
    /* indices into RENDER_SPECS */
    enum { TRI_ID, POS, EYE, TRIS, UV, TAN, BIT, NOR, CAM_R, CAM_U, CAM_F, TANX, TANY, LIGHT, MODE,
           STACK0, SFLAT = STACK0 + N_STACK_SPECS, SOFF, SH, SW, SNLEV, STILE, SWN, SK, SAO, CFLAT,
           COFF, CH, CW, CNLEV, DEPTH_SCALE, TILE, STEPS, REFINE, USE_SHADOWS, USE_AO, AMBIENT,
           DIFFUSE, SPECULAR, SHININESS, SHADOW_BIAS, MIN_COS, BACKGROUND, RGB, AOV, COUNTERS,
           HMAP, NTHREADS, N_ARGS };
    Stack S;
    Scene P;
    if (N_ARGS != N_RENDER) {
        fail_value("render: argument table out of step");
        goto fail;
    }
    if (stack_from_args(&S, a + STACK0, (int)a[MODE].i, a[STEPS].i, a[REFINE].i) != 0) goto fail;
    P.h = MR_SHAPE(a[TRI_ID], 0);
    P.w = MR_SHAPE(a[TRI_ID], 1);
    int64_t nv = MR_SHAPE(a[POS], 0), nt = MR_SHAPE(a[TRIS], 0);
    if (MR_SHAPE(a[POS], 1) != 3 || MR_SHAPE(a[TRIS], 1) != 3 || MR_SHAPE(a[UV], 0) != nv || MR_SHAPE(a[UV], 1) != 2
        || MR_SHAPE(a[TAN], 0) != nv || MR_SHAPE(a[TAN], 1) != 3 || MR_SHAPE(a[BIT], 0) != nv
        || MR_SHAPE(a[BIT], 1) != 3 || MR_SHAPE(a[NOR], 0) != nv || MR_SHAPE(a[NOR], 1) != 3) {
        fail_value("render: the mesh arrays disagree (positions (V, 3), uv (V, 2), frames (V, 3), triangles (F, 3))");
        goto fail;
    }
    if (MR_LEN(a[EYE]) != 3 || MR_LEN(a[CAM_R]) != 3 || MR_LEN(a[CAM_U]) != 3 || MR_LEN(a[CAM_F]) != 3
        || MR_LEN(a[LIGHT]) != 3) {
        fail_value("render: eye, camera basis and light are 3-vectors");
        goto fail;
    }
    P.tris = a[TRIS].view.buf;
    for (int64_t k = 0; k < 3 * nt; k++)
        if (P.tris[k] < 0 || P.tris[k] >= nv) {
            fail_value("render: a triangle names a vertex that does not exist");
            goto fail;
        }
    P.tri_id = a[TRI_ID].view.buf;
    for (int64_t k = 0; k < P.h * P.w; k++)
        if (P.tri_id[k] >= nt) {
            fail_value("render: tri_id names a triangle that does not exist");
            goto fail;
        }
    if (MR_SHAPE(a[RGB], 0) != P.h || MR_SHAPE(a[RGB], 1) != P.w || MR_SHAPE(a[RGB], 2) != 3
        || MR_SHAPE(a[AOV], 0) != P.h || MR_SHAPE(a[AOV], 1) != P.w || MR_SHAPE(a[AOV], 2) != 4
        || MR_SHAPE(a[COUNTERS], 0) != P.h || MR_SHAPE(a[COUNTERS], 1) != 2) {
        fail_value("render: rgb (H, W, 3), aov (H, W, 4) and counters (H, 2) must match tri_id (H, W)");
        goto fail;
    }
    /* the shading stack: ns layers of up to smaxlev levels of 3-channel texels */
    P.ns = MR_SHAPE(a[SOFF], 0);
    P.smaxlev = MR_SHAPE(a[SOFF], 1);
    if (P.ns < 1 || MR_SHAPE(a[SH], 0) != P.ns || MR_SHAPE(a[SW], 0) != P.ns || MR_SHAPE(a[SH], 1) != P.smaxlev
        || MR_SHAPE(a[SW], 1) != P.smaxlev || MR_LEN(a[SNLEV]) != P.ns || MR_LEN(a[STILE]) != P.ns
        || MR_LEN(a[SWN]) != P.ns || MR_LEN(a[SK]) != P.ns || MR_LEN(a[SAO]) != P.ns) {
        fail_value("render: the shading stack's arrays disagree on its layers");
        goto fail;
    }
    P.sflat = a[SFLAT].view.buf;
    P.soff = a[SOFF].view.buf;
    P.sh = a[SH].view.buf;
    P.sw = a[SW].view.buf;
    P.snlev = a[SNLEV].view.buf;
    for (int64_t li = 0; li < P.ns; li++) {
        if (P.snlev[li] < 1 || P.snlev[li] > P.smaxlev) {
            fail_value("render: a shading layer's level count is out of range");
            goto fail;
        }
        for (int64_t k = 0; k < P.snlev[li]; k++) {
            int64_t o = P.soff[li * P.smaxlev + k], lh = P.sh[li * P.smaxlev + k], lw = P.sw[li * P.smaxlev + k];
            if (o < 0 || lh < 1 || lw < 1 || o + lh * lw * 3 > MR_LEN(a[SFLAT])) {
                fail_value("render: a shading level lies outside sflat");
                goto fail;
            }
        }
    }
    P.stile = a[STILE].view.buf;
    P.swn = a[SWN].view.buf;
    P.sk = a[SK].view.buf;
    P.sao = a[SAO].view.buf;
    P.cflat = a[CFLAT].view.buf;
    P.coff = a[COFF].view.buf;
    P.ch = a[CH].view.buf;
    P.cw = a[CW].view.buf;
    P.cnlev = a[CNLEV].i;
    if (P.cnlev < 1 || MR_LEN(a[COFF]) < P.cnlev || MR_LEN(a[CH]) < P.cnlev || MR_LEN(a[CW]) < P.cnlev) {
        fail_value("render: the colour pyramid needs cnlev >= 1 levels");
        goto fail;
    }
    for (int64_t k = 0; k < P.cnlev; k++)
        if (P.coff[k] < 0 || P.ch[k] < 1 || P.cw[k] < 1 || P.coff[k] + P.ch[k] * P.cw[k] * 3 > MR_LEN(a[CFLAT])) {
            fail_value("render: a colour level lies outside cflat");
            goto fail;
        }
    P.hmap = a[HMAP].view.buf;
    P.hh = MR_SHAPE(a[HMAP], 0);
    P.hw = MR_SHAPE(a[HMAP], 1);
    P.use_shadows = (int)a[USE_SHADOWS].i;
    if (P.use_shadows < 0 || P.use_shadows > 2
        || (P.use_shadows == 2 && (P.hh < 1 || P.hw < 1 || MR_SHAPE(a[HMAP], 2) != 8))) {
        fail_value("render: use_shadows is 0, 1 or 2 (2 needs an (H, W, 8) horizon map)");
        goto fail;
    }
    P.pos = a[POS].view.buf;
    P.eye = a[EYE].view.buf;
    P.uv = a[UV].view.buf;
    P.tan = a[TAN].view.buf;
    P.bit = a[BIT].view.buf;
    P.nor = a[NOR].view.buf;
    P.cam_r = a[CAM_R].view.buf;
    P.cam_u = a[CAM_U].view.buf;
    P.cam_f = a[CAM_F].view.buf;
    P.light = a[LIGHT].view.buf;
    P.tanx = a[TANX].d;
    P.tany = a[TANY].d;
    P.depth_scale = a[DEPTH_SCALE].d;
    P.tile = a[TILE].d;
    P.use_ao = a[USE_AO].i != 0;
    P.ambient = a[AMBIENT].d;
    P.diffuse = a[DIFFUSE].d;
    P.specular = a[SPECULAR].d;
    P.shininess = a[SHININESS].d;
    P.shadow_bias = a[SHADOW_BIAS].d;
    P.min_cos = a[MIN_COS].d;
    P.background = a[BACKGROUND].d;
    P.rgb = a[RGB].view.buf;
    P.aov = a[AOV].view.buf;
    P.counters = a[COUNTERS].view.buf;
    int nthreads = a[NTHREADS].i < 1 ? 1 : (int)a[NTHREADS].i;
    (void)nthreads;
    int64_t nl = S.nl, h = P.h;
    Py_BEGIN_ALLOW_THREADS
    MR_OMP_FOR(nthreads)
    for (int64_t i = 0; i < h; i++) {
        double co[4 * nl];
        render_row(&P, &S, i, co);
    }
    Py_END_ALLOW_THREADS
    return mr_return(a, N_RENDER, 1);
fail:
    return mr_return(a, N_RENDER, 0);
}

static PyObject *py_openmp(PyObject *self, PyObject *unused)
{
    (void)self;
    (void)unused;
    return PyBool_FromLong(mr_have_openmp());
}

static PyMethodDef methods[] = {
    {"intersect", py_intersect, METH_VARARGS,
     "intersect(mode, *depth_stack, s0, t0, sd, td, steps, refine, out, nthreads): hit depth of each "
     "ray against the depth stack (mrtool.preview.relief.intersect)."},
    {"render", py_render, METH_VARARGS,
     "render(tri_id, *scene, mode, *depth_stack, *shade_stack, *colour, depth_scale, tile, steps, "
     "refine, use_shadows, use_ao, *constants, rgb, aov, counters, hmap, nthreads): shade every "
     "pixel (mrtool.preview.relief.ReliefShader)."},
    {"openmp", py_openmp, METH_NOARGS,
     "openmp(): True when this build runs the kernels on several threads (OpenMP)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "mrtool._native.relief",
                                    "The relief renderer's kernels (mrtool.preview.relief).", -1,
                                    methods};

PyMODINIT_FUNC PyInit_relief(void)
{
    return PyModule_Create(&module);
}
