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

/* Release the first n buffers of views (those mr_buffer() filled), on success and on failure alike. */
static inline void mr_release(Py_buffer *views, int n)
{
    for (int i = 0; i < n; i++) PyBuffer_Release(&views[i]);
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
