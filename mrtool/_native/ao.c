/* The AO kernels behind mrtool.ao (paper Section IV; docs/ao.md has the method and measurements).
 *
 * Never the API: every function here sits behind one Python function in mrtool/ao.py, which
 * validates and lays out the arrays (C-contiguous, the dtypes named below) and passes the thread
 * count from mrtool.threads. Each kernel releases the GIL while it runs.
 *
 * Frame used by the sweeps ("oriented frame"): a 2-D array A (h, w) of surface heights, float32,
 * read as the interior of its toroidally padded copy Ap (h + 2 pad, w + 2 pad): A[r][c] is
 * Ap[r + pad][c + pad]. The view direction moves one column per step (towards increasing columns,
 * or decreasing ones when `flip` is set) and k / w rows per step, |k| <= w. After w steps the line
 * has moved exactly k rows, so it closes on the torus. The map's rows stay rows; for y-major
 * azimuths the caller passes the transposed map.
 *
 * Every result is computed in a fixed order whatever the thread count: an azimuth is swept whole
 * by one thread into its own slab, and each texel's sums are added in the same order, so the
 * output is the same bytes for any thread count (tests/test_ao.py).
 *
 * Arithmetic: line heights are rounded to float32 (the line-order scratch is half the size and all
 * sweeps give the same bytes); the hull and its tangents are float64 (positions are whole steps,
 * exact in a double); the near field is float32 up to its last step, which is float64. No
 * -ffast-math (setup.py): the comparisons and roundings are IEEE's.
 */
#include "common.h"

#include <math.h>
#include <stdint.h>
#include <stdlib.h>

/* Fixed-point scale for the polygon sums: every term w_j r_j r_{j+1} (<= 1) is rounded to a
 * multiple of 2**-28 and summed in int32. Integer addition is associative, so partial sums over
 * any split of the azimuths add up to exactly the local bake, whatever the thread count. The
 * weights sin(dphi) sum to at most 2 pi, so a texel's sum stays below 2 pi 2**28 + D / 2 < 2**31
 * for any D <= 4096; each term is off by at most 2**-29 (1.9e-9), far below float32's step near 1
 * (6e-8) times the weights' sum. int32 halves the memory. */
#define FIXED_SCALE 268435456.0
/* Columns per strip in shear(): 1 KiB of each row per strip (float32). Measured at 4096 (numba
 * kernels): 16 columns (one cache line) left the reads latency-bound, 10 ns per texel; 256 keeps
 * a few rows' worth of lines in flight and the window of rows read still fits the L2 cache. */
#define SHEAR_STRIP 256
/* Columns per strip in unshear(): its buffer is h x UNSHEAR_STRIP float32 per worker. */
#define UNSHEAR_STRIP 64
/* Texels per chunk of a row in near(): 9 stencil rows of 512 float32 stay in L1. */
#define NEAR_CHUNK 512
/* Tile edge of accumulate() and horizon_sines(): two float32 tiles of 16 KiB stay in L1. */
#define ACC_TILE 64

typedef int64_t i64;

/* The vector loops (near field) compiled twice, for AVX2 and for the baseline, picked at load time
 * (GCC's target_clones; glibc's ifunc). The same IEEE operations in the same order either way: no
 * FMA contraction under -std=c99, so the bytes do not depend on the CPU. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__) && !defined(MR_NO_CLONES)
#define MR_CLONES __attribute__((target_clones("avx2", "default")))
#else
#define MR_CLONES
#endif

static inline i64 floordiv(i64 a, i64 b) { i64 q = a / b; return (a % b != 0 && ((a < 0) != (b < 0))) ? q - 1 : q; }
static inline i64 floormod(i64 a, i64 b) { i64 m = a % b; return (m != 0 && ((m < 0) != (b < 0))) ? m + b : m; }
static inline i64 imin(i64 a, i64 b) { return a < b ? a : b; }

static i64 gcd64(i64 a, i64 b)
{
    a = a < 0 ? -a : a;
    b = b < 0 ? -b : b;
    while (b) { i64 t = a % b; a = b; b = t; }
    return a;
}

/* One frame: padded heights and the interior's size. */
typedef struct {
    const float *Ap;
    i64 h, w, pad, ws; /* ws: row stride of Ap (w + 2 pad) */
} Frame;

static inline const float *A_row(const Frame *F, i64 r) { return F->Ap + (r + F->pad) * F->ws + F->pad; }

/* Per-step tables of the line family y = r + (c k + off) / w (each w entries): flm[c] = floor((c k +
 * off) / w) wrapped to [0, h) and fr[c] its fraction (the two rows the line crosses at step c, and
 * the bilinear weight between them); rnm[c] = the nearest row offset, wrapped: the texel (r +
 * rnm[c], c) observes on the line of row r. off: the family's offset in w-ths of a row (0 for the
 * AO's lines; fine horizon sweeps run several offsets so that every texel lies on a line). nearest:
 * read texel centres on digital lines instead (a measurement knob, docs/ao.md). */
static void line_tables(i64 h, i64 w, i64 k, i64 off, int nearest, i64 *flm, double *fr, i64 *rnm)
{
    for (i64 c = 0; c < w; c++) {
        const i64 y = c * k + off;
        i64 q = floordiv(y, w);
        flm[c] = floormod(q, h);
        fr[c] = (double)(y - q * w) / (double)w;
        rnm[c] = floormod(floordiv(2 * y + w, 2 * w), h);
        if (nearest) {
            flm[c] = rnm[c];
            fr[c] = 0.0;
        }
    }
}

/* Bilinear height between rows row0 and row0 + 1 (wrapped) of column cc, rounded to float32. */
static inline float line_height(const Frame *F, i64 row0, double f, i64 cc)
{
    i64 row1 = row0 + 1;
    if (row1 == F->h) row1 = 0;
    return (float)((1.0 - f) * (double)A_row(F, row0)[cc] + f * (double)A_row(F, row1)[cc]);
}

/* Where the point (q, z) joins the upper convex hull sx, sz [0..top] of the points ahead (Andrew's
 * chain, right to left: drop the top while it lies on or below q -> next): the index of the hull
 * point it sees tangent, which stays; nothing is written. */
static inline i64 attach(const double *sx, const double *sz, i64 top, double q, double z)
{
    while (top >= 1) {
        if ((sz[top] - z) * (sx[top - 1] - q) <= (sz[top - 1] - z) * (sx[top] - q))
            top--;
        else
            break;
    }
    return top;
}

/* Push the point (q, z) onto that hull (dropping what attach() drops). Returns the new top, or -1
 * when the stack (cap entries) is full: the caller redoes the azimuth with a larger one. Positions
 * are whole numbers held in doubles (exact). */
static inline i64 push(double *sx, double *sz, i64 cap, i64 top, double q, double z)
{
    top = attach(sx, sz, top, q, z) + 1;
    if (top == cap) return -1;
    sx[top] = q;
    sz[top] = z;
    return top;
}

/* Slope from the observer (P, z0) to hull point n-1 beats that to point n. */
static inline int better(const double *sx, const double *sz, i64 n, double P, double z0)
{
    return (sz[n - 1] - z0) * (sx[n] - P) > (sz[n] - z0) * (sx[n - 1] - P);
}

/* Largest slope from the observer (P, z0) to the hull sx, sz [0..top] (all ahead of P).
 *
 * Slopes along the hull are unimodal, so the answer is the first hull point n (from the top, the
 * nearest) that beats n - 1. On 1/f noise at 1024 it is the top, or 1, 2, 3 below it, for 18, 45,
 * 27 and 10 % of the texels, and deeper for under 1 %: the first three tests are made without
 * branching on them (their outcomes are as good as random), then deeper answers are found by
 * galloping and bisecting. */
static inline double tangent(const double *sx, const double *sz, i64 top, double P, double z0)
{
    i64 n = top;
    if (n >= 3) {
        int c1 = better(sx, sz, n, P, z0);
        int c2 = better(sx, sz, n - 1, P, z0) & c1;
        int c3 = better(sx, sz, n - 2, P, z0) & c2;
        if (!c3) {
            n -= (i64)c1 + (i64)c2;
            return (sz[n] - z0) / (sx[n] - P);
        }
        n -= 3;
    }
    if (n >= 1 && better(sx, sz, n, P, z0)) {
        i64 hi = n, step = 1, lo = n - 1;
        while (lo >= 1 && better(sx, sz, lo, P, z0)) {
            hi = lo;
            step *= 2;
            lo = hi - step;
        }
        if (lo < 0) lo = 0;
        i64 a = lo, b = hi - 1;
        while (a < b) {
            i64 mid = (a + b + 1) / 2;
            if (better(sx, sz, mid, P, z0))
                b = mid - 1;
            else
                a = mid;
        }
        n = a;
    }
    return (sz[n] - z0) / (sx[n] - P);
}

