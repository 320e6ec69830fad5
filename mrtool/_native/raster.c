/* The preview's z-buffer rasteriser: which triangle each pixel centre sees.
 *
 * Called only through mrtool.preview.raster.rasterise(). Triangles are drawn in order on one thread:
 * the z-test is strict, so of two triangles at the same depth the first drawn keeps the pixel, and
 * the result is the same whatever mrtool's thread count.
 */
#include "common.h"

#include <math.h>
#include <stdint.h>

static inline double min3(double a, double b, double c)
{
    /* Python's min(a, b, c): the first of the smallest */
    double m = a;
    if (b < m) m = b;
    if (c < m) m = c;
    return m;
}

static inline double max3(double a, double b, double c)
{
    double m = a;
    if (b > m) m = b;
    if (c > m) m = c;
    return m;
}

/* Draw one screen-space triangle: pixel centres inside it (inclusive edges, tolerance tol in
 * barycentric units) whose interpolated 1/z is nearer than the z-buffer's get triangle index f. */
static void raster_tri(double x0, double y0, double iz0, double x1, double y1, double iz1, double x2,
                       double y2, double iz2, int32_t f, double tol, int64_t h, int64_t w,
                       int32_t *tri_id, double *zbuf)
{
    double area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0);
    if (area == 0.0 || !isfinite(area)) return;
    double inv_area = 1.0 / area;
    /* the pixel range, clamped before converting so that far-off vertices cannot overflow */
    double jlo = ceil(min3(x0, x1, x2) - 0.5), jhi = floor(max3(x0, x1, x2) - 0.5);
    double ilo = ceil(min3(y0, y1, y2) - 0.5), ihi = floor(max3(y0, y1, y2) - 0.5);
    if (!(jlo <= jhi && ilo <= ihi)) return;
    int64_t jmin = jlo > 0.0 ? (jlo < (double)w ? (int64_t)jlo : w) : 0;
    int64_t jmax = jhi < (double)(w - 1) ? (jhi >= 0.0 ? (int64_t)jhi : -1) : w - 1;
    int64_t imin = ilo > 0.0 ? (ilo < (double)h ? (int64_t)ilo : h) : 0;
    int64_t imax = ihi < (double)(h - 1) ? (ihi >= 0.0 ? (int64_t)ihi : -1) : h - 1;
    for (int64_t i = imin; i <= imax; i++) {
        double py = (double)i + 0.5;
        for (int64_t j = jmin; j <= jmax; j++) {
            double px = (double)j + 0.5;
            double w0 = ((x1 - px) * (y2 - py) - (x2 - px) * (y1 - py)) * inv_area;
            double w1 = ((x2 - px) * (y0 - py) - (x0 - px) * (y2 - py)) * inv_area;
            double w2 = 1.0 - w0 - w1;
            if (w0 < -tol || w1 < -tol || w2 < -tol) continue;
            double iz = w0 * iz0 + w1 * iz1 + w2 * iz2;
            if (iz > zbuf[i * w + j]) {
                zbuf[i * w + j] = iz;
                tri_id[i * w + j] = f;
            }
        }
    }
}

/* raster(xc, yc, zc, tris, tanx, tany, near, tol, tri_id, zbuf, nthreads)
 *
 * Nearest triangle per pixel centre; zbuf holds 1/z (0 = empty, larger is nearer). xc, yc, zc:
 * camera-space vertex coordinates (right, up, forward). Triangles are drawn from both sides (the
 * relief kernel flips the frame of a back face), with an inclusive edge test so shared edges leave
 * no crack. A triangle crossing the near plane z = near is clipped against it (the part in front is
 * drawn, fanned into at most two triangles), so close-ups keep their foreground. nthreads is
 * accepted like every kernel's but the drawing is serial (see the top of this file). */
static const mr_ArgSpec RASTER_ARGS[] = {
    {"xc", 'a', "d", 1, 0}, {"yc", 'a', "d", 1, 0}, {"zc", 'a', "d", 1, 0}, {"tris", 'a', "i", 2, 0},
    {"tanx", 'd', NULL, 0, 0}, {"tany", 'd', NULL, 0, 0}, {"near", 'd', NULL, 0, 0}, {"tol", 'd', NULL, 0, 0},
    {"tri_id", 'a', "i", 2, 1}, {"zbuf", 'a', "d", 2, 1}, {"nthreads", 'i', NULL, 0, 0},
};
enum { XC, YC, ZC, TRIS, TANX, TANY, NEAR, TOL, TRI_ID, ZBUF, NTHREADS };

