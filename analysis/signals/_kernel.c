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

/* quiet[r] = 1 for the read samples r * step of mag (r < m) that no sample above level lies within half of
 * (impact_band._loud_near, negated: a window clipped to the array) */
static void mark_quiet(const double *mag, Py_ssize_t n, double level, Py_ssize_t half, Py_ssize_t step,
                       uint8_t *quiet, Py_ssize_t m) {
    Py_ssize_t done_to = -1;  /* read samples up to here are cleared already (windows overlap) */
    memset(quiet, 1, (size_t)m);
    for (Py_ssize_t i = 0; i < n; i++) {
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


/* speed_angle(speed, rad_per_rpm, fs, pulses_local, pulse_angle, index_angle, two_pi, rev_max, angle_out, rev_out)
 * -> finite: cycles.crank_angle's speed-weighted angle, in two passes where numpy takes a dozen. phi = the
 * cumulative sum of speed * rad_per_rpm / fs (phi[0] = 0); the angle is np.interp(phi, phi at the pulses,
 * pulse_angle), extrapolated with slope 1 in phi before the first and after the last pulse; the revolution
 * floor((angle - index_angle) / two_pi + 1e-9), clipped to [-1, rev_max]. Returns False (nothing written past
 * phi) when phi is not finite: the caller takes numpy's path, which handles that case. */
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
        int finite = 1, bad_pulse = 0;
        Py_BEGIN_ALLOW_THREADS
        double acc = 0.0;
        phi[0] = 0.0;
        for (Py_ssize_t i = 1; i < n; i++) {
            double r = speed[i - 1] * rad_per_rpm;
            r /= fs;
            acc += r;
            phi[i] = acc;
        }
        if (!isfinite(phi[n - 1])) finite = 0;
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
                for (Py_ssize_t i = 0; i < n; i++) {
                    const double x = phi[i];
                    double a;
                    if (x < first_phi) a = ang_p[0] - (first_phi - x);
                    else if (x > last_phi) a = ang_p[np_ - 1] + (x - last_phi);
                    else {
                        /* np.interp: dx[j] <= x < dx[j + 1] (x non-decreasing: j only moves forward) */
                        while (j + 1 < np_ && xp[j + 1] <= x) j++;
                        if (j == np_ - 1 || xp[j] == x) a = ang_p[j];
                        else {
                            a = slope[j] * (x - xp[j]) + ang_p[j];
                            if (a != a) {
                                a = slope[j] * (x - xp[j + 1]) + ang_p[j + 1];
                                if (a != a && ang_p[j] == ang_p[j + 1]) a = ang_p[j];
                            }
                        }
                    }
                    phi[i] = a;
                    double t = a - index_angle;
                    t /= two_pi;
                    t += 1e-9;
                    /* floor without libm's call: truncate, then step down for negative non-integers */
                    int64_t r;
                    if (t < -1.0) r = -1;
                    else if (t >= (double)rev_max) r = (int64_t)rev_max;
                    else { r = (int64_t)t; if ((double)r > t) r -= 1; }
                    rev[i] = r;
                }
                free(xp);
            }
        }
        Py_END_ALLOW_THREADS
        if (bad_pulse == 2) { PyErr_NoMemory(); goto done; }
        if (bad_pulse) { PyErr_SetString(PyExc_ValueError, "speed_angle: a pulse lies outside the samples"); goto done; }
        ret = PyBool_FromLong(finite);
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
    {"speed_angle", speed_angle, METH_VARARGS, "speed_angle(...) -> finite: speed-weighted crank angle"},
    {"quiet_reads", quiet_reads, METH_VARARGS, "quiet_reads(src, mag, level, half, step, out) -> q"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "The analysis' per-sample loops (see kernel.py).", -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