/* Far-field horizon slope of every texel for one azimuth, reading the map directly.
 *
 * k: rows moved per w steps. flip: view towards decreasing columns. kfar: the far field is the
 * upper hull of the ideal line from kfar steps ahead on (nearer than that, near() reads the
 * texel's own line exactly). sx, sz: hull stack storage (cap entries). far: (h, w) float32,
 * receives max (z - z0) / steps over the far field. Returns 0 (call again with a larger stack)
 * when the hull outgrew sx, sz.
 *
 * Each closed line (cycle of C steps) is swept once, backwards, starting at its highest point M
 * with the hull holding M alone (on diagonal lines M may be a cell's peak, diag_top()). That is exact over the whole torus: from an observer lower than
 * M, any point beyond the first M ahead is no higher and farther, so it cannot set the horizon;
 * from an observer as high as M every far slope is <= 0, and elevations below 0 count as 0.
 *
 * This is the plain form of sweep_sheared() (same points, same order, same arithmetic, same
 * bytes: tested); it is used where the map is too narrow for the line-order form (w <= kfar), as
 * its check, and for the fine sweeps of sloped lines. On diagonal lines (|k| = w) both forms also
 * push three points inside every concave cell and the cell's peak (diag_push(): the surface along
 * the line is a parabola there; the near field reads the quarter points of its pieces likewise,
 * mrtool.ao.DIAGONAL_INNER), which the horizon map's 45-degree azimuths need (docs/ao.md). */
/* Along a diagonal line (|k| = w: one row and one column per step, through texel centres) the
 * bilinear surface between the centres at steps q and q + 1 crosses one cell: with a, d its heights
 * there and b, c the cell's other two corners, z(t) = a (1 - t)^2 + (b + c) t (1 - t) + d t^2,
 * which can peak inside the cell, above both ends (a ridge or a bump across the line). The far field
 * pushes that peak (q + t, z) onto the hull too. Returns 1 and the peak when there is one. */
static inline int cell_peak(double a, double b, double c, double d, double *t, double *z)
{
    const double A2 = a + d - b - c, B1 = b + c - 2.0 * a;
    if (!(A2 < 0.0)) return 0;
    const double ts = -B1 / (2.0 * A2);
    if (!(ts > 0.0 && ts < 1.0)) return 0;
    *t = ts;
    *z = a + (B1 + A2 * ts) * ts;
    return 1;
}

/* The four corners of the cell from the texel (row, col) one step on along a diagonal line (rows
 * + s, columns + dx, wrapped; a: the texel, d: the next one on the line, b, c: the others);
 * returns 1 when the cell is concave along the line (its points can rise above the chord). */
static inline int diag_corners(const Frame *F, i64 row, i64 col, i64 s, i64 dx, double *a, double *b, double *c,
                               double *d)
{
    i64 r1 = row + s, c1 = col + dx;
    if (r1 < 0) r1 += F->h;
    if (r1 >= F->h) r1 -= F->h;
    if (c1 < 0) c1 += F->w;
    if (c1 >= F->w) c1 -= F->w;
    const float *A0 = A_row(F, row), *A1 = A_row(F, r1);
    *a = A0[col];
    *b = A0[c1];
    *c = A1[col];
    *d = A1[c1];
    return *a + *d - *b - *c < 0.0;
}

/* Most points step_points() finds between two steps: two cell pieces' peaks and quarter points,
 * and the row crossing between them. */
#define STEP_POINTS 9

/* The points of one concave cell piece [ta, tb] (the surface is z(t) = K0 + L1 t + Q t^2 along the
 * line there, Q < 0): its peak when inside and its quarter points, farthest first, appended to t, z
 * at n; returns the new n. *peak (when not NULL): the peak's index, or -1. */
static inline int piece_points(double K0, double L1, double Q, double ta, double tb, double *t, double *z, int n,
                               int *peak)
{
    const double tp = -L1 / (2.0 * Q);
    int peaked = !(tp > ta && tp < tb);
    if (peak) *peak = -1;
    for (int j = 3; j >= 1; j--) {
        const double tj = ta + (tb - ta) * (0.25 * j);
        if (!peaked && tp >= tj) {
            if (peak) *peak = n;
            t[n] = tp;
            z[n++] = K0 + (L1 + Q * tp) * tp;
            peaked = 1;
        }
        t[n] = tj;
        z[n++] = K0 + (L1 + Q * tj) * tj;
    }
    if (!peaked) {
        if (peak) *peak = n;
        t[n] = tp;
        z[n++] = K0 + (L1 + Q * tp) * tp;
    }
    return n;
}

/* Push the points (q + t[i], z[i]) for i from `from` on (farthest first). start: the sweep begins
 * at point `from`, the line's highest, so the points after it at the same t or beyond are skipped
 * (nothing beyond the highest point matters). Returns the new top, or -1 (stack full). */
static inline i64 push_points(double *sx, double *sz, i64 cap, i64 top, double q, const double *t, const double *z,
                              int n, int from, int start)
{
    for (int i = from; i < n; i++) {
        if (start && i > from && !(t[i] < t[from])) continue;
        top = push(sx, sz, cap, top, q + t[i], z[i]);
        if (top < 0) return -1;
    }
    return top;
}

/* The cell piece of a line in rows (ra, ra + 1), columns (col, c1), where the row fraction is
 * v = va + kw t: appends its points when the surface is concave along it. */
static inline int cell_piece(const Frame *F, i64 ra, i64 col, i64 c1, double va, double kw, double ta, double tb,
                             double *t, double *z, int n)
{
    const i64 h = F->h;
    ra = floormod(ra, h);
    const i64 rb = ra + 1 == h ? 0 : ra + 1;
    const double z00 = A_row(F, ra)[col], z10 = A_row(F, ra)[c1], z01 = A_row(F, rb)[col], z11 = A_row(F, rb)[c1];
    const double X = z00 - z10 - z01 + z11, Q = X * kw;
    if (!(Q < 0.0)) return n;
    const double K0 = z00 + (z01 - z00) * va, L1 = (z10 - z00) + (z01 - z00) * kw + X * va;
    return piece_points(K0, L1, Q, ta, tb, t, z, n, NULL);
}

/* The bilinear surface strictly between the line points of one step and the next on a line of kw
 * = k / w rows per step (0 < |kw| < 1), the step starting in row row0 + f (0 <= f < 1) of column
 * col and moving dx columns: where the line crosses a row (the surface is linear along a grid
 * line) and, inside each of the (at most two) cells it crosses, the peak and quarter points of its
 * piece where the surface is concave along it (a parabola there, which can rise above the chord).
 * Into t, z (STEP_POINTS long), farthest first; returns how many. The horizon sweeps of non-square
 * maps' 45-degree azimuths read them (mrtool.ao, fine sweeps; docs/ao.md, Sampling). */
static inline int step_points(const Frame *F, i64 row0, double f, i64 col, i64 dx, double kw, double *t, double *z)
{
    const i64 w = F->w;
    i64 c1 = col + dx;
    if (c1 < 0) c1 += w;
    if (c1 >= w) c1 -= w;
    double tc = 2.0; /* the row crossing inside the step, if any */
    i64 rc = 0;
    if (kw > 0.0 && f + kw > 1.0) {
        tc = (1.0 - f) / kw;
        rc = row0 + 1;
    } else if (kw < 0.0 && f > 0.0 && f + kw < 0.0) {
        tc = f / -kw;
        rc = row0;
    }
    int n = 0;
    if (tc < 1.0) {
        /* the far piece, the crossing, then the near piece */
        if (kw > 0.0) n = cell_piece(F, row0 + 1, col, c1, f - 1.0, kw, tc, 1.0, t, z, n);
        else n = cell_piece(F, row0 - 1, col, c1, 1.0 + f, kw, tc, 1.0, t, z, n);
        const float *R = A_row(F, floormod(rc, F->h));
        t[n] = tc;
        z[n++] = (1.0 - tc) * (double)R[col] + tc * (double)R[c1];
        return cell_piece(F, row0, col, c1, f, kw, 0.0, tc, t, z, n);
    }
    if (kw < 0.0 && f == 0.0) return cell_piece(F, row0 - 1, col, c1, 1.0, kw, 0.0, 1.0, t, z, n);
    return cell_piece(F, row0, col, c1, f, kw, 0.0, 1.0, t, z, n);
}

/* The search for a diagonal line's highest point, at step pos, after its texel: the cell with
 * corners a, b, c, d (diag_corners() or pz_corners()) becomes the best so far (*zbest, *M = pos,
 * *Mpeak = 1) when its peak rises above it. z(t) is a convex combination of a, (b + c) / 2 and d
 * (weights (1 - t)^2, 2 t (1 - t), t^2), so a cell whose three lie below zbest cannot peak above
 * it: those (nearly all, once zbest is near the line's top) skip the peak's arithmetic. The margin
 * (relative 1e-12: heights are float32 values, the peak double) covers the peak's rounding, so the
 * same cells win as without the test. */
static inline void diag_top(double a, double b, double c, double d, i64 pos, double *zbest, i64 *M, int *Mpeak)
{
    const double lim = *zbest - 1e-12 * fabs(*zbest);
    double pt, pz;
    if (!(a < lim && d < lim && 0.5 * (b + c) < lim) && cell_peak(a, b, c, d, &pt, &pz) && pz > *zbest) {
        *zbest = pz;
        *M = pos;
        *Mpeak = 1;
    }
}

/* diag_corners() read from the line-order heights Pz (sweep_sheared): the cell from step c of
 * the line of row r (0 <= c < w) to the next step, on a diagonal line (k = ds w). Its other two
 * corners lie on the neighbouring lines: b (the texel's row, the next column) on line r - ds at
 * step c + 1, and c (the next row, the texel's column) on line r + ds at step c. Step w of line r
 * is step 0 of line r + kmod. Returns 1 when the cell is concave along the line. */
