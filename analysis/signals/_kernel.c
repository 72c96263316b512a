/* The analysis' per-sample loops, compiled (labrig.analysis.signals._kernel).
 *
 * Optional: when this extension is not built (no C compiler at install time), kernel.py runs the same
 * steps with numpy and scipy. Every function here gives bit for bit what its numpy/scipy counterpart gives
 * (tests/test_kernel.py compares them on random, quantised and real signals):
 *
 *   filtfilt         impact_band.highpass: scipy.signal.sosfiltfilt's odd extension and two sosfilt passes
 *   envelope         sqrt(scipy.ndimage.uniform_filter1d(hp * hp, size, mode="nearest")), and |hp|
 *   local_peaks      scipy.signal.find_peaks' local maxima (plateau midpoints) with its height test
 *   select_distance  scipy.signal.find_peaks' distance rule, given the same np.argsort of the heights
 *   noise_floor      impact_band._noise_from_hp of one block: the masked medians (radix select) and the RMS
 *                    (numpy's pairwise sums)
 *   active_runs      impact_episodes.active_runs: the stretches where the envelope reaches a level
 *   window_max       impact_episodes.window_peaks: the largest (|value|) in each window, only there
 *   group_episodes   impact_episodes.group_episodes: bursts into episodes (bounce trains), their representatives
 *   burst_peaks,     impact_episodes' burst peaks and episode onsets, each window walked per burst instead of
 *   episode_onsets   gathered into a bursts x longest-window matrix
 *   quiet_reads      the noise floor's masked reads: every step-th sample with no loud sample near it
 *   speed_angle      cycles.crank_angle's speed-weighted crank angle and revolution of every sample
 *
 * Arrays come in as buffers (numpy arrays, C-contiguous; float64 / intp / uint8 as named), outputs are
 * buffers the caller allocates. No numpy headers: the module builds with the Python headers alone. The loops
 * run without the GIL.
 */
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


static int need(Py_buffer *b, Py_ssize_t itemsize, const char *name) {
    if (b->len % itemsize) {
        PyErr_Format(PyExc_ValueError, "%s: buffer of %zd bytes is not a whole number of %zd-byte items", name,
                     b->len, itemsize);
        return 0;
    }
    return 1;
}

/* run the second-order sections over x[0:n] in place, from zi (n_sections x 2, updated), as scipy's sosfilt
 * (_sosfilt.pyx: direct form II transposed, the same operations in the same order) */
static void sos_run(const double *sos, Py_ssize_t nsec, double *zi, double *x, Py_ssize_t n, Py_ssize_t stride) {
    for (Py_ssize_t i = 0; i < n; i++) {
        double cur = x[i * stride];
        for (Py_ssize_t s = 0; s < nsec; s++) {
            const double *c = sos + 6 * s;
            double *z = zi + 2 * s;
            const double nw = c[0] * cur + z[0];
            z[0] = c[1] * cur - c[4] * nw + z[1];
            z[1] = c[2] * cur - c[5] * nw;
            cur = nw;
        }
        x[i * stride] = cur;
    }
}

/* filtfilt(x, sos, zi, pad, work, out): impact_band.highpass (scipy's sosfiltfilt: odd extension by pad
 * samples, forward from zi * first, backward from zi * last) into out; work holds len(x) + 2 pad samples. */
static PyObject *filtfilt(PyObject *self, PyObject *args) {
    Py_buffer xb, sb, zb, wb, ob;
    Py_ssize_t pad;
    if (!PyArg_ParseTuple(args, "y*y*y*nw*w*", &xb, &sb, &zb, &pad, &wb, &ob)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = xb.len / 8, nsec = sb.len / 48, len = n + 2 * pad;
    double *zi = NULL;
    if (!need(&xb, 8, "x") || sb.len != 48 * nsec || zb.len != 16 * nsec || nsec < 1 || pad < 1 || pad >= n ||
        wb.len / 8 < len || ob.len != xb.len) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "filtfilt: bad buffers (sos n x 6, zi n x 2, 1 <= pad < len(x))");
        goto done;
    }
    zi = (double *)malloc((size_t)(2 * nsec) * sizeof(double));
    if (!zi) { PyErr_NoMemory(); goto done; }
    {
        const double *x = (const double *)xb.buf, *sos = (const double *)sb.buf, *zi0 = (const double *)zb.buf;
        double *y = (double *)wb.buf, *out = (double *)ob.buf;
        Py_BEGIN_ALLOW_THREADS
        const double head = 2 * x[0], tail = 2 * x[n - 1];
        for (Py_ssize_t k = 0; k < pad; k++) y[k] = head - x[pad - k];
        memcpy(y + pad, x, (size_t)n * sizeof(double));
        for (Py_ssize_t k = 0; k < pad; k++) y[pad + n + k] = tail - x[n - 2 - k];
        for (Py_ssize_t k = 0; k < 2 * nsec; k++) zi[k] = zi0[k] * y[0];
        sos_run(sos, nsec, zi, y, len, 1);
        for (Py_ssize_t k = 0; k < 2 * nsec; k++) zi[k] = zi0[k] * y[len - 1];
        sos_run(sos, nsec, zi, y + len - 1, len, -1);  /* backwards, in place */
        memcpy(out, y + pad, (size_t)n * sizeof(double));
        Py_END_ALLOW_THREADS
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(zi);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&zb);
    PyBuffer_Release(&wb);
    PyBuffer_Release(&ob);
    return ret;
}

/* envelope(hp, size, env_out, mag_out): the RMS envelope and |hp|. The running mean is ndimage's (scipy 1.17):
 * the line extended by its edge values (size / 2 before, the rest after), a running sum of the window (the
 * first one summed, then each step adding entering - leaving), divided by size at each output. */
