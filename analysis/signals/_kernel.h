/* Shared by the compiled analysis kernel's sources (_kernel.c: the module; _kernel_band.c: the band, envelope
 * and noise floor; _kernel_peaks.c: peaks and episodes; _kernel_crank.c: the crank angle). */
#ifndef LABRIG_KERNEL_H
#define LABRIG_KERNEL_H

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>
#if defined(__SSE2__)
#include <emmintrin.h>
#endif

#define MAD_TO_SIGMA 1.482602218505602  /* impact_params.MAD_TO_SIGMA */

/* a buffer of whole items, else ValueError */
static inline int need(Py_buffer *b, Py_ssize_t itemsize, const char *name) {
    if (b->len % itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: buffer of %zd bytes is not a whole number of %zd-byte items", name,
                     b->len, itemsize);
        return 0;
    }
    return 1;
}

/* is any of b[0:n] above level (NaN is not)? 32 at a time with SSE2 where the compiler has it (x86-64 always);
 * gcc does not vectorise the plain loop (a comparison's int result beside double loads) */
static inline int any_above(const double *b, Py_ssize_t n, double level) {
    int any = 0;
    for (Py_ssize_t j = 0; j < n; j++) any |= b[j] > level;
    return any;
}
#if defined(__SSE2__)
static inline int any_above32(const double *b, double level) {
    const __m128d lv = _mm_set1_pd(level);
    __m128d acc = _mm_setzero_pd();
    for (int j = 0; j < 32; j += 2) acc = _mm_or_pd(acc, _mm_cmpgt_pd(_mm_loadu_pd(b + j), lv));
    return _mm_movemask_pd(acc);
}
#else
static inline int any_above32(const double *b, double level) { return any_above(b, 32, level); }
#endif

/* NaN-propagating maximum (np.maximum) */
static inline double nanmax2(double m, double x) { return (!(m >= x) && m == m) ? x : m; }

/* argmax over x[lo..hi] (inclusive; hi < lo: lo alone), as np.argmax: the first maximum, the first NaN if any */
static inline Py_ssize_t first_argmax(const double *x, Py_ssize_t lo, Py_ssize_t hi) {
    Py_ssize_t best = lo;
    for (Py_ssize_t j = lo + 1; j <= hi; j++) {
        if (x[best] != x[best]) break;
        if (x[j] > x[best] || x[j] != x[j]) best = j;
    }
    return best;
}

/* floor of a double well inside the int64 range, without libm's call: truncate, then step down for negative
 * non-integers */
static inline double floor_fast(double t) {
    const double r = (double)(int64_t)t;
    return r > t ? r - 1.0 : r;
}

PyObject *k_filtfilt(PyObject *self, PyObject *args);
PyObject *k_interp_many(PyObject *self, PyObject *args);
PyObject *k_envelope(PyObject *self, PyObject *args);
PyObject *k_noise_floor(PyObject *self, PyObject *args);
PyObject *k_local_peaks(PyObject *self, PyObject *args);
PyObject *k_select_distance(PyObject *self, PyObject *args);
PyObject *k_window_max(PyObject *self, PyObject *args);
PyObject *k_burst_peaks(PyObject *self, PyObject *args);
PyObject *k_episode_onsets(PyObject *self, PyObject *args);
PyObject *k_group_episodes(PyObject *self, PyObject *args);
PyObject *k_speed_angle(PyObject *self, PyObject *args);

#endif