static inline int pz_corners(const float *Pz, i64 h, i64 w, i64 r, i64 c, i64 ds, i64 kmod, i64 cb, i64 cd,
                             double *a, double *b, double *cc, double *d)
{
    i64 c1 = c + 1, r1 = r;
    if (c1 == w) {
        c1 = 0;
        r1 += kmod;
        if (r1 >= h) r1 -= h;
    }
    i64 rb = r1 - ds, rc = r + ds;
    if (rb < 0) rb += h;
    if (rb >= h) rb -= h;
    if (rc < 0) rc += h;
    if (rc >= h) rc -= h;
    *a = Pz[r * w + cb + cd * c];
    *d = Pz[r1 * w + cb + cd * c1];
    *b = Pz[rb * w + cb + cd * c1];
    *cc = Pz[rc * w + cb + cd * c];
    return *a + *d - *b - *cc < 0.0;
}

/* The points a diagonal sweep pushes for the cell between q and q + 1 (corners a = z, b, c, d;
 * concave: whether it is), then q itself, onto the hull [0..top] (as sweep_direct() and
 * sweep_sheared() both do, so that they give the same bytes). first: q is the line's highest point
 * M, the sweep's first push; Mpeak: M is this cell's peak (then only it and what lies before it
 * are pushed). Returns the new top, or -1 (stack full). */
static inline i64 diag_push(double *sx, double *sz, i64 cap, i64 top, double q, double z, int concave, double b,
                            double c, double d, int first, int Mpeak)
{
    const double A2 = z + d - b - c, B1 = b + c - 2.0 * z;
    if (!first) {
        /* The texel q (height z) joins the hull at the point H it sees tangent, slope m per step.
         * A concave cell's parabola rises above that line somewhere in (0, 1) only if its slope at
         * t = 0+, B1, beats m (z(t) - a = (B1 + A2 t) t with A2 < 0); a convex one never does.
         * Otherwise (by more than rounding) every point of the cell would be pushed and popped
         * again by q: push q alone (the same hull). */
        const i64 ta = attach(sx, sz, top, q, z);
        const double run = sx[ta] - q, rise = sz[ta] - z;
        if (!concave || B1 * run < rise - 1e-9 * (fabs(rise) + fabs(B1) * run)) {
            top = ta + 1;
            if (top == cap) return -1;
            sx[top] = q;
            sz[top] = z;
            return top;
        }
    }
    if (concave && (!first || Mpeak)) {
        double st[STEP_POINTS], sz_[STEP_POINTS];
        int pk;
        const int n = piece_points(z, B1, A2, 0.0, 1.0, st, sz_, 0, &pk);
        top = push_points(sx, sz, cap, top, q, st, sz_, n, first ? pk : 0, first);
        if (top < 0) return -1;
    }
    return push(sx, sz, cap, top, q, z);
}

static int sweep_direct(const Frame *F, i64 k, int flip, i64 kfar, const i64 *flm, const double *fr,
                        const i64 *rnm, double *sx, double *sz, i64 cap, float *far, int fine, int exact_only)
{
    const i64 h = F->h, w = F->w;
    const i64 g = k != 0 ? gcd64(k, h) : h;
    const i64 nlines = h / g;
    const i64 C = nlines * w;
    const i64 kmod = floormod(k, h);
    /* diagonal lines: the cells' peaks join the far field (cell_peak); the highest point may be one */
    const int diag = (k == w || k == -w) && h > 1 && w > 1;
    /* fine: other sloped lines read what lies between their steps too (step_points) */
    const int general = fine && k != 0 && !diag && h > 1 && w > 1;
    const double kw = (double)k / (double)w;
    const i64 ds = k > 0 ? 1 : -1, dx = flip ? -1 : 1;
    double st[STEP_POINTS], sz_[STEP_POINTS];
    for (i64 c0 = 0; c0 < g; c0++) {
        /* 1. the highest point of this closed line (the first one met; a vertex before the peak
         * of the cell that follows it) */
        i64 qr = c0, M = 0, pos = 0;
        int Mpeak = 0, Mi = 0; /* Mpeak: M is inside the step after it (Mi: which of its step_points) */
        double zbest = -INFINITY;
        for (i64 m = 0; m < nlines; m++) {
            for (i64 qc = 0; qc < w; qc++) {
                i64 row0 = qr + flm[qc];
                if (row0 >= h) row0 -= h;
                const i64 col = flip ? w - 1 - qc : qc;
                float z = line_height(F, row0, fr[qc], col);
                if (z > zbest) {
                    zbest = z;
                    M = pos;
                    Mpeak = 0;
                }
                if (diag) {
                    double a, b, c, d;
                    diag_corners(F, row0, col, ds, dx, &a, &b, &c, &d);
                    diag_top(a, b, c, d, pos, &zbest, &M, &Mpeak);
                }
                if (general) {
                    const int n = step_points(F, row0, fr[qc], col, dx, kw, st, sz_);
                    for (int i = 0; i < n; i++) {
                        if (sz_[i] > zbest) {
                            zbest = sz_[i];
                            M = pos;
                            Mpeak = 1;
                            Mi = i;
                        }
                    }
                }
                pos++;
            }
            qr += kmod;
            if (qr >= h) qr -= h;
        }
        /* 2. sweep back one period from M: push q, then observe P = q - kfar */
        i64 q = M, qm = M / w, qc = M - qm * w;
        qr = (c0 + qm * kmod) % h;
        i64 P0 = floormod(M - kfar, C), pm = P0 / w, pc = P0 - pm * w;
        i64 pr = (c0 + pm * kmod) % h;
        i64 top = -1;
        for (i64 it = 0; it < C; it++) {
            i64 row0 = qr + flm[qc];
            if (row0 >= h) row0 -= h;
            const i64 col = flip ? w - 1 - qc : qc;
            double z = line_height(F, row0, fr[qc], col);
            /* the points between q and q + 1 (pushed last time round), farthest first: a diagonal
             * line's concave cell (its peak and quarter points), or a fine sloped line's
             * step_points; at the start, when M is one of them, only M and what lies before it */
            if (diag) {
                double ca, cb, cc_, cd_;
                const int concave = diag_corners(F, row0, col, ds, dx, &ca, &cb, &cc_, &cd_);
                top = diag_push(sx, sz, cap, top, (double)q, z, concave, cb, cc_, cd_, it == 0, Mpeak);
                if (top < 0) return 0;
                goto observe;
            }
            if (general && (it > 0 || Mpeak)) {
                const int n = step_points(F, row0, fr[qc], col, dx, kw, st, sz_);
                top = push_points(sx, sz, cap, top, (double)q, st, sz_, n, it > 0 ? 0 : Mi, it == 0);
                if (top < 0) return 0;
            }
            top = push(sx, sz, cap, top, (double)q, z);
            if (top < 0) return 0;
        observe:;
            /* the texel that observes at P = q - kfar (column pc, line row pr) */
            i64 j = pr + rnm[pc];
            if (j >= h) j -= h;
            i64 ci = flip ? w - 1 - pc : pc;
            /* exact_only: only texels on the line itself (another offset's lines carry the rest) */
            if (!exact_only || fr[pc] == 0.0)
                far[j * w + ci] = (float)tangent(sx, sz, top, (double)(q - kfar), (double)A_row(F, j)[ci]);
            /* step both positions one back along the line */
            q--;
            if (--qc < 0) {
                qc = w - 1;
                qr -= kmod;
                if (qr < 0) qr += h;
            }
            if (--pc < 0) {
                pc = w - 1;
                pr -= kmod;
                if (pr < 0) pr += h;
            }
        }
    }
    return 1;
}

/* Line order: Pz[r][cc] = height (float32) of the ideal line of row r at the step c whose column
 * is cc (cc = c, or w - 1 - c when flipped); Z0[r][cc] = height of the texel that observes there.
 *
 * Read along a steep line, every step is another row of A: one cache line per texel, each line of
 * A fetched again by up to 16 lines swept far apart in time. Built here in strips of columns over
 * all rows, the reads of A slide down a window of rows that stays in cache; the sweep then reads
 * whole rows of Pz and Z0. Keeping the map's columns (cc) makes the way back a rotation of each
 * column (unshear()), which can be done in place. */
/* One row r of shear() over the columns [c0, c1): Pz row pr, observer heights zr. q, qn: the rows
 * of step (column) cc's line point and observer relative to r (flm, rnm by column), g, f: the
 * bilinear weights (1 - fr, fr) by column. Written for the vectoriser: int32 row indices wrapped by
 * a select, the loads gathered (AVX2 clone). */
MR_CLONES static void shear_row(const float *restrict Ab, int32_t ws, int32_t h, int32_t r, const int32_t *restrict q,
                                const int32_t *restrict qn, const double *restrict g, const double *restrict f,
                                i64 c0, i64 c1, float *restrict pr, float *restrict zr)
{
    for (i64 cc = c0; cc < c1; cc++) {
        int32_t row0 = r + q[cc];
        row0 = row0 >= h ? row0 - h : row0;
        int32_t row1 = row0 + 1;
        row1 = row1 >= h ? row1 - h : row1;
        int32_t rj = r + qn[cc];
        rj = rj >= h ? rj - h : rj;
        const float a = Ab[row0 * ws + (int32_t)cc], b = Ab[row1 * ws + (int32_t)cc];
        pr[cc] = (float)(g[cc] * (double)a + f[cc] * (double)b);
        zr[cc] = Ab[rj * ws + (int32_t)cc];
    }
}