static PyObject *envelope(PyObject *self, PyObject *args) {
    Py_buffer hp, env, mag;
    Py_ssize_t size;
    if (!PyArg_ParseTuple(args, "y*nw*w*", &hp, &size, &env, &mag)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = hp.len / 8;
    if (!need(&hp, 8, "hp") || env.len != hp.len || mag.len != hp.len || size < 1) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "envelope: env and mag must match hp; size >= 1");
        goto done;
    }
    if (n == 0) { ret = Py_None; Py_INCREF(ret); goto done; }
    {
        const double *x = (const double *)hp.buf;
        double *e = (double *)env.buf, *m = (double *)mag.buf;
        const Py_ssize_t size1 = size / 2, size2 = size - size1 - 1;
        const double sz = (double)size;
        Py_BEGIN_ALLOW_THREADS
        /* the running sum of squares of the extended line (index clamped: mode "nearest"); the bulk of the line
         * needs no clamp. e[] holds the sums, then the mean's square root (np.maximum(v, 0) keeps NaN) */
#define SQ(i) ({ Py_ssize_t _j = (i) < 0 ? 0 : ((i) >= n ? n - 1 : (i)); x[_j] * x[_j]; })
        double tmp = 0.0;
        for (Py_ssize_t ll = -size1; ll <= size2; ll++) tmp += SQ(ll);
        e[0] = tmp;
        Py_ssize_t bulk_lo = size1 + 1, bulk_hi = n - size2;  /* ll in [bulk_lo, bulk_hi): no clamp */
        if (bulk_lo < 1) bulk_lo = 1;
        if (bulk_hi < bulk_lo) bulk_hi = bulk_lo;
        Py_ssize_t ll = 1;
        for (; ll < bulk_lo && ll < n; ll++) { tmp += SQ(ll + size2) - SQ(ll - size1 - 1); e[ll] = tmp; }
        for (; ll < bulk_hi && ll < n; ll++) {
            const double in = x[ll + size2], out = x[ll - size1 - 1];
            tmp += in * in - out * out;
            e[ll] = tmp;
        }
        for (; ll < n; ll++) { tmp += SQ(ll + size2) - SQ(ll - size1 - 1); e[ll] = tmp; }
#undef SQ
        for (Py_ssize_t i = 0; i < n; i++) {
            const double v = e[i] / sz;
            e[i] = sqrt((v >= 0.0 || v != v) ? v : 0.0);
            m[i] = fabs(x[i]);
        }
        Py_END_ALLOW_THREADS
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&hp);
    PyBuffer_Release(&env);
    PyBuffer_Release(&mag);
    return ret;
}

/* local_peaks(x, hmin, h_low, out) -> m: scipy's _local_maxima_1d (a sample, or the midpoint of a plateau, with a
 * smaller neighbour on each side), kept where hmin <= x[peak]; hmin has one value or one per sample, h_low is
 * min(hmin) (or lower). */
