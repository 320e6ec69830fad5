/* Shared by mrtool's native kernel modules (mrtool/_native/<name>.c).
 *
 * Arrays arrive through the buffer protocol: the Python wrapper in the owning module has already
 * made them C-contiguous with the right dtype; mr_buffer() checks again (format, item size,
 * dimension count, writability) so a wrong call fails with a TypeError instead of reading garbage.
 * Kernels release the GIL (Py_BEGIN_ALLOW_THREADS) around their loops and take the thread count as
 * an argument (MR_OMP_FOR below), so mrtool.threads decides it as it did for numba.
 */
#ifndef MRTOOL_NATIVE_COMMON_H
#define MRTOOL_NATIVE_COMMON_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <string.h>

#ifdef MRTOOL_OPENMP
#include <omp.h>
#define MR_PRAGMA(x) _Pragma(#x)
/* a parallel for over the next loop on `nthreads` threads, dynamic schedule in chunks of 1 */
#define MR_OMP_FOR(nthreads) MR_PRAGMA(omp parallel for schedule(dynamic, 1) num_threads(nthreads))
#else
#define MR_OMP_FOR(nthreads)
#endif

/* Get a C-contiguous buffer of `ndim` dimensions whose items have struct format `fmt` ("f", "d",
 * "i", "q", "B", "H", "?"...; a leading '=', '<' or '@' is ignored). writable: 1 to require a
 * writable buffer. Returns 0 on success (release with PyBuffer_Release), -1 with a TypeError set. */
static int mr_buffer(PyObject *obj, Py_buffer *view, const char *name, const char *fmt, int ndim,
                     int writable)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) != 0) {
        PyErr_Format(PyExc_TypeError, "%s: need a C-contiguous%s array", name,
                     writable ? " writable" : "");
        return -1;
    }
    const char *f = view->format ? view->format : "B";
    if (*f == '=' || *f == '<' || *f == '@') f++;
    if (strcmp(f, fmt) != 0 || (ndim >= 0 && view->ndim != ndim)) {
        PyErr_Format(PyExc_TypeError, "%s: need a %d-d array of format '%s', got %d-d '%s'", name,
                     ndim, fmt, view->ndim, f);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* Positional arguments by a table: one mr_ArgSpec per argument, an array ('a': struct format,
 * dimensions (-1: any), writable) or a number ('d' float, 'i' integer, 'p' truth value). Integer
 * arrays of format "q" (int64) accept "l" too, as numpy writes where long is 64 bits.
 * mr_parse_args() fills one mr_Arg per spec (the buffer view, or d / i) and on failure releases
 * what it took and sets the Python error; mr_release_args() releases the views afterwards. Every
 * kernel wrapper parses its arguments this way. */
typedef struct {
    const char *name;
    char kind;
    const char *fmt;
    int ndim;
    int writable;
} mr_ArgSpec;

typedef struct {
    Py_buffer view;
    int held;
    double d;
    long long i;
} mr_Arg;

#define MR_NARGS(specs) ((int)(sizeof(specs) / sizeof((specs)[0])))
#define MR_LEN(a) ((int64_t)((a).view.len / (a).view.itemsize))
#define MR_SHAPE(a, k) ((int64_t)(a).view.shape[k])

static inline void mr_release_args(mr_Arg *a, int n)
{
    for (int k = 0; k < n; k++)
        if (a[k].held) {
            PyBuffer_Release(&a[k].view);
            a[k].held = 0;
        }
}

/* A wrapper's way out: release its arguments, then None (ok) or NULL (the error already set). */
static inline PyObject *mr_return(mr_Arg *a, int n, int ok)
{
    mr_release_args(a, n);
    if (ok) Py_RETURN_NONE;
    return NULL;
}

static int mr_parse_args(PyObject *args, const mr_ArgSpec *spec, int n, mr_Arg *out)
{
    if (!PyTuple_Check(args) || PyTuple_GET_SIZE(args) != n) {
        PyErr_Format(PyExc_TypeError, "expected %d arguments, got %zd", n,
                     PyTuple_Check(args) ? PyTuple_GET_SIZE(args) : (Py_ssize_t)-1);
        return -1;
    }
    for (int k = 0; k < n; k++) out[k].held = 0;
    for (int k = 0; k < n; k++) {
        PyObject *o = PyTuple_GET_ITEM(args, k);
        const mr_ArgSpec *s = &spec[k];
        if (s->kind == 'a') {
            if (strcmp(s->fmt, "q") == 0 && sizeof(long) == 8) {
                if (mr_buffer(o, &out[k].view, s->name, "l", s->ndim, s->writable) != 0) {
                    PyErr_Clear();
                    if (mr_buffer(o, &out[k].view, s->name, "q", s->ndim, s->writable) != 0) goto fail;
                }
            } else if (mr_buffer(o, &out[k].view, s->name, s->fmt, s->ndim, s->writable) != 0) {
                goto fail;
            }
            out[k].held = 1;
        } else if (s->kind == 'd') {
            out[k].d = PyFloat_AsDouble(o);
            if (out[k].d == -1.0 && PyErr_Occurred()) goto fail;
        } else if (s->kind == 'p') {
            const int t = PyObject_IsTrue(o);
            if (t < 0) goto fail;
            out[k].i = t;
        } else {
            out[k].i = PyLong_AsLongLong(o);
            if (out[k].i == -1 && PyErr_Occurred()) goto fail;
        }
    }
    return 0;
fail:
    mr_release_args(out, n);
    return -1;
}

/* Whether this build runs kernels on several threads (OpenMP found at build time). */
static inline int mr_have_openmp(void)
{
#ifdef MRTOOL_OPENMP
    return 1;
#else
    return 0;
#endif
}

#endif