static void shear(const Frame *F, int flip, const i64 *flm, const double *fr, const i64 *rnm, float *Pz,
                  float *Z0, float *rbest, i64 *rarg, int32_t *q, int32_t *qn, double *g, double *f)
{
    const i64 h = F->h, w = F->w;
    /* the tables by column (cc) rather than by step (c = cc, or w - 1 - cc when flipped) */
    for (i64 c = 0; c < w; c++) {
        const i64 cc = flip ? w - 1 - c : c;
        q[cc] = (int32_t)flm[c];
        qn[cc] = (int32_t)rnm[c];
        f[cc] = fr[c];
        g[cc] = 1.0 - fr[c];
    }
    for (i64 r = 0; r < h; r++) {
        rbest[r] = -INFINITY;
        rarg[r] = 0;
    }
    const float *Ab = A_row(F, 0);
    for (i64 s0 = 0; s0 < w; s0 += SHEAR_STRIP) {
        const i64 s1 = imin(s0 + SHEAR_STRIP, w);
        /* the strip's steps [s0, s1) are the columns [c0, c1) */
        const i64 c0 = flip ? w - s1 : s0, c1 = flip ? w - s0 : s1;
        for (i64 r = 0; r < h; r++) {
            float *pr = Pz + r * w;
            shear_row(Ab, (int32_t)F->ws, (int32_t)h, (int32_t)r, q, qn, g, f, c0, c1, pr, Z0 + r * w);
            /* the line's highest point, first in step order (as sweep_direct): strips come in step
             * order, so only a strictly higher one replaces the best so far */
            float m = pr[c0];
            for (i64 cc = c0 + 1; cc < c1; cc++) m = pr[cc] > m ? pr[cc] : m;
            if (m > rbest[r]) {
                rbest[r] = m;
                i64 cc = flip ? c1 - 1 : c0;
                if (flip)
                    while (pr[cc] != m) cc--;
                else
                    while (pr[cc] != m) cc++;
                rarg[r] = flip ? w - 1 - cc : cc;
            }
        }
    }
}

/* In place, from line order back to the texels: column cc moves down by rnm[c] rows (the texel
 * (r + rnm[c], cc) observes on the line of row r), a strip of columns at a time through buf
 * (h, UNSHEAR_STRIP); rot: w entries of scratch. */
static void unshear(float *Fo, i64 h, i64 w, int flip, const i64 *rnm, float *buf, i64 *rot)
{
    for (i64 c = 0; c < w; c++) rot[flip ? w - 1 - c : c] = rnm[c];
    for (i64 s0 = 0; s0 < w; s0 += UNSHEAR_STRIP) {
        i64 n = imin(UNSHEAR_STRIP, w - s0);
        for (i64 r = 0; r < h; r++) {
            const float *fr_ = Fo + r * w + s0;
            float *br = buf + r * UNSHEAR_STRIP;
            for (i64 i = 0; i < n; i++) br[i] = fr_[i];
        }
        for (i64 j = 0; j < h; j++) {
            float *fo = Fo + j * w + s0;
            for (i64 i = 0; i < n; i++) {
                i64 r = j - rot[s0 + i];
                if (r < 0) r += h;
                fo[i] = buf[r * UNSHEAR_STRIP + i];
            }
        }
    }
}

/* sweep_direct() through line-order buffers: same points, same order, same arithmetic, same
 * bytes (tested). The lines' heights (Pz, (h, w) scratch) and their observers' heights (in far
 * itself) are first laid out in line order (shear(): row r = the line through row r at step 0);
 * the hull loop then reads whole rows and writes each result over the observer height it has just
 * used, and unshear() rotates the columns of far back to the texels in place (buf: its strip
 * buffer). Needs w > kfar (the pushed point is at most one line ahead of the observer). */
static int sweep_sheared(const Frame *F, i64 k, int flip, i64 kfar, const i64 *flm, const double *fr,
                         const i64 *rnm, double *sx, double *sz, i64 cap, float *far, float *Pz, float *buf,
                         i64 *rot, float *rbest, i64 *rarg, int32_t *tq, int32_t *tqn, double *tg, double *tf)
{
    const i64 h = F->h, w = F->w;
    const i64 g = k != 0 ? gcd64(k, h) : h;
    const i64 nlines = h / g;
    const i64 C = nlines * w;
    const i64 kmod = floormod(k, h);
    shear(F, flip, flm, fr, rnm, Pz, far, rbest, rarg, tq, tqn, tg, tf);
    /* column of step c: cb + cd * c */
    const i64 cb = flip ? w - 1 : 0, cd = flip ? -1 : 1;
    /* diagonal lines (|k| = w, through texel centres): their cells' points join the hull, as in
     * sweep_direct (diag_push), the corners read from the neighbouring lines (pz_corners) */
    const int diag = (k == w || k == -w) && h > 1 && w > 1;
    const i64 ds = k > 0 ? 1 : -1;
    for (i64 c0 = 0; c0 < g; c0++) {
        /* 1. the highest point of this closed line (the first one met, as in sweep_direct), from
         * the rows' highest points that shear() found; on diagonal lines a cell's peak can be it,
         * so those are searched step by step, as sweep_direct does */
        i64 r = c0, M = 0;
        int Mpeak = 0;
        float zbest = -INFINITY;
        double zb = -INFINITY;
        for (i64 m = 0; m < nlines; m++) {
            if (!diag) {
                if (rbest[r] > zbest) {
                    zbest = rbest[r];
                    M = m * w + rarg[r];
                }
            } else {
                const float *zr = Pz + r * w;
                for (i64 c = 0; c < w; c++) {
                    const float z = zr[cb + cd * c];
                    if (z > zb) {
                        zb = z;
                        M = m * w + c;
                        Mpeak = 0;
                    }
                    double a, b, cc, d;
                    pz_corners(Pz, h, w, r, c, ds, kmod, cb, cd, &a, &b, &cc, &d);
                    diag_top(a, b, cc, d, m * w + c, &zb, &M, &Mpeak);
                }
            }
            r += kmod;
            if (r >= h) r -= h;
        }
        /* 2. observers P from M - kfar down, one period; before observing P push P + kfar */
        i64 P0 = floormod(M - kfar, C), m1 = P0 / w, c1 = P0 - m1 * w;
        i64 r1 = (c0 + m1 * kmod) % h;
        i64 rn1 = r1 + kmod;
        if (rn1 >= h) rn1 -= h;
        const float *znxt = Pz + rn1 * w;
        i64 rnx = rn1; /* znxt's line row */
        i64 top = -1;
        double P = (double)(M - kfar); /* unrolled x of the observer (pushes are at P + kfar) */
        const double dk = (double)kfar;
        int first = 1;
        r = r1;
        for (i64 visit = 0; visit <= nlines; visit++) {
            i64 chi, clo;
            if (visit == 0) { chi = c1; clo = 0; }
            else if (visit == nlines) { chi = w - 1; clo = c1 + 1; }
            else { chi = w - 1; clo = 0; }
            const float *zcur = Pz + r * w;
            float *fcur = far + r * w; /* observer heights in, results out */
            for (i64 c = chi; c >= clo; c--) {
                i64 cp = c + kfar;
                double z = cp < w ? zcur[cb + cd * cp] : znxt[cb + cd * (cp - w)];
                if (diag) {
                    double a, b, cc, d;
                    const int concave = cp < w ? pz_corners(Pz, h, w, r, cp, ds, kmod, cb, cd, &a, &b, &cc, &d)
                                               : pz_corners(Pz, h, w, rnx, cp - w, ds, kmod, cb, cd, &a, &b, &cc, &d);
                    top = diag_push(sx, sz, cap, top, P + dk, z, concave, b, cc, d, first, Mpeak);
                    first = 0;
                } else {
                    top = push(sx, sz, cap, top, P + dk, z);
                }
                if (top < 0) return 0;
                i64 i = cb + cd * c;
                fcur[i] = (float)tangent(sx, sz, top, P, (double)fcur[i]);
                P -= 1.0;
            }
            znxt = zcur;
            rnx = r;
            r -= kmod;
            if (r < 0) r += h;
        }
    }
    unshear(far, h, w, flip, rnm, buf, rot);
    return 1;
}

/* One azimuth's stencil: ns points (st_t: distance in steps, st_c >= 0 / st_r signed: the cell
 * corner's offset in steps along / rows across, st_fx, st_fy: bilinear fractions). */
typedef struct {
    const double *t, *fx, *fy;
    const int32_t *c, *r;
    i64 n;
} Stencil;

/* Near field, combined with the far field; writes r = cos(elevation) over far (h, w).
 *
 * The texel's own line, within the near field, is read exactly from the bilinear surface: the
 * slope at t -> 0+ inside its own cell (there the slope from the texel is linear in t, so the
 * cell's two ends bound it), then every stencil point. Inner loops run along rows over contiguous
 * memory (SIMD); a row is done in chunks, so that the stencil's rows stay in L1 over its points. */