static PyObject *local_peaks(PyObject *self, PyObject *args) {
    Py_buffer xb, hb, ob;
    double h_low;
    if (!PyArg_ParseTuple(args, "y*y*dw*", &xb, &hb, &h_low, &ob)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = xb.len / 8, nh = hb.len / 8;
    if (!need(&xb, 8, "x") || !need(&hb, 8, "hmin") || !need(&ob, 8, "out")) goto done;
    if (!(nh == 1 || nh == n) || ob.len / 8 < n / 2 + 1) {
        PyErr_SetString(PyExc_ValueError, "local_peaks: hmin must have 1 or len(x) values, out len(x) // 2 + 1");
        goto done;
    }
    {
        const double *x = (const double *)xb.buf, *h = (const double *)hb.buf;
        int64_t *out = (int64_t *)ob.buf;
        Py_ssize_t m = 0, i = 1, i_max = n - 1;
        Py_BEGIN_ALLOW_THREADS
        while (i < i_max) {
            /* a peak's plateau has its value from its first sample on: below every threshold, none starts here
             * (the test is a pure function of the plateau, so skipping a sample cannot hide a later peak) */
            if (x[i] >= h_low && x[i - 1] < x[i]) {
                Py_ssize_t ahead = i + 1;
                while (ahead < i_max && x[ahead] == x[i]) ahead++;
                if (x[ahead] < x[i]) {
                    Py_ssize_t mid = (i + ahead - 1) / 2;
                    if (h[nh == 1 ? 0 : mid] <= x[mid]) out[m++] = mid;
                    i = ahead;
                }
            }
            i++;
        }
        Py_END_ALLOW_THREADS
        ret = PyLong_FromSsize_t(m);
    }
done:
    PyBuffer_Release(&xb);
    PyBuffer_Release(&hb);
    PyBuffer_Release(&ob);
    return ret;
}

/* select_distance(peaks, order, distance, keep): scipy's _select_by_peak_distance. order = np.argsort of the
 * peaks' heights (the caller's, so that equal heights resolve as scipy's do); distance already ceil-ed. */
static PyObject *select_distance(PyObject *self, PyObject *args) {
    Py_buffer pb, ob, kb;
    Py_ssize_t distance;
    if (!PyArg_ParseTuple(args, "y*y*nw*", &pb, &ob, &distance, &kb)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = pb.len / 8;
    if (!need(&pb, 8, "peaks") || ob.len != pb.len || kb.len != n) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "select_distance: order and keep must match peaks");
        goto done;
    }
    {
        const int64_t *p = (const int64_t *)pb.buf, *order = (const int64_t *)ob.buf;
        uint8_t *keep = (uint8_t *)kb.buf;
        int bad = 0;
        Py_BEGIN_ALLOW_THREADS
        memset(keep, 1, (size_t)n);
        for (Py_ssize_t i = n - 1; i >= 0; i--) {
            int64_t j = order[i];
            if (j < 0 || j >= n) { bad = 1; break; }
            if (!keep[j]) continue;
            for (int64_t k = j - 1; k >= 0 && p[j] - p[k] < distance; k--) keep[k] = 0;
            for (int64_t k = j + 1; k < n && p[k] - p[j] < distance; k++) keep[k] = 0;
        }
        Py_END_ALLOW_THREADS
        if (bad) { PyErr_SetString(PyExc_ValueError, "select_distance: order is not a permutation"); goto done; }
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&pb);
    PyBuffer_Release(&ob);
    PyBuffer_Release(&kb);
    return ret;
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

/* quiet[r] = 1 for the read samples r * step of mag (r < m) that no sample above level lies within half of
 * (impact_band._loud_near, negated: a window clipped to the array) */
static void mark_quiet(const double *mag, Py_ssize_t n, double level, Py_ssize_t half, Py_ssize_t step,
                       uint8_t *quiet, Py_ssize_t m) {
    Py_ssize_t done_to = -1;  /* read samples up to here are cleared already (windows overlap) */
    memset(quiet, 1, (size_t)m);
    for (Py_ssize_t i0 = 0; i0 < n; i0 += 32) {
        const Py_ssize_t i1 = i0 + 32 < n ? i0 + 32 : n;
        /* most blocks of 32 hold no loud sample: one vector test each */
        if (i1 - i0 == 32 ? !any_above32(mag + i0, level) : !any_above(mag + i0, i1 - i0, level)) continue;
        for (Py_ssize_t i = i0; i < i1; i++) {
            if (mag[i] > level) {
                Py_ssize_t lo = i - half, hi = i + half;  /* the window; its read samples are cleared */
                Py_ssize_t r0 = lo <= 0 ? 0 : (lo + step - 1) / step;
                Py_ssize_t r1 = hi / step;
                if (r1 >= m) r1 = m - 1;
                if (r0 <= done_to) r0 = done_to + 1;
                for (Py_ssize_t r = r0; r <= r1; r++) quiet[r] = 0;
                if (r1 > done_to) done_to = r1;
            }
        }
    }
}

/* numpy's pairwise summation of a contiguous float64 array (np.add.reduce: 8 accumulators per block of up to
 * 128, halves above), so that a mean here is np.mean's to the bit */
static double pairwise_sum(const double *a, Py_ssize_t n) {
    if (n < 8) {
        double res = 0.;
        for (Py_ssize_t i = 0; i < n; i++) res += a[i];
        return res;
    }
    if (n <= 128) {
        double r[8];
        Py_ssize_t i;
        for (int j = 0; j < 8; j++) r[j] = a[j];
        for (i = 8; i < n - (n % 8); i += 8)
            for (int j = 0; j < 8; j++) r[j] += a[i + j];
        double res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for (; i < n; i++) res += a[i];
        return res;
    }
    Py_ssize_t n2 = n / 2;
    n2 -= n2 % 8;
    return pairwise_sum(a, n2) + pairwise_sum(a + n2, n - n2);
}

/* the k-th smallest of n non-negative doubles (their bit patterns sort as the values do): a radix select on
 * 8-bit digits from the top (a digit all candidates share costs one counting pass, no copy). a is the working
 * copy (reordered, shrunk). *rank: k's rank among the last few candidates (0: the (k-1)-th lies outside them). */
static double select_nonneg(uint64_t *a, Py_ssize_t n, Py_ssize_t k, Py_ssize_t *rank) {
    int32_t count[4][256];  /* four interleaved histograms: equal digits in a row do not wait on one counter */
    for (int shift = 56; shift >= 0 && n > 16; shift -= 8) {
        memset(count, 0, sizeof count);
        Py_ssize_t i = 0;
        for (; i + 4 <= n; i += 4) {
            count[0][(a[i] >> shift) & 255]++;
            count[1][(a[i + 1] >> shift) & 255]++;
            count[2][(a[i + 2] >> shift) & 255]++;
            count[3][(a[i + 3] >> shift) & 255]++;
        }
        for (; i < n; i++) count[0][(a[i] >> shift) & 255]++;
        uint64_t bkt = 0;
        Py_ssize_t c;
        for (;; bkt++) {
            c = count[0][bkt] + count[1][bkt] + count[2][bkt] + count[3][bkt];
            if (k < c) break;
            k -= c;
        }
        if (c == n) continue;  /* every candidate has this digit */
        Py_ssize_t m = 0;
        for (i = 0; i < n; i++) {
            const uint64_t v = a[i];
            a[m] = v;
            m += ((v >> shift) & 255) == bkt;
        }
        n = m;
    }
    for (Py_ssize_t i = 1; i < n; i++) {  /* a few left: insertion sort */
        const uint64_t v = a[i];
        Py_ssize_t j = i;
        while (j > 0 && a[j - 1] > v) { a[j] = a[j - 1]; j--; }
        a[j] = v;
    }
    *rank = k;
    double out;
    memcpy(&out, &a[k], sizeof out);
    return out;
}

/* impact_band._median of m non-negative values (NaN if one is NaN); work: m words */
static double median_nonneg(const double *v, Py_ssize_t m, uint64_t *work) {
    if (m == 0) return NAN;
    for (Py_ssize_t i = 0; i < m; i++) if (v[i] != v[i]) return NAN;
    memcpy(work, v, (size_t)m * sizeof(double));
    Py_ssize_t rank;
    const double hi = select_nonneg(work, m, m / 2, &rank);
    if (m % 2) return hi;
    double lower;
    if (rank > 0) memcpy(&lower, &work[rank - 1], sizeof lower);  /* the (k-1)-th is among the last candidates */
    else {
        memcpy(work, v, (size_t)m * sizeof(double));
        lower = select_nonneg(work, m, m / 2 - 1, &rank);
    }
    return (lower + hi) / 2.0;
}

/* noise_floor(hp, mag, half, half_rms, subsample) -> sigma: impact_band._noise_from_hp of one block, whole */
static PyObject *noise_floor(PyObject *self, PyObject *args) {
    Py_buffer hb, mb;
    Py_ssize_t half, half_rms, subsample;
    if (!PyArg_ParseTuple(args, "y*y*nnn", &hb, &mb, &half, &half_rms, &subsample)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = mb.len / 8;
    double *vals = NULL;
    uint64_t *work = NULL;
    uint8_t *quiet = NULL;
    if (!need(&mb, 8, "mag") || hb.len != mb.len || n < 1 || half < 0 || half_rms < 0 || subsample < 1) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "noise_floor: hp and mag of one length >= 1");
        goto done;
    }
    {
        const Py_ssize_t step = n / subsample > 1 ? n / subsample : 1;
        const Py_ssize_t m = (n - 1) / step + 1;
        const Py_ssize_t min_quiet = m / 5 > 25 ? m / 5 : 25;
        vals = (double *)malloc((size_t)m * sizeof(double));
        work = (uint64_t *)malloc((size_t)m * sizeof(uint64_t));
        quiet = (uint8_t *)malloc((size_t)m);
        if (!vals || !work || !quiet) { PyErr_NoMemory(); goto done; }
        const double *hp = (const double *)hb.buf, *mag = (const double *)mb.buf;
        double sigma;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t r = 0; r < m; r++) vals[r] = mag[r * step];
        sigma = MAD_TO_SIGMA * median_nonneg(vals, m, work);
        for (int it = 0; it < 2; it++) {
            if (!isfinite(sigma) || sigma <= 0) break;
            mark_quiet(mag, n, 5.0 * sigma, half, step, quiet, m);
            Py_ssize_t q = 0;
            for (Py_ssize_t r = 0; r < m; r++) { vals[q] = mag[r * step]; q += quiet[r]; }
            if (q < min_quiet) break;
            sigma = MAD_TO_SIGMA * median_nonneg(vals, q, work);
        }
        if (isfinite(sigma) && sigma > 0) {
            mark_quiet(mag, n, 6.0 * sigma, half_rms, step, quiet, m);
            Py_ssize_t q = 0;
            for (Py_ssize_t r = 0; r < m; r++) { vals[q] = hp[r * step]; q += quiet[r]; }
            if (q >= min_quiet) {
                /* np.sqrt(np.mean((quiet - quiet.mean()) ** 2)) */
                const double mean = pairwise_sum(vals, q) / (double)q;
                for (Py_ssize_t r = 0; r < q; r++) { const double d = vals[r] - mean; vals[r] = d * d; }
                const double rms = sqrt(pairwise_sum(vals, q) / (double)q);
                if (rms > sigma) sigma = rms;
            }
        }
        Py_END_ALLOW_THREADS
        ret = PyFloat_FromDouble(sigma);
    }
