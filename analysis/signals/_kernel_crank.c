/* The speed-weighted crank angle (cycles.crank_angle). */
#include "_kernel.h"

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
PyObject *k_speed_angle(PyObject *self, PyObject *args) {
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
                /* a stretch of samples at a time: the head (before the first pulse), one interval between two
                 * pulses (np.interp: xp[j] <= x < xp[j + 1]; x never decreases, so j only moves forward), the last
                 * pulse and the tail after it; each stretch one region of the revolution fill */
                const double ang_last = ang_p[np_ - 1];
                Py_ssize_t i = 0, j = 0, region_start = 0, region = -2;
                while (i < n) {
                    const double x = phi[i];
                    Py_ssize_t k = i + 1, here;
                    if (x < first_phi) {
                        const double a0 = ang_p[0];
                        phi[i] = a0 - (first_phi - x);
                        for (; k < n && phi[k] < first_phi; k++) phi[k] = a0 - (first_phi - phi[k]);
                        here = -1;
                    } else if (x > last_phi) {
                        phi[i] = ang_last + (x - last_phi);
                        for (; k < n && phi[k] > last_phi; k++) phi[k] = ang_last + (phi[k] - last_phi);
                        here = np_;
                    } else {
                        while (j + 1 < np_ && xp[j + 1] <= x) j++;
                        if (j == np_ - 1) {  /* the last pulse: with the tail */
                            phi[i] = ang_p[j];
                            here = np_;
                        } else {
                            const double xj = xp[j], xn = xp[j + 1], sj = slope[j], aj = ang_p[j], an = ang_p[j + 1];
                            k = i;
                            for (; k < n && phi[k] < xn; k++) {
                                const double v = phi[k];
                                double a;
                                if (xj == v) a = aj;
                                else {
                                    a = sj * (v - xj) + aj;
                                    if (a != a) {
                                        a = sj * (v - xn) + an;
                                        if (a != a && aj == an) a = aj;
                                    }
                                }
                                phi[k] = a;
                            }
                            here = j;
                        }
                    }
                    if (here != region) {  /* a region ends: its revolutions */
                        if (region != -2) fill_revolutions(phi, rev, region_start, i - 1, index_angle, two_pi, rev_max);
                        region = here;
                        region_start = i;
                    }
                    i = k;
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

#define INTERP_MAX_SIGNALS 8

/* interp_many(x, xp, (fp, ...), (out, ...)) -> done: out[k] = np.interp(x, xp, fp[k]) for up to 8 signals on one
 * grid (numpy's arr_interp, the same operations: fp[0] below xp[0], fp[-1] above xp[-1] and at it, fp[j] at
 * xp[j] exactly, else slope * (x - xp[j]) + fp[j] with the slope (fp[j+1] - fp[j]) / (xp[j+1] - xp[j]) and
 * numpy's retry from the right on NaN); the interval of each x is found once for all the signals. Returns 0
 * (nothing written) unless xp has 2 or more finite, strictly increasing values: then every search finds the
 * interval numpy's does, and the caller takes np.interp otherwise. */
PyObject *k_interp_many(PyObject *self, PyObject *args) {
    Py_buffer xb = {0}, pb = {0}, fb[INTERP_MAX_SIGNALS], ob[INTERP_MAX_SIGNALS];
    PyObject *fps, *outs, *ret = NULL;
    Py_ssize_t nf = 0, no = 0;
    if (!PyArg_ParseTuple(args, "y*y*O!O!", &xb, &pb, &PyTuple_Type, &fps, &PyTuple_Type, &outs)) return NULL;
    const Py_ssize_t m = PyTuple_GET_SIZE(fps), n = pb.len / 8, nx = xb.len / 8;
    if (m < 1 || m > INTERP_MAX_SIGNALS || PyTuple_GET_SIZE(outs) != m || !need(&xb, 8, "x") || !need(&pb, 8, "xp")) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_ValueError, "interp_many: 1 to 8 signals, one out each");
        goto done;
    }
    for (; nf < m; nf++) {
        if (PyObject_GetBuffer(PyTuple_GET_ITEM(fps, nf), &fb[nf], PyBUF_SIMPLE) < 0) goto done;
        if (fb[nf].len != pb.len) { nf++; PyErr_SetString(PyExc_ValueError, "interp_many: each fp as long as xp"); goto done; }
    }
    for (; no < m; no++) {
        if (PyObject_GetBuffer(PyTuple_GET_ITEM(outs, no), &ob[no], PyBUF_WRITABLE) < 0) goto done;
        if (ob[no].len != xb.len) { no++; PyErr_SetString(PyExc_ValueError, "interp_many: each out as long as x"); goto done; }
    }
    {
        const double *x = (const double *)xb.buf, *xp = (const double *)pb.buf;
        const double *fp[INTERP_MAX_SIGNALS];
        double *out[INTERP_MAX_SIGNALS];
        for (Py_ssize_t k = 0; k < m; k++) { fp[k] = (const double *)fb[k].buf; out[k] = (double *)ob[k].buf; }
        int ok = n >= 2;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t i = 0; i < n && ok; i++) ok = isfinite(xp[i]) && (i == 0 || xp[i] > xp[i - 1]);
        if (ok) {
            Py_ssize_t j = 0;
            for (Py_ssize_t i = 0; i < nx; i++) {
                const double v = x[i];
                if (v != v) { for (Py_ssize_t k = 0; k < m; k++) out[k][i] = v; continue; }
                if (v < xp[0]) { for (Py_ssize_t k = 0; k < m; k++) out[k][i] = fp[k][0]; j = 0; continue; }
                if (v >= xp[n - 1]) { for (Py_ssize_t k = 0; k < m; k++) out[k][i] = fp[k][n - 1]; continue; }
                /* the j with xp[j] <= v < xp[j + 1]: a few steps from the last one (x mostly increasing), else a
                 * binary search */
                if (v < xp[j]) j = 0;
                Py_ssize_t steps = 0;
                while (xp[j + 1] <= v && steps < 8) { j++; steps++; }
                if (xp[j + 1] <= v) {
                    Py_ssize_t lo = j, hi = n - 1;  /* xp[lo] <= v < xp[hi] */
                    while (hi - lo > 1) {
                        const Py_ssize_t mid = lo + (hi - lo) / 2;
                        if (xp[mid] <= v) lo = mid; else hi = mid;
                    }
                    j = lo;
                }
                if (xp[j] == v) { for (Py_ssize_t k = 0; k < m; k++) out[k][i] = fp[k][j]; continue; }
                const double dxj = v - xp[j], dxn = v - xp[j + 1], h = xp[j + 1] - xp[j];
                for (Py_ssize_t k = 0; k < m; k++) {
                    const double slope = (fp[k][j + 1] - fp[k][j]) / h;
                    double r = slope * dxj + fp[k][j];
                    if (r != r) {
                        r = slope * dxn + fp[k][j + 1];
                        if (r != r && fp[k][j] == fp[k][j + 1]) r = fp[k][j];
                    }
                    out[k][i] = r;
                }
            }
        }
        Py_END_ALLOW_THREADS
        ret = PyLong_FromLong(ok);
    }
done:
    for (Py_ssize_t k = 0; k < nf; k++) PyBuffer_Release(&fb[k]);
    for (Py_ssize_t k = 0; k < no; k++) PyBuffer_Release(&ob[k]);
    PyBuffer_Release(&xb);
    PyBuffer_Release(&pb);
    return ret;
}