MR_CLONES static void near_field(const Frame *F, int flip, i64 k, const Stencil *st, double inv_len, float *far)
{
    const i64 h = F->h, w = F->w, ws = F->ws, pad = F->pad;
    const i64 dx = flip ? -1 : 1;
    const i64 sgn = k > 0 ? 1 : (k < 0 ? -1 : 0);
    const float sig = (float)((double)(k < 0 ? -k : k) / (double)w);
    float best[NEAR_CHUNK];
    for (i64 y = 0; y < h; y++) {
        for (i64 x0 = 0; x0 < w; x0 += NEAR_CHUNK) {
            const i64 n = imin(NEAR_CHUNK, w - x0);
            const i64 p0 = pad + x0;
            const float *z0 = F->Ap + (y + pad) * ws + p0;
            const float *zx = z0 + dx;
            const float *zy = z0 + sgn * ws;
            float *fy0 = far + y * w + x0;
            for (i64 x = 0; x < n; x++) {
                float s0 = (zx[x] - z0[x]) + sig * (zy[x] - z0[x]);
                best[x] = fy0[x] > s0 ? fy0[x] : s0;
            }
            for (i64 s = 0; s < st->n; s++) {
                const i64 ca = p0 + dx * st->c[s];
                const i64 r = y + pad + st->r[s];
                const float *a0 = F->Ap + r * ws + ca;
                const float *a1 = a0 + dx;
                const float *b0 = a0 + ws;
                const float *b1 = a1 + ws;
                const double fx = st->fx[s], fy = st->fy[s];
                const float it = (float)(1.0 / st->t[s]);
                const float w00 = (float)((1.0 - fx) * (1.0 - fy));
                const float w01 = (float)(fx * (1.0 - fy));
                const float w10 = (float)((1.0 - fx) * fy);
                const float w11 = (float)(fx * fy);
                /* a point on a grid line has two taps of weight 0; leaving them out gives the same
                 * sum (heights are >= 0, so the dropped terms are +0.0) */
                if (fx == 0.0) {
                    for (i64 x = 0; x < n; x++) {
                        float v = (w00 * a0[x] + w10 * b0[x] - z0[x]) * it;
                        best[x] = v > best[x] ? v : best[x];
                    }
                } else if (fy == 0.0) {
                    for (i64 x = 0; x < n; x++) {
                        float v = (w00 * a0[x] + w01 * a1[x] - z0[x]) * it;
                        best[x] = v > best[x] ? v : best[x];
                    }
                } else {
                    for (i64 x = 0; x < n; x++) {
                        float v = (w00 * a0[x] + w01 * a1[x] + w10 * b0[x] + w11 * b1[x] - z0[x]) * it;
                        best[x] = v > best[x] ? v : best[x];
                    }
                }
            }
            /* b <= 0 (open sky) gives tn = 0 and exactly 1; branch-free, in two loops so that both
             * vectorise (GCC 12 if-converts the clamp only in a loop of its own) */
            for (i64 x = 0; x < n; x++) best[x] = best[x] > 0.0f ? best[x] : 0.0f;
            for (i64 x = 0; x < n; x++) {
                const double tn = (double)best[x] * inv_len;
                fy0[x] = (float)(1.0 / sqrt(1.0 + tn * tn));
            }
        }
    }
}

/* Everything one batch of sweeps reads. */
typedef struct {
    Frame F;
    const int32_t *ks, *flips, *fines, *st_c, *st_r, *st_n, *slots;
    const double *st_t, *st_fx, *st_fy, *inv_lens;
    i64 nmax, kfar, cap0, nb, nt;
    int nearest, line_order;
    float *Pzs, *bufs, *out;
} Batch;

/* Azimuth b of a batch, on worker t (its scratch Pzs[t], bufs[t]), into out[slots[b]] (h, w).
 * Returns 0 when out of memory. */
static int one_azimuth(const Batch *B, i64 t, i64 b)
{
    const Frame *F = &B->F;
    const i64 h = F->h, w = F->w;
    float *out = B->out + (i64)B->slots[b] * h * w;
    const i64 k = B->ks[b];
    const int flip = B->flips[b] != 0;
    i64 *flm = malloc(sizeof(i64) * (size_t)(3 * w + h));
    double *fr = malloc(sizeof(double) * (size_t)(3 * w));
    float *rbest = malloc(sizeof(float) * (size_t)h);
    int32_t *tq = malloc(sizeof(int32_t) * (size_t)(2 * w));
    if (!flm || !fr || !rbest || !tq) { free(flm); free(fr); free(rbest); free(tq); return 0; }
    i64 *rnm = flm + w, *rot = flm + 2 * w, *rarg = flm + 3 * w;
    /* diagonal lines (|k| = w) push their cells' peaks too, and fine sweeps of other sloped lines
     * what lies between their steps: sweep_direct() does that. fines[b] > 1 (mrtool.ao decides,
     * _fine_families): run every offset of the lines that passes through texel centres, w / gcd(k,
     * w) of them, each writing only the texels on its lines, so that no texel takes the horizon of a
     * line up to half a row beside it; 1: one family, each texel on the nearest line. */
    const int fine = B->fines[b] != 0 && k != 0 && k != w && k != -w && h > 1 && w > 1;
    const i64 gkw = fine ? gcd64(k, w) : w;
    const i64 families = fine && B->fines[b] == w / gkw ? w / gkw : 1;
    int ok = 0;
    for (i64 fam = 0; fam < families; fam++) {
        line_tables(h, w, k, fam * gkw, B->nearest, flm, fr, rnm);
        i64 cap = B->cap0;
        ok = 0;
        for (;;) {
            double *sx = malloc(sizeof(double) * (size_t)cap * 2);
            if (!sx) break;
            double *sz = sx + cap;
            if (B->line_order && w > B->kfar && !fine)
                ok = sweep_sheared(F, k, flip, B->kfar, flm, fr, rnm, sx, sz, cap, out, B->Pzs + t * h * w,
                                   B->bufs + t * h * UNSHEAR_STRIP, rot, rbest, rarg, tq, tq + w, fr + w, fr + 2 * w);
            else
                ok = sweep_direct(F, k, flip, B->kfar, flm, fr, rnm, sx, sz, cap, out, fine, families > 1);
            free(sx);
            if (ok) break;
            if (cap >= STEP_POINTS * h * w + h * w + B->kfar + 2) break; /* cannot happen: see below */
            /* the hull outgrew the stack (rare: long concave profiles); redo this azimuth with room
             * for every point of the longest line (its steps' points between too) */
            cap = STEP_POINTS * h * w + h * w + B->kfar + 2;
        }
        if (!ok) break;
    }
    free(flm);
    free(fr);
    free(rbest);
    free(tq);
    if (!ok) return 0;
    Stencil st = {B->st_t + b * B->nmax, B->st_fx + b * B->nmax, B->st_fy + b * B->nmax,
                  B->st_c + b * B->nmax, B->st_r + b * B->nmax, B->st_n[b]};
    near_field(F, flip, k, &st, B->inv_lens[b], out);
    return 1;
}


/* sweep_batch(Ap, h, w, pad, ks, flips, fines, kfar, nearest, st_t, st_c, st_r, st_fx, st_fy, st_n,
 *             inv_lens, cap0, line_order, Pzs, bufs, slots, out, nthreads)
 *
 * cos(horizon elevation) for nb = len(ks) azimuths of one frame, in parallel. Ap: padded heights
 * (h + 2 pad, w + 2 pad) float32. ks, flips, fines, st_n, slots: int32 (nb,) (fines: 0, or sweep that
 * azimuth's sloped lines with what lies between their steps, step_points(), over fines line offsets:
 * w / gcd(k, w) of them, else one); st_*: (nb, nmax) stencils
 * (st_c, st_r int32, the others float64), st_n their lengths; inv_lens: float64 (nb,) 1 / the
 * texture-space length of one step. cap0: the hull stack's first size. line_order: use
 * sweep_sheared() where the map is wide enough (same result, faster from 512 up); it needs one
 * set of scratch per worker: Pzs (nt, h, w) and bufs (nt, h, UNSHEAR_STRIP) float32, allocated by
 * the caller and reused over batches (nt = Pzs.shape[0] workers run, at least one). out: (any, h,
 * w) float32; azimuth b goes to out[slots[b]], computed whole by one worker (worker t takes
 * azimuths t, t + nt, ...), so the result does not depend on the thread count. */
static const mr_ArgSpec SWEEP_BATCH_ARGS[] = {
    {"Ap", 'a', "f", 2, 0}, {"h", 'i', NULL, 0, 0}, {"w", 'i', NULL, 0, 0},
    {"pad", 'i', NULL, 0, 0}, {"ks", 'a', "i", 1, 0}, {"flips", 'a', "i", 1, 0},
    {"fines", 'a', "i", 1, 0}, {"kfar", 'i', NULL, 0, 0}, {"nearest", 'p', NULL, 0, 0},
    {"st_t", 'a', "d", 2, 0}, {"st_c", 'a', "i", 2, 0}, {"st_r", 'a', "i", 2, 0},
    {"st_fx", 'a', "d", 2, 0}, {"st_fy", 'a', "d", 2, 0}, {"st_n", 'a', "i", 1, 0},
    {"inv_lens", 'a', "d", 1, 0}, {"cap0", 'i', NULL, 0, 0}, {"line_order", 'p', NULL, 0, 0},
    {"Pzs", 'a', "f", 3, 1}, {"bufs", 'a', "f", 3, 1}, {"slots", 'a', "i", 1, 0},
    {"out", 'a', "f", 3, 1}, {"nthreads", 'i', NULL, 0, 0},
};
/* indices into SWEEP_BATCH_ARGS */
enum { SB_AP, SB_H, SB_W, SB_PAD, SB_KS, SB_FLIPS, SB_FINES, SB_KFAR, SB_NEAREST, SB_ST_T, SB_ST_C, SB_ST_R, SB_ST_FX,
       SB_ST_FY, SB_ST_N, SB_INV_LENS, SB_CAP0, SB_LINE_ORDER, SB_PZS, SB_BUFS, SB_SLOTS, SB_OUT, SB_NTHREADS };