done:
    free(vals);
    free(work);
    free(quiet);
    PyBuffer_Release(&hb);
    PyBuffer_Release(&mb);
    return ret;
}

/* active_runs(env, level, starts, ends) -> count: impact_episodes.active_runs, the stretches where env >= level
 * (first and last samples, inclusive); level has one value or one per sample */
static PyObject *active_runs(PyObject *self, PyObject *args) {
    Py_buffer eb, lb, sb, fb;
    if (!PyArg_ParseTuple(args, "y*y*w*w*", &eb, &lb, &sb, &fb)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = eb.len / 8, nl = lb.len / 8;
    if (!need(&eb, 8, "env") || !need(&lb, 8, "level") || !(nl == 1 || nl == n) || sb.len / 8 < n / 2 + 1 ||
        fb.len / 8 < n / 2 + 1) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "active_runs: level of 1 or len(env) values, outputs len(env) // 2 + 1");
        goto done;
    }
    {
        const double *e = (const double *)eb.buf, *lv = (const double *)lb.buf;
        int64_t *st = (int64_t *)sb.buf, *en = (int64_t *)fb.buf;
        Py_ssize_t c = 0;
        Py_BEGIN_ALLOW_THREADS
        int on = 0;
        for (Py_ssize_t i = 0; i < n; i++) {
            const int now = e[i] >= lv[nl == 1 ? 0 : i];
            if (now && !on) st[c] = i;
            if (!now && on) en[c++] = i - 1;
            on = now;
        }
        if (on) en[c++] = n - 1;
        Py_END_ALLOW_THREADS
        ret = PyLong_FromSsize_t(c);
    }
done:
    PyBuffer_Release(&eb);
    PyBuffer_Release(&lb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&fb);
    return ret;
}

/* window_max(values, lo, hi, absolute, out): out[i] = max of values[lo[i] .. hi[i]] (inclusive; of |values| if
 * absolute): impact_episodes.window_peaks without the pass over the samples between the windows. NaN-propagating
 * like np.maximum. */
static PyObject *window_max(PyObject *self, PyObject *args) {
    Py_buffer vb, lb, hb, ob;
    int absolute;
    if (!PyArg_ParseTuple(args, "y*y*y*pw*", &vb, &lb, &hb, &absolute, &ob)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = vb.len / 8, w = lb.len / 8;
    if (!need(&vb, 8, "values") || !need(&lb, 8, "lo") || hb.len != lb.len || ob.len != lb.len) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "window_max: lo, hi and out of one length");
        goto done;
    }
    {
        const double *v = (const double *)vb.buf;
        const int64_t *lo = (const int64_t *)lb.buf, *hi = (const int64_t *)hb.buf;
        double *out = (double *)ob.buf;
        int bad = 0;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < w && !bad; i++) {
            if (lo[i] < 0 || hi[i] >= n || hi[i] < lo[i]) { bad = 1; break; }
            double m = absolute ? fabs(v[lo[i]]) : v[lo[i]];
            for (int64_t j = lo[i] + 1; j <= hi[i]; j++) {
                const double x = absolute ? fabs(v[j]) : v[j];
                if (!(m >= x) && m == m) m = x;  /* np.maximum: a NaN wins and stays */
            }
            out[i] = m;
        }
        Py_END_ALLOW_THREADS
        if (bad) { PyErr_SetString(PyExc_ValueError, "window_max: a window lies outside the values"); goto done; }
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&vb);
    PyBuffer_Release(&lb);
    PyBuffer_Release(&hb);
    PyBuffer_Release(&ob);
    return ret;
}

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