static PyObject *py_raster(PyObject *self, PyObject *args)
{
    (void)self;
    mr_Arg a[MR_NARGS(RASTER_ARGS)];
    if (mr_parse_args(args, RASTER_ARGS, MR_NARGS(RASTER_ARGS), a) != 0) return NULL;
    const double tanx = a[TANX].d, tany = a[TANY].d, near = a[NEAR].d, tol = a[TOL].d;
    const Py_buffer *bx = &a[XC].view, *by = &a[YC].view, *bz = &a[ZC].view, *bt = &a[TRIS].view,
                    *bid = &a[TRI_ID].view, *bzb = &a[ZBUF].view;
    int64_t nv = bx->shape[0], nt = bt->shape[0], h = bid->shape[0], w = bid->shape[1];
    if (by->shape[0] != nv || bz->shape[0] != nv || bt->shape[1] != 3 || bzb->shape[0] != h
        || bzb->shape[1] != w) {
        PyErr_SetString(PyExc_ValueError,
                        "raster: xc, yc, zc (V,), tris (F, 3), tri_id and zbuf (H, W) disagree");
        goto fail;
    }
    const double *xc = bx->buf, *yc = by->buf, *zc = bz->buf;
    const int32_t *tris = bt->buf;
    for (int64_t k = 0; k < 3 * nt; k++)
        if (tris[k] < 0 || tris[k] >= nv) {
            PyErr_SetString(PyExc_ValueError, "raster: a triangle names a vertex that does not exist");
            goto fail;
        }
    int32_t *tri_id = bid->buf;
    double *zbuf = bzb->buf;
    Py_BEGIN_ALLOW_THREADS
    double px[4], py[4], pz[4], sx[4], sy[4], iz[4];
    for (int64_t f = 0; f < nt; f++) {
        const int32_t *t = tris + 3 * f;
        int n_in = 0;
        for (int k = 0; k < 3; k++)
            if (zc[t[k]] >= near) n_in += 1;
        if (n_in == 0) continue;
        /* clip the polygon against z >= near (Sutherland-Hodgman, one plane): at most 4 vertices */
        int m = 0;
        for (int k = 0; k < 3; k++) {
            int32_t a = t[k], b = t[(k + 1) % 3];
            int ina = zc[a] >= near, inb = zc[b] >= near;
            if (ina) {
                px[m] = xc[a];
                py[m] = yc[a];
                pz[m] = zc[a];
                m++;
            }
            if (ina != inb) {
                double s = (near - zc[a]) / (zc[b] - zc[a]);
                px[m] = xc[a] + s * (xc[b] - xc[a]);
                py[m] = yc[a] + s * (yc[b] - yc[a]);
                pz[m] = near;
                m++;
            }
        }
        for (int k = 0; k < m; k++) {
            iz[k] = 1.0 / pz[k];
            sx[k] = (px[k] * iz[k] / tanx + 1.0) * 0.5 * (double)w;
            sy[k] = (1.0 - py[k] * iz[k] / tany) * 0.5 * (double)h;
        }
        for (int k = 1; k < m - 1; k++)
            raster_tri(sx[0], sy[0], iz[0], sx[k], sy[k], iz[k], sx[k + 1], sy[k + 1], iz[k + 1],
                       (int32_t)f, tol, h, w, tri_id, zbuf);
    }
    Py_END_ALLOW_THREADS
    return mr_return(a, MR_NARGS(RASTER_ARGS), 1);
fail:
    return mr_return(a, MR_NARGS(RASTER_ARGS), 0);
}

static PyMethodDef methods[] = {
    {"raster", py_raster, METH_VARARGS,
     "raster(xc, yc, zc, tris, tanx, tany, near, tol, tri_id, zbuf, nthreads): nearest triangle "
     "per pixel centre (mrtool.preview.raster.rasterise)."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "mrtool._native.raster",
                                    "The preview's z-buffer rasteriser (mrtool.preview.raster).", -1,
                                    methods};

PyMODINIT_FUNC PyInit_raster(void)
{
    return PyModule_Create(&module);
}