static PyObject *py_sweep_batch(PyObject *self, PyObject *args)
{
    mr_Arg a[MR_NARGS(SWEEP_BATCH_ARGS)];
    if (mr_parse_args(args, SWEEP_BATCH_ARGS, MR_NARGS(SWEEP_BATCH_ARGS), a) != 0) return NULL;
    const Py_ssize_t h = (Py_ssize_t)a[SB_H].i;
    const Py_ssize_t w = (Py_ssize_t)a[SB_W].i;
    const Py_ssize_t pad = (Py_ssize_t)a[SB_PAD].i;
    const Py_ssize_t kfar = (Py_ssize_t)a[SB_KFAR].i;
    const int nearest = (int)a[SB_NEAREST].i;
    const Py_ssize_t cap0 = (Py_ssize_t)a[SB_CAP0].i;
    const int line_order = (int)a[SB_LINE_ORDER].i;
    const int nthreads = (int)a[SB_NTHREADS].i;
    {
        const i64 nb = MR_SHAPE(a[SB_KS], 0);
        if (MR_SHAPE(a[SB_AP], 0) != h + 2 * pad || MR_SHAPE(a[SB_AP], 1) != w + 2 * pad || h < 1 || w < 1 ||
            MR_SHAPE(a[SB_FLIPS], 0) != nb || MR_SHAPE(a[SB_FINES], 0) != nb || MR_SHAPE(a[SB_ST_N], 0) != nb ||
            MR_SHAPE(a[SB_INV_LENS], 0) != nb || MR_SHAPE(a[SB_SLOTS], 0) != nb || MR_SHAPE(a[SB_ST_T], 0) != nb ||
            MR_SHAPE(a[SB_ST_C], 0) != nb || MR_SHAPE(a[SB_ST_R], 0) != nb || MR_SHAPE(a[SB_ST_FX], 0) != nb ||
            MR_SHAPE(a[SB_ST_FY], 0) != nb || MR_SHAPE(a[SB_OUT], 1) != h || MR_SHAPE(a[SB_OUT], 2) != w ||
            (line_order && (MR_SHAPE(a[SB_PZS], 1) != h || MR_SHAPE(a[SB_PZS], 2) != w ||
                            MR_SHAPE(a[SB_BUFS], 0) != MR_SHAPE(a[SB_PZS], 0) || MR_SHAPE(a[SB_BUFS], 1) != h ||
                            MR_SHAPE(a[SB_BUFS], 2) != UNSHEAR_STRIP))) {
            PyErr_SetString(PyExc_ValueError, "sweep_batch: inconsistent shapes");
            goto fail;
        }
        Batch B;
        B.F.Ap = a[SB_AP].view.buf; B.F.h = h; B.F.w = w; B.F.pad = pad; B.F.ws = w + 2 * pad;
        B.ks = a[SB_KS].view.buf; B.flips = a[SB_FLIPS].view.buf; B.fines = a[SB_FINES].view.buf;
        B.st_t = a[SB_ST_T].view.buf; B.st_c = a[SB_ST_C].view.buf; B.st_r = a[SB_ST_R].view.buf;
        B.st_fx = a[SB_ST_FX].view.buf; B.st_fy = a[SB_ST_FY].view.buf; B.st_n = a[SB_ST_N].view.buf;
        B.inv_lens = a[SB_INV_LENS].view.buf;
        B.Pzs = a[SB_PZS].view.buf; B.bufs = a[SB_BUFS].view.buf; B.slots = a[SB_SLOTS].view.buf; B.out = a[SB_OUT].view.buf;
        B.nmax = MR_SHAPE(a[SB_ST_T], 1); B.kfar = kfar; B.cap0 = cap0 < 2 ? 2 : cap0; B.nb = nb;
        B.nearest = nearest; B.line_order = line_order && MR_SHAPE(a[SB_PZS], 0) > 0;
        for (i64 b = 0; b < nb; b++) {
            if (B.slots[b] < 0 || B.slots[b] >= MR_SHAPE(a[SB_OUT], 0) || B.st_n[b] > B.nmax ||
                B.ks[b] < -w || B.ks[b] > w) {
                PyErr_SetString(PyExc_ValueError, "sweep_batch: slot, stencil length or k out of range");
                goto fail;
            }
        }
        i64 nt = nthreads > 0 ? nthreads : 1;
        if (B.line_order && MR_SHAPE(a[SB_PZS], 0) < nt) nt = MR_SHAPE(a[SB_PZS], 0);
        nt = nt < nb ? nt : nb;
        if (nt < 1) nt = 1;
        B.nt = nt;
        int failed = 0;
        int nth = (int)nt;
        (void)nth; /* unused without OpenMP */
        Py_BEGIN_ALLOW_THREADS
        MR_OMP_FOR(nth)
        for (i64 t = 0; t < nt; t++) {
            for (i64 b = t; b < nb; b += nt) {
                if (!one_azimuth(&B, t, b)) failed = 1;
            }
        }
        Py_END_ALLOW_THREADS
        if (failed) {
            PyErr_NoMemory();
            goto fail;
        }
    }
    return mr_return(a, MR_NARGS(SWEEP_BATCH_ARGS), 1);
fail:
    return mr_return(a, MR_NARGS(SWEEP_BATCH_ARGS), 0);
}

/* buf[:ny, :nx] = the tile at (y0, x0) of src seen as (h, w): src itself (row stride w), or the
 * transpose of the (w, h) array src when t (read along its rows, written down the tile's
 * columns). */
static inline void tile(const float *src, int t, i64 h, i64 w, i64 y0, i64 x0, i64 ny, i64 nx, float *buf)
{
    if (t) {
        for (i64 i = 0; i < nx; i++) {
            const float *s = src + (x0 + i) * h + y0;
            for (i64 j = 0; j < ny; j++) buf[j * ACC_TILE + i] = s[j];
        }
    } else {
        for (i64 j = 0; j < ny; j++) {
            const float *s = src + (y0 + j) * w + x0;
            for (i64 i = 0; i < nx; i++) buf[j * ACC_TILE + i] = s[i];
        }
    }
}

/* One row of accumulate(): ay[i] += round(wt * pa[i] * pb[i] * 2**28) (AVX2 clone). */
MR_CLONES static void acc_row(int32_t *restrict ay, const float *restrict pa, const float *restrict pb, double wt,
                              i64 n)
{
    for (i64 i = 0; i < n; i++) ay[i] += (int32_t)(wt * (double)pa[i] * (double)pb[i] * FIXED_SCALE + 0.5);
}

/* accumulate(acc, wt, ra, ta, rb, tb, nthreads): acc += round(wt * ra * rb * 2**28), texel by
 * texel (int32, exact). acc is (h, w) int32; ra is (h, w), or (w, h) and read transposed when ta
 * (an azimuth swept in the transposed frame); likewise rb, tb; float32. Done in 64 x 64 tiles, so
 * transposed reads cost little more than straight ones. */
static const mr_ArgSpec ACCUMULATE_ARGS[] = {
    {"acc", 'a', "i", 2, 1}, {"wt", 'd', NULL, 0, 0}, {"ra", 'a', "f", 2, 0},
    {"ta", 'p', NULL, 0, 0}, {"rb", 'a', "f", 2, 0}, {"tb", 'p', NULL, 0, 0},
    {"nthreads", 'i', NULL, 0, 0},
};
static PyObject *py_accumulate(PyObject *self, PyObject *args)
{
    mr_Arg a[MR_NARGS(ACCUMULATE_ARGS)];
    if (mr_parse_args(args, ACCUMULATE_ARGS, MR_NARGS(ACCUMULATE_ARGS), a) != 0) return NULL;
    const double wt = a[1].d;
    const int ta = (int)a[3].i;
    const int tb = (int)a[5].i;
    const int nthreads = (int)a[6].i;
    {
        const i64 h = a[0].view.shape[0], w = a[0].view.shape[1];
        if (a[2].view.shape[0] != (ta ? w : h) || a[2].view.shape[1] != (ta ? h : w) || a[4].view.shape[0] != (tb ? w : h) ||
            a[4].view.shape[1] != (tb ? h : w)) {
            PyErr_SetString(PyExc_ValueError, "accumulate: shapes disagree");
            goto fail;
        }
        int32_t *acc = a[0].view.buf;
        const float *ra = a[2].view.buf, *rb = a[4].view.buf;
        const i64 nty = (h + ACC_TILE - 1) / ACC_TILE;
        Py_BEGIN_ALLOW_THREADS
        MR_OMP_FOR(nthreads)
        for (i64 ty = 0; ty < nty; ty++) {
            float ba[ACC_TILE * ACC_TILE], bb[ACC_TILE * ACC_TILE];
            const i64 y0 = ty * ACC_TILE, ny = imin(ACC_TILE, h - y0);
            if (!ta && !tb) { /* both in this frame: whole rows, no tiles */
                for (i64 j = 0; j < ny; j++) {
                    const i64 o = (y0 + j) * w;
                    acc_row(acc + o, ra + o, rb + o, wt, w);
                }
                continue;
            }
            for (i64 x0 = 0; x0 < w; x0 += ACC_TILE) {
                const i64 nx = imin(ACC_TILE, w - x0);
                tile(ra, ta, h, w, y0, x0, ny, nx, ba);
                tile(rb, tb, h, w, y0, x0, ny, nx, bb);
                for (i64 j = 0; j < ny; j++)
                    acc_row(acc + (y0 + j) * w + x0, ba + j * ACC_TILE, bb + j * ACC_TILE, wt, nx);
            }
        }
        Py_END_ALLOW_THREADS
    }
    return mr_return(a, MR_NARGS(ACCUMULATE_ARGS), 1);
fail:
    return mr_return(a, MR_NARGS(ACCUMULATE_ARGS), 0);
}