/* burst_peaks(mag, onset, env_peak, half, out): impact_episodes.burst_peaks, the sample of the largest |band| from
 * each burst's onset to its envelope peak + half (clipped to the samples) */
static PyObject *burst_peaks(PyObject *self, PyObject *args) {
    Py_buffer mb, ob, eb, rb;
    Py_ssize_t half;
    if (!PyArg_ParseTuple(args, "y*y*y*nw*", &mb, &ob, &eb, &half, &rb)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = mb.len / 8, w = ob.len / 8;
    if (!need(&mb, 8, "mag") || !need(&ob, 8, "onset") || eb.len != ob.len || rb.len != ob.len || n < 1) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "burst_peaks: onset, env_peak and out of one length");
        goto done;
    }
    {
        const double *mag = (const double *)mb.buf;
        const int64_t *on = (const int64_t *)ob.buf, *ep = (const int64_t *)eb.buf;
        int64_t *out = (int64_t *)rb.buf;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < w; i++) {
            Py_ssize_t lo = on[i], hi = ep[i] + half;
            if (hi < lo) hi = lo;
            if (lo < 0) lo = 0;  /* np.clip of the candidates */
            if (lo > n - 1) lo = n - 1;
            if (hi > n - 1) hi = n - 1;
            out[i] = first_argmax(mag, lo, hi);
        }
        Py_END_ALLOW_THREADS
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    PyBuffer_Release(&mb);
    PyBuffer_Release(&ob);
    PyBuffer_Release(&eb);
    PyBuffer_Release(&rb);
    return ret;
}

/* episode_onsets(env, mag, start, rep_peak, height, episode_level, onset_fraction, half, lower, out):
 * impact_episodes.episode_onsets, its candidate windows walked per episode instead of gathered as matrices
 * (the windows' lengths as numpy's: the third step's is one for all episodes) */
static PyObject *episode_onsets(PyObject *self, PyObject *args) {
    Py_buffer envb, magb, sb, rb, hb, lb, lob, ob;
    double frac;
    Py_ssize_t half;
    if (!PyArg_ParseTuple(args, "y*y*y*y*y*y*dny*w*", &envb, &magb, &sb, &rb, &hb, &lb, &frac, &half, &lob, &ob))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = envb.len / 8, w = sb.len / 8;
    int64_t *first = NULL, *back = NULL;
    double *level = NULL;
    if (!need(&envb, 8, "env") || magb.len != envb.len || !need(&sb, 8, "start") || rb.len != sb.len ||
        hb.len != sb.len || lb.len != sb.len || lob.len != sb.len || ob.len != sb.len) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "episode_onsets: per-episode arrays of one length");
        goto done;
    }
    first = (int64_t *)malloc((size_t)(w ? w : 1) * sizeof(int64_t));
    back = (int64_t *)malloc((size_t)(w ? w : 1) * sizeof(int64_t));
    level = (double *)malloc((size_t)(w ? w : 1) * sizeof(double));
    if (!first || !back || !level) { PyErr_NoMemory(); goto done; }
    {
        const double *env = (const double *)envb.buf, *mag = (const double *)magb.buf;
        const double *height = (const double *)hb.buf, *ep_level = (const double *)lb.buf;
        const int64_t *start = (const int64_t *)sb.buf, *rep = (const int64_t *)rb.buf, *lower = (const int64_t *)lob.buf;
        int64_t *out = (int64_t *)ob.buf;
        int bad = 0;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t e = 0; e < w && !bad; e++)
            if (start[e] < 0 || rep[e] < 0 || rep[e] >= n || start[e] >= n) bad = 1;
        int64_t reach = 0;  /* the third window's length beyond 2 half + 3: the largest first - back */
        int have_reach = 0;
        for (Py_ssize_t e = 0; e < w && !bad; e++) {
            /* 1. the first contact: the first sample from start on (to rep) at the episode level */
            int64_t f = rep[e];
            for (int64_t p = start[e]; p <= rep[e]; p++) if (env[p] >= ep_level[e]) { f = p; break; }
            first[e] = f;
            /* 2. its own peak within one envelope window after it (never past rep) */
            int64_t hi = f + 2 * half + 1;
            if (hi > rep[e]) hi = rep[e];
            double mx = env[f < rep[e] ? f : rep[e]];
            for (int64_t p = f + 1; p <= hi; p++) mx = nanmax2(mx, env[p]);
            const double fl = frac * mx;
            level[e] = nanmax2(height[e], fl);
            int64_t b = f - 2 * half - 2;
            back[e] = b > start[e] ? b : start[e];
            if (!have_reach || f - back[e] > reach) { reach = f - back[e]; have_reach = 1; }
        }
        for (Py_ssize_t e = 0; e < w && !bad; e++) {
            /* 3. the rise: the first sample from back on at the level (window of the common length) */
            const int64_t len = reach + 2 * half + 3;
            int64_t rise = first[e];
            for (int64_t k = 0; k < len; k++) {
                const int64_t p = back[e] + k < rep[e] ? back[e] + k : rep[e];
                if (env[p] >= level[e]) { rise = p; break; }
            }
            /* 4. from half a window before it (never before lower), the first sample whose |band| exceeds it */
            int64_t lo = rise - half - 1;
            if (lo < lower[e]) lo = lower[e];
            if (lo < 0) lo = 0;
            int64_t found = rise;
            for (int64_t k = 0; k < 2 * half + 3; k++) {
                const int64_t p = lo + k < rep[e] ? lo + k : rep[e];
                if (mag[p] > level[e]) { found = p; break; }
            }
            out[e] = found;
        }
        Py_END_ALLOW_THREADS
        if (bad) { PyErr_SetString(PyExc_ValueError, "episode_onsets: an episode lies outside the samples"); goto done; }
    }
    ret = Py_None;
    Py_INCREF(ret);
done:
    free(first);
    free(back);
    free(level);
    PyBuffer_Release(&envb);
    PyBuffer_Release(&magb);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&rb);
    PyBuffer_Release(&hb);
    PyBuffer_Release(&lb);
    PyBuffer_Release(&lob);
    PyBuffer_Release(&ob);
    return ret;
}

/* group_episodes(starts, ends, peaks, heights, quiet, max_span, rep, begin, first) -> (n_episodes, n_rep):
 * impact_episodes.group_episodes on the active stretches [starts, ends] (active_runs) and the burst peaks (in
 * order); the outputs hold len(peaks) values, the first n_episodes (n_rep for rep) of them are the answer */
static PyObject *group_episodes(PyObject *self, PyObject *args) {
    Py_buffer sb, eb, pb, hb, rb, bb, fb;
    Py_ssize_t quiet, max_span;
    if (!PyArg_ParseTuple(args, "y*y*y*y*nnw*w*w*", &sb, &eb, &pb, &hb, &quiet, &max_span, &rb, &bb, &fb)) return NULL;
    PyObject *ret = NULL;
    const Py_ssize_t m = sb.len / 8, n = pb.len / 8;
    int64_t *r = NULL, *chain_from = NULL, *begin_all = NULL;
    uint8_t *inside = NULL, *opens = NULL;
    if (!need(&sb, 8, "starts") || eb.len != sb.len || !need(&pb, 8, "peaks") || hb.len != pb.len ||
        rb.len != pb.len || bb.len != pb.len || fb.len != pb.len) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "group_episodes: mismatched buffers");
        goto done;
    }
    r = (int64_t *)malloc((size_t)(n + 1) * sizeof(int64_t));
    begin_all = (int64_t *)malloc((size_t)(n + 1) * sizeof(int64_t));
    chain_from = (int64_t *)malloc((size_t)(m + 1) * sizeof(int64_t));
    inside = (uint8_t *)malloc((size_t)(n + 1));
    opens = (uint8_t *)malloc((size_t)(n + 1));
    if (!r || !begin_all || !chain_from || !inside || !opens) { PyErr_NoMemory(); goto done; }
    {
        const int64_t *st = (const int64_t *)sb.buf, *en = (const int64_t *)eb.buf, *pk = (const int64_t *)pb.buf;
        const double *h = (const double *)hb.buf;
        int64_t *rep = (int64_t *)rb.buf, *begin = (int64_t *)bb.buf, *first = (int64_t *)fb.buf;
        Py_ssize_t n_ep = 0, n_rep = 0;
        Py_BEGIN_ALLOW_THREADS
        /* each peak's stretch (the last starting at or before it) and whether the peak lies inside it */
        Py_ssize_t k = 0;
        for (Py_ssize_t i = 0; i < n; i++) {
            while (k < m && st[k] <= pk[i]) k++;
            const int64_t run = (int64_t)k - 1;
            r[i] = run < 0 ? 0 : run;
            inside[i] = m > 0 && run >= 0 && en[r[i]] >= pk[i];
        }
        if (m > 0) {
            /* chain_from[k]: the latest stretch at or before k with a quiet of `quiet` samples or more before it */
            int64_t cf = 0;
            for (Py_ssize_t q = 0; q < m; q++) {
                const int sep = q == 0 || st[q] - en[q - 1] - 1 >= quiet;
                if (sep && q > cf) cf = q;
                chain_from[q] = cf;
            }
            Py_ssize_t lb = 0;  /* searchsorted(starts, peak - max_span, "left"), peaks in order */
            int prev_in = 0;
            int64_t prev_run = 0;
            for (Py_ssize_t i = 0; i < n; i++) {
                while (lb < m && st[lb] < pk[i] - max_span) lb++;
                const int64_t own = r[i];
                int64_t lower = chain_from[own];
                if (prev_in && prev_run > lower) lower = prev_run;
                if ((int64_t)lb > lower) lower = lb;
                int64_t ri = own;
                if (inside[i] && lower < ri) ri = lower;
                opens[i] = !(inside[i] && prev_in && ri == prev_run);  /* not chained: an episode opens */
                begin_all[i] = inside[i] ? st[ri] : pk[i];
                prev_in = inside[i];
                prev_run = own;
            }
        } else {
            for (Py_ssize_t i = 0; i < n; i++) { opens[i] = 1; begin_all[i] = pk[i]; }
        }
        /* the groups, cut where one spans more than max_span from its first rise */
        for (Py_ssize_t i = 0; i < n;) {
            Py_ssize_t e = i + 1;
            while (e < n && !opens[e]) e++;
            first[n_ep++] = i;
            if (pk[e - 1] - begin_all[i] > max_span) {
                int64_t span_start = begin_all[i];
                for (Py_ssize_t q = i + 1; q < e; q++)
                    if (pk[q] - span_start > max_span) { first[n_ep++] = q; span_start = begin_all[q]; }
            }
            i = e;
        }
        /* each episode's representative: its largest burst (the first of equal ones; none if its max is NaN) */
        for (Py_ssize_t g = 0; g < n_ep; g++) {
            const Py_ssize_t lo = first[g], hi = g + 1 < n_ep ? first[g + 1] : n;
            double best = h[lo];
            for (Py_ssize_t q = lo + 1; q < hi; q++) best = nanmax2(best, h[q]);
            for (Py_ssize_t q = lo; q < hi; q++) if (h[q] == best) { rep[n_rep++] = q; break; }
        }
        for (Py_ssize_t g = 0; g < n_ep; g++) begin[g] = begin_all[first[g]];
        Py_END_ALLOW_THREADS
        ret = Py_BuildValue("nn", n_ep, n_rep);
    }