/* finish(acc, norm, out, nthreads): out = acc / norm as float32 in [0, 1]; acc (h, w) int32. */
static const mr_ArgSpec FINISH_ARGS[] = {
    {"acc", 'a', "i", 2, 0}, {"norm", 'd', NULL, 0, 0}, {"out", 'a', "f", 2, 1},
    {"nthreads", 'i', NULL, 0, 0},
};
static PyObject *py_finish(PyObject *self, PyObject *args)
{
    mr_Arg a[MR_NARGS(FINISH_ARGS)];
    if (mr_parse_args(args, FINISH_ARGS, MR_NARGS(FINISH_ARGS), a) != 0) return NULL;
    const double norm = a[1].d;
    const int nthreads = (int)a[3].i;
    {
        if (a[2].view.shape[0] != a[0].view.shape[0] || a[2].view.shape[1] != a[0].view.shape[1]) {
            PyErr_SetString(PyExc_ValueError, "finish: shapes disagree");
            goto fail;
        }
        const i64 h = a[0].view.shape[0], w = a[0].view.shape[1];
        const int32_t *acc = a[0].view.buf;
        float *out = a[2].view.buf;
        Py_BEGIN_ALLOW_THREADS
        MR_OMP_FOR(nthreads)
        for (i64 y = 0; y < h; y++) {
            for (i64 x = 0; x < w; x++) {
                double a = acc[y * w + x] / norm;
                out[y * w + x] = (float)(a > 1.0 ? 1.0 : (a < 0.0 ? 0.0 : a));
            }
        }
        Py_END_ALLOW_THREADS
    }
    return mr_return(a, MR_NARGS(FINISH_ARGS), 1);
fail:
    return mr_return(a, MR_NARGS(FINISH_ARGS), 0);
}

/* lowpass_occluded(ao, out, ramp, nthreads): the 3x3 binomial ([1 2 1] x [1 2 1] / 16), wrapped,
 * where ao < 1, blended in by min(1, (1 - ao) / ramp) (elsewhere exactly 1): a texel a hair under 1
 * keeps its value, as an unoccluded one does, instead of jumping to its neighbours' mean; float32
 * (h, w), summed in float64. */
static const mr_ArgSpec LOWPASS_OCCLUDED_ARGS[] = {
    {"ao", 'a', "f", 2, 0}, {"out", 'a', "f", 2, 1}, {"ramp", 'd', NULL, 0, 0}, {"nthreads", 'i', NULL, 0, 0},
};
static PyObject *py_lowpass_occluded(PyObject *self, PyObject *args)
{
    mr_Arg a[MR_NARGS(LOWPASS_OCCLUDED_ARGS)];
    if (mr_parse_args(args, LOWPASS_OCCLUDED_ARGS, MR_NARGS(LOWPASS_OCCLUDED_ARGS), a) != 0) return NULL;
    const double ramp = a[2].d;
    const int nthreads = (int)a[3].i;
    {
        if (a[1].view.shape[0] != a[0].view.shape[0] || a[1].view.shape[1] != a[0].view.shape[1]) {
            PyErr_SetString(PyExc_ValueError, "lowpass_occluded: shapes disagree");
            goto fail;
        }
        if (!(ramp > 0.0)) {
            PyErr_SetString(PyExc_ValueError, "lowpass_occluded: ramp must be > 0");
            goto fail;
        }
        const i64 h = a[0].view.shape[0], w = a[0].view.shape[1];
        const float *ao = a[0].view.buf;
        float *out = a[1].view.buf;
        Py_BEGIN_ALLOW_THREADS
        MR_OMP_FOR(nthreads)
        for (i64 y = 0; y < h; y++) {
            const float *rm = ao + (y > 0 ? y - 1 : h - 1) * w;
            const float *r0 = ao + y * w;
            const float *rp = ao + (y < h - 1 ? y + 1 : 0) * w;
            for (i64 x = 0; x < w; x++) {
                const float c = r0[x];
                if (c >= 1.0f) {
                    out[y * w + x] = 1.0f;
                    continue;
                }
                const i64 xm = x > 0 ? x - 1 : w - 1, xp = x < w - 1 ? x + 1 : 0;
                double s = 4.0 * c + 2.0 * ((double)rm[x] + rp[x] + r0[xm] + r0[xp]) + (double)rm[xm] + rm[xp] +
                           rp[xm] + rp[xp];
                double share = (1.0 - (double)c) / ramp;
                if (share > 1.0) share = 1.0;
                out[y * w + x] = (float)((double)c + share * (s / 16.0 - (double)c));
            }
        }
        Py_END_ALLOW_THREADS
    }
    return mr_return(a, MR_NARGS(LOWPASS_OCCLUDED_ARGS), 1);
fail:
    return mr_return(a, MR_NARGS(LOWPASS_OCCLUDED_ARGS), 0);
}

/* One row of accumulate_bent() for one azimuth: X, Y, Z += its terms of the radii p (AVX2 clone;
 * in chunks, the clamp in a loop of its own, so that every loop vectorises with GCC 12). */
MR_CLONES static void bent_row(float *restrict X, float *restrict Y, float *restrict Z, const float *restrict pb,
                               const double *coef, i64 w)
{
    const float cx = (float)coef[0], cy = (float)coef[1], cz = (float)coef[2];
    float s2[NEAR_CHUNK];
    for (i64 i0 = 0; i0 < w; i0 += NEAR_CHUNK) {
        const i64 n = imin(NEAR_CHUNK, w - i0);
        const float *p = pb + i0;
        for (i64 i = 0; i < n; i++) s2[i] = 1.0f - p[i] * p[i];
        for (i64 i = 0; i < n; i++) s2[i] = s2[i] > 0.0f ? s2[i] : 0.0f;
        float *Xi = X + i0, *Yi = Y + i0, *Zi = Z + i0;
        for (i64 i = 0; i < n; i++) {
            const float r = p[i];
            const float c3 = r * r * r - 1.0f;
            Xi[i] += cx * c3;
            Yi[i] += cy * c3;
            Zi[i] += cz * (1.0f - s2[i] * sqrtf(s2[i]));
        }
    }
}

/* accumulate_bent(ax, ay, az, coef, src, slots, nthreads): ax, ay, az (h, w) float32 += the bent
 * normal's quadrature terms of the azimuths b of a batch.
 *
 * Per azimuth b (radii r = cos(horizon elevation) in src[slots[b]], (h, w) in the same frame as
 * the sums: an azimuth swept in the transposed frame goes into sums of the transposed shape,
 * added at the end) and coefficients coef[b] = (w_b cos phi_b, w_b sin phi_b, w_b), float64
 * (nb, 3): ax += w_b cos phi_b (r^3 - 1), ay += w_b sin phi_b (r^3 - 1), az += w_b (1 - (1 -
 * r^2)^(3/2)), in float32. (r^3 - 1 rather than r^3: the unoccluded part integrates to 0 exactly,
 * so open sky adds exactly 0 whatever the rounded azimuths' spread; docs/ao.md.) Each texel's
 * terms are added in the same order (batches in turn, a batch's azimuths in order) whatever the
 * thread count. Every azimuth of the batch is added to a row before the next row, so the sums are
 * read and written once per batch. */
static const mr_ArgSpec ACCUMULATE_BENT_ARGS[] = {
    {"ax", 'a', "f", 2, 1}, {"ay", 'a', "f", 2, 1}, {"az", 'a', "f", 2, 1},
    {"coef", 'a', "d", 2, 0}, {"src", 'a', "f", 3, 0}, {"slots", 'a', "i", 1, 0},
    {"nthreads", 'i', NULL, 0, 0},
};
static PyObject *py_accumulate_bent(PyObject *self, PyObject *args)
{
    mr_Arg a[MR_NARGS(ACCUMULATE_BENT_ARGS)];
    if (mr_parse_args(args, ACCUMULATE_BENT_ARGS, MR_NARGS(ACCUMULATE_BENT_ARGS), a) != 0) return NULL;
    const int nthreads = (int)a[6].i;
    {
        const i64 h = a[0].view.shape[0], w = a[0].view.shape[1], nb = a[5].view.shape[0];
        int bad = a[3].view.shape[0] != nb || a[3].view.shape[1] != 3 || a[4].view.shape[1] != h || a[4].view.shape[2] != w;
        for (int i = 1; i < 3; i++) bad |= a[i].view.shape[0] != h || a[i].view.shape[1] != w;
        const int32_t *slots = a[5].view.buf;
        for (i64 b = 0; b < nb && !bad; b++) bad |= slots[b] < 0 || slots[b] >= a[4].view.shape[0];
        if (bad) {
            PyErr_SetString(PyExc_ValueError, "accumulate_bent: inconsistent shapes or slots");
            goto fail;
        }
        float *ax = a[0].view.buf, *ay = a[1].view.buf, *az = a[2].view.buf;
        const double *coef = a[3].view.buf;
        const float *src = a[4].view.buf;
        Py_BEGIN_ALLOW_THREADS
        MR_OMP_FOR(nthreads)
        for (i64 y = 0; y < h; y++) {
            for (i64 b = 0; b < nb; b++)
                bent_row(ax + y * w, ay + y * w, az + y * w, src + ((i64)slots[b] * h + y) * w, coef + 3 * b, w);
        }
        Py_END_ALLOW_THREADS
    }
    return mr_return(a, MR_NARGS(ACCUMULATE_BENT_ARGS), 1);
fail:
    return mr_return(a, MR_NARGS(ACCUMULATE_BENT_ARGS), 0);
}