done:
    free(r);
    free(begin_all);
    free(chain_from);
    free(inside);
    free(opens);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&eb);
    PyBuffer_Release(&pb);
    PyBuffer_Release(&hb);
    PyBuffer_Release(&rb);
    PyBuffer_Release(&bb);
    PyBuffer_Release(&fb);
    return ret;
}

/* quiet_reads(src, mag, level, half, step, out) -> q: out[:q] = the src[r * step] (r * step < len(mag)) that no
 * sample of mag above level lies within half of: impact_band._loud_near's complement, gathered */
static PyObject *quiet_reads(PyObject *self, PyObject *args) {
    Py_buffer sb, mb, ob;
    double level;
    Py_ssize_t half, step;
    if (!PyArg_ParseTuple(args, "y*y*dnnw*", &sb, &mb, &level, &half, &step, &ob)) return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = mb.len / 8;
    Py_ssize_t m = n ? (n - 1) / step + 1 : 0;
    uint8_t *quiet = NULL;
    if (!need(&mb, 8, "mag") || sb.len != mb.len || step < 1 || half < 0 || ob.len / 8 < m) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_ValueError, "quiet_reads: src must match mag, step >= 1, half >= 0, out >= n/step");
        goto done;
    }
    quiet = (uint8_t *)malloc((size_t)(m ? m : 1));
    if (!quiet) { PyErr_NoMemory(); goto done; }
    {
        const double *src = (const double *)sb.buf, *mag = (const double *)mb.buf;
        double *out = (double *)ob.buf;
        Py_ssize_t q = 0;
        Py_BEGIN_ALLOW_THREADS
        mark_quiet(mag, n, level, half, step, quiet, m);
        for (Py_ssize_t r = 0; r < m; r++) {
            out[q] = src[r * step];
            q += quiet[r];
        }
        Py_END_ALLOW_THREADS
        ret = PyLong_FromSsize_t(q);
    }
done:
    free(quiet);
    PyBuffer_Release(&sb);
    PyBuffer_Release(&mb);
    PyBuffer_Release(&ob);
    return ret;
}


/* floor of a double well inside the int64 range, without libm's call: truncate, then step down for negative
 * non-integers */
static inline double floor_fast(double t) {
    const double r = (double)(int64_t)t;
    return r > t ? r - 1.0 : r;
}

/* the revolution of crank angle a: floor((a - index_angle) / two_pi + 1e-9), clipped to [-1, rev_max] */
static inline int64_t revolution_of(double a, double index_angle, double two_pi, Py_ssize_t rev_max) {
    double t = a - index_angle;
    t /= two_pi;
    t += 1e-9;
    if (t < -1.0) return -1;
    if (t >= (double)rev_max) return (int64_t)rev_max;
    return (int64_t)floor_fast(t);
}

/* rev[lo..hi] = revolution_of(angle[...]) for one region of the angle (before the first pulse, one interval, or
 * from the last pulse on): one formula, whose every step rounds monotonically, so the angle and its revolution
 * never decrease there; where the ends agree, everything between does, and the region is filled without
 * computing it (else it is halved). */
static void fill_revolutions(const double *angle, int64_t *rev, Py_ssize_t lo, Py_ssize_t hi, double index_angle,
                             double two_pi, Py_ssize_t rev_max) {
    while (lo <= hi) {
        const int64_t r_lo = revolution_of(angle[lo], index_angle, two_pi, rev_max);
        const int64_t r_hi = revolution_of(angle[hi], index_angle, two_pi, rev_max);
        if (r_lo == r_hi || hi - lo < 8) {
            if (r_lo == r_hi) for (Py_ssize_t i = lo; i <= hi; i++) rev[i] = r_lo;
            else for (Py_ssize_t i = lo; i <= hi; i++) rev[i] = revolution_of(angle[i], index_angle, two_pi, rev_max);
            return;
        }
        const Py_ssize_t mid = lo + (hi - lo) / 2;
        fill_revolutions(angle, rev, lo, mid, index_angle, two_pi, rev_max);
        lo = mid + 1;
    }
}

/* speed_angle(speed, rad_per_rpm, fs, pulses_local, pulse_angle, index_angle, two_pi, rev_max, angle_out, rev_out)
 * -> status: cycles.crank_angle's speed-weighted angle, in two passes where numpy takes a dozen. phi = the
 * cumulative sum of speed * rad_per_rpm / fs (phi[0] = 0); the angle is np.interp(phi, phi at the pulses,
 * pulse_angle), extrapolated with slope 1 in phi before the first and after the last pulse; the revolution
 * floor((angle - index_angle) / two_pi + 1e-9), clipped to [-1, rev_max]. Returns 1; 2 (nothing written past
 * phi) when a speed is not positive; 0 when phi is not finite (the caller takes numpy's path, which handles
 * that case). */
static PyObject *speed_angle(PyObject *self, PyObject *args) {
    Py_buffer sb, pb, ab, ob, rb;
    double rad_per_rpm, fs, index_angle, two_pi;
    Py_ssize_t rev_max;
    if (!PyArg_ParseTuple(args, "y*ddy*y*ddnw*w*", &sb, &rad_per_rpm, &fs, &pb, &ab, &index_angle, &two_pi, &rev_max,
                          &ob, &rb))
        return NULL;
    PyObject *ret = NULL;
    Py_ssize_t n = sb.len / 8, np_ = pb.len / 8;
    if (!need(&sb, 8, "speed") || !need(&pb, 8, "pulses") || ab.len != pb.len || ob.len != sb.len ||
        rb.len != sb.len || np_ < 1 || n < 1) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "speed_angle: mismatched buffers or no pulse");
        goto done;
    }
    {
        const double *speed = (const double *)sb.buf, *ang_p = (const double *)ab.buf;
        const int64_t *pl = (const int64_t *)pb.buf;
        double *phi = (double *)ob.buf;  /* phi first, overwritten by the angle */
        int64_t *rev = (int64_t *)rb.buf;
        int finite = 1, bad_pulse = 0, positive = 1;
        Py_BEGIN_ALLOW_THREADS
        /* the steps first (independent divisions: the compiler pairs them), then their running sum in place */
        phi[0] = 0.0;
        for (Py_ssize_t i = 1; i < n; i++) {
            double r = speed[i - 1] * rad_per_rpm;
            r /= fs;
            phi[i] = r;
        }
        for (Py_ssize_t i = 0; i < n; i++) positive &= speed[i] > 0;
        double acc = 0.0;
        for (Py_ssize_t i = 1; i < n; i++) {
            acc += phi[i];
            phi[i] = acc;
        }
        if (!positive || !isfinite(phi[n - 1])) finite = 0;
        for (Py_ssize_t k = 0; k < np_ && finite; k++) if (pl[k] < 0 || pl[k] >= n) bad_pulse = 1;
        if (finite && !bad_pulse) {
            /* the pulses' phi, kept aside: phi is overwritten in place */
            double first_phi = phi[pl[0]], last_phi = phi[pl[np_ - 1]];
            double *xp = (double *)malloc((size_t)(2 * np_) * sizeof(double));
            if (!xp) bad_pulse = 2;
            else {
                double *slope = xp + np_;  /* per interval, as np.interp precomputes them (len(xp) <= len(x)) */
                for (Py_ssize_t k = 0; k < np_; k++) xp[k] = phi[pl[k]];
                for (Py_ssize_t k = 0; k + 1 < np_; k++) slope[k] = (ang_p[k + 1] - ang_p[k]) / (xp[k + 1] - xp[k]);
                Py_ssize_t j = 0;
                Py_ssize_t region_start = 0, region = -2;  /* -1: before the first pulse, j: interval j, np_: after */
                for (Py_ssize_t i = 0; i < n; i++) {
                    const double x = phi[i];
                    double a;
                    Py_ssize_t here;
                    if (x < first_phi) { a = ang_p[0] - (first_phi - x); here = -1; }
                    else if (x > last_phi) { a = ang_p[np_ - 1] + (x - last_phi); here = np_; }
                    else {
                        /* np.interp: dx[j] <= x < dx[j + 1] (x non-decreasing: j only moves forward) */
                        while (j + 1 < np_ && xp[j + 1] <= x) j++;
                        if (j == np_ - 1) { a = ang_p[j]; here = np_; }  /* the last pulse: with the tail */
                        else if (xp[j] == x) { a = ang_p[j]; here = j; }
                        else {
                            a = slope[j] * (x - xp[j]) + ang_p[j];
                            if (a != a) {
                                a = slope[j] * (x - xp[j + 1]) + ang_p[j + 1];
                                if (a != a && ang_p[j] == ang_p[j + 1]) a = ang_p[j];
                            }
                            here = j;
                        }
                    }
                    phi[i] = a;
                    if (here != region) {  /* a region ends: its revolutions */
                        if (region != -2) fill_revolutions(phi, rev, region_start, i - 1, index_angle, two_pi, rev_max);
                        region = here;
                        region_start = i;
                    }
                }
                fill_revolutions(phi, rev, region_start, n - 1, index_angle, two_pi, rev_max);
                free(xp);
            }
        }
        Py_END_ALLOW_THREADS
        if (bad_pulse == 2) { PyErr_NoMemory(); goto done; }
        if (bad_pulse) { PyErr_SetString(PyExc_ValueError, "speed_angle: a pulse lies outside the samples"); goto done; }
        ret = PyLong_FromLong(!positive ? 2 : finite);
    }
done:
    PyBuffer_Release(&sb);
    PyBuffer_Release(&pb);
    PyBuffer_Release(&ab);
    PyBuffer_Release(&ob);
    PyBuffer_Release(&rb);
    return ret;
}

static PyMethodDef methods[] = {
    {"filtfilt", filtfilt, METH_VARARGS, "filtfilt(x, sos, zi, pad, work, out): zero-phase sos filter"},
    {"envelope", envelope, METH_VARARGS, "envelope(hp, size, env_out, mag_out): RMS envelope and |hp|"},
    {"local_peaks", local_peaks, METH_VARARGS, "local_peaks(x, hmin, out) -> m: local maxima with x >= hmin"},
    {"select_distance", select_distance, METH_VARARGS, "select_distance(peaks, order, distance, keep)"},
    {"speed_angle", speed_angle, METH_VARARGS, "speed_angle(...) -> status: speed-weighted crank angle"},
    {"noise_floor", noise_floor, METH_VARARGS, "noise_floor(hp, mag, half, half_rms, subsample) -> sigma"},
    {"active_runs", active_runs, METH_VARARGS, "active_runs(env, level, starts, ends) -> count"},
    {"window_max", window_max, METH_VARARGS, "window_max(values, lo, hi, absolute, out)"},
    {"burst_peaks", burst_peaks, METH_VARARGS, "burst_peaks(mag, onset, env_peak, half, out)"},
    {"episode_onsets", episode_onsets, METH_VARARGS, "episode_onsets(env, mag, start, rep, height, level, frac, half, lower, out)"},
    {"group_episodes", group_episodes, METH_VARARGS, "group_episodes(starts, ends, peaks, heights, quiet, max_span, rep, begin, first)"},
    {"quiet_reads", quiet_reads, METH_VARARGS, "quiet_reads(src, mag, level, half, step, out) -> q"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "The analysis' per-sample loops (see kernel.py).", -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