/* finish_bent(acc, acct, has_t, out, nthreads): out (h, w, 3) float32 = the unit vector along the
 * bent normal's sums (accumulate_bent), in float64: acc (3, h, w) float32, plus, when has_t, the
 * sums of the azimuths swept in the transposed frame, acct (3, w, h), read transposed in tiles and
 * added in float32 first (as numpy's acc + acct.transpose would). z >= 0 by construction; a texel
 * whose sums are all 0 (every horizon at the zenith) gets (0, 0, 1). */
static const mr_ArgSpec FINISH_BENT_ARGS[] = {
    {"acc", 'a', "f", 3, 0}, {"acct", 'a', "f", 3, 0}, {"has_t", 'p', NULL, 0, 0},
    {"out", 'a', "f", 3, 1}, {"nthreads", 'i', NULL, 0, 0},
};
enum { FB_ACC, FB_ACCT, FB_HAS_T, FB_OUT, FB_NTHREADS };

static PyObject *py_finish_bent(PyObject *self, PyObject *args)
{
    mr_Arg a[MR_NARGS(FINISH_BENT_ARGS)];
    if (mr_parse_args(args, FINISH_BENT_ARGS, MR_NARGS(FINISH_BENT_ARGS), a) != 0) return NULL;
    const int nthreads = (int)a[FB_NTHREADS].i, has_t = (int)a[FB_HAS_T].i;
    const Py_buffer *va = &a[FB_ACC].view, *vt = &a[FB_ACCT].view, *vo = &a[FB_OUT].view;
    const i64 h = va->shape[1], w = va->shape[2];
    if (va->shape[0] != 3 || vo->shape[0] != h || vo->shape[1] != w || vo->shape[2] != 3 ||
        (has_t && (vt->shape[0] != 3 || vt->shape[1] != w || vt->shape[2] != h))) {
        PyErr_SetString(PyExc_ValueError, "finish_bent: shapes disagree");
        goto fail;
    }
    const float *acc = va->buf, *acct = vt->buf;
    float *out = vo->buf;
    const i64 hw = h * w, nty = (h + ACC_TILE - 1) / ACC_TILE;
    Py_BEGIN_ALLOW_THREADS
    MR_OMP_FOR(nthreads)
    for (i64 ty = 0; ty < nty; ty++) {
        float bt[3][ACC_TILE * ACC_TILE];
        const i64 y0 = ty * ACC_TILE, ny = imin(ACC_TILE, h - y0);
        for (i64 x0 = 0; x0 < w; x0 += ACC_TILE) {
            const i64 nx = imin(ACC_TILE, w - x0);
            if (has_t)
                for (int c = 0; c < 3; c++) tile(acct + c * hw, 1, h, w, y0, x0, ny, nx, bt[c]);
            for (i64 j = 0; j < ny; j++) {
                for (i64 ii = 0; ii < nx; ii++) {
                    const i64 i = (y0 + j) * w + x0 + ii, k = j * ACC_TILE + ii;
                    float sx = acc[i], sy = acc[hw + i], sz = acc[2 * hw + i];
                    if (has_t) {
                        sx += bt[0][k];
                        sy += bt[1][k];
                        sz += bt[2][k];
                    }
                    const double bx = sx, by = sy, bz = sz > 0.0f ? (double)sz : 0.0;
                    const double n = sqrt(bx * bx + by * by + bz * bz);
                    float *o = out + 3 * i;
                    if (n > 0.0) {
                        o[0] = (float)(bx / n);
                        o[1] = (float)(by / n);
                        o[2] = (float)(bz / n);
                    } else {
                        o[0] = 0.0f;
                        o[1] = 0.0f;
                        o[2] = 1.0f;
                    }
                }
            }
        }
    }
    Py_END_ALLOW_THREADS
    return mr_return(a, MR_NARGS(FINISH_BENT_ARGS), 1);
fail:
    return mr_return(a, MR_NARGS(FINISH_BENT_ARGS), 0);
}

/* horizon_sines(src, t, out, nthreads): out (h, w) float32 = sin(elevation) = sqrt(1 - r^2) (in
 * float64) from the radii r = cos(elevation) in src, (h, w), or (w, h) read transposed when t (in
 * tiles). */
static const mr_ArgSpec HORIZON_SINES_ARGS[] = {
    {"src", 'a', "f", 2, 0}, {"t", 'p', NULL, 0, 0}, {"out", 'a', "f", 2, 1},
    {"nthreads", 'i', NULL, 0, 0},
};
static PyObject *py_horizon_sines(PyObject *self, PyObject *args)
{
    mr_Arg a[MR_NARGS(HORIZON_SINES_ARGS)];
    if (mr_parse_args(args, HORIZON_SINES_ARGS, MR_NARGS(HORIZON_SINES_ARGS), a) != 0) return NULL;
    const int t = (int)a[1].i;
    const int nthreads = (int)a[3].i;
    {
        const i64 h = a[2].view.shape[0], w = a[2].view.shape[1];
        if (a[0].view.shape[0] != (t ? w : h) || a[0].view.shape[1] != (t ? h : w)) {
            PyErr_SetString(PyExc_ValueError, "horizon_sines: shapes disagree");
            goto fail;
        }
        const float *src = a[0].view.buf;
        float *out = a[2].view.buf;
        const i64 nty = (h + ACC_TILE - 1) / ACC_TILE;
        Py_BEGIN_ALLOW_THREADS
        MR_OMP_FOR(nthreads)
        for (i64 ty = 0; ty < nty; ty++) {
            float buf[ACC_TILE * ACC_TILE];
            const i64 y0 = ty * ACC_TILE, ny = imin(ACC_TILE, h - y0);
            for (i64 x0 = 0; x0 < w; x0 += ACC_TILE) {
                const i64 nx = imin(ACC_TILE, w - x0);
                tile(src, t, h, w, y0, x0, ny, nx, buf);
                for (i64 j = 0; j < ny; j++) {
                    float *o = out + (y0 + j) * w + x0;
                    const float *pb = buf + j * ACC_TILE;
                    double s[ACC_TILE];
                    for (i64 i = 0; i < nx; i++) s[i] = 1.0 - (double)pb[i] * (double)pb[i];
                    for (i64 i = 0; i < nx; i++) s[i] = s[i] > 0.0 ? s[i] : 0.0;
                    for (i64 i = 0; i < nx; i++) o[i] = (float)sqrt(s[i]);
                }
            }
        }
        Py_END_ALLOW_THREADS
    }
    return mr_return(a, MR_NARGS(HORIZON_SINES_ARGS), 1);
fail:
    return mr_return(a, MR_NARGS(HORIZON_SINES_ARGS), 0);
}

static PyMethodDef methods[] = {
    {"sweep_batch", py_sweep_batch, METH_VARARGS, "cos(horizon elevation) for a batch of azimuths of one frame"},
    {"accumulate", py_accumulate, METH_VARARGS, "acc += round(wt * ra * rb * FIXED_SCALE) (int32)"},
    {"finish", py_finish, METH_VARARGS, "out = clip(acc / norm, 0, 1)"},
    {"lowpass_occluded", py_lowpass_occluded, METH_VARARGS, "3x3 binomial, wrapped, blended in where ao < 1"},
    {"accumulate_bent", py_accumulate_bent, METH_VARARGS, "bent-normal quadrature sums of a batch"},
    {"finish_bent", py_finish_bent, METH_VARARGS, "unit vectors from the bent-normal sums"},
    {"horizon_sines", py_horizon_sines, METH_VARARGS, "sin(elevation) from cos(elevation)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef moduledef = {PyModuleDef_HEAD_INIT, "mrtool._native.ao",
                                       "AO kernels behind mrtool.ao (C99; mrtool/_native/ao.c).", -1, methods};

PyMODINIT_FUNC PyInit_ao(void)
{
    PyObject *m = PyModule_Create(&moduledef);
    if (!m) return NULL;
    if (PyModule_AddObject(m, "FIXED_SCALE", PyFloat_FromDouble(FIXED_SCALE)) < 0 ||
        PyModule_AddIntConstant(m, "UNSHEAR_STRIP", UNSHEAR_STRIP) < 0 ||
        PyModule_AddIntConstant(m, "HAVE_OPENMP", mr_have_openmp()) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
