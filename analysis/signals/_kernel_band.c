/* The impact band: zero-phase high-pass, envelope, noise floor (impact_band.py, kernel.py). */
#include "_kernel.h"

#define MAX_FIXED_SECTIONS 4

/* run the second-order sections over x[0:n] in place, from zi (n_sections x 2, updated), as scipy's sosfilt
 * (_sosfilt.pyx: direct form II transposed, the same operations in the same order); any number of sections */
static void sos_any(const double *sos, Py_ssize_t nsec, double *zi, double *x, Py_ssize_t n, Py_ssize_t stride) {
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

/* sos_any for nsec known at compile time: the states in locals (registers). Through the zi pointers they are
 * reloaded after every store of an output (which might alias them), and the reload sits on the recursion's
 * critical path: this is ~2x faster. */
static inline __attribute__((always_inline)) void sos_fixed(const double *sos, const int nsec, double *zi, double *x,
                                                            Py_ssize_t n, Py_ssize_t stride) {
    double u[2 * MAX_FIXED_SECTIONS];
    for (int k = 0; k < 2 * nsec; k++) u[k] = zi[k];
    for (Py_ssize_t i = 0; i < n; i++) {
        double cur = x[i * stride];
        for (int s = 0; s < nsec; s++) {
            const double *c = sos + 6 * s;
            const double nw = c[0] * cur + u[2 * s];
            u[2 * s] = c[1] * cur - c[4] * nw + u[2 * s + 1];
            u[2 * s + 1] = c[2] * cur - c[5] * nw;
            cur = nw;
        }
        x[i * stride] = cur;
    }
    for (int k = 0; k < 2 * nsec; k++) zi[k] = u[k];
}

static void sos_run(const double *sos, Py_ssize_t nsec, double *zi, double *x, Py_ssize_t n, Py_ssize_t stride) {
    switch (nsec) {  /* Butterworth orders 1-8 (the detector's default: 4, two sections) */
    case 1: sos_fixed(sos, 1, zi, x, n, stride); break;
    case 2: sos_fixed(sos, 2, zi, x, n, stride); break;
    case 3: sos_fixed(sos, 3, zi, x, n, stride); break;
    case 4: sos_fixed(sos, 4, zi, x, n, stride); break;
    default: sos_any(sos, nsec, zi, x, n, stride);
    }
}

/* sos_run on two signals at once, step by step (two independent recursions: the core overlaps their latency);
 * each signal's operations are sos_run's, in its order; the states in locals as in sos_fixed. */
static inline __attribute__((always_inline)) void sos_pair(const double *sos, const int nsec, double *za, double *xa,
                                                           double *zb, double *xb, Py_ssize_t n, Py_ssize_t stride) {
    double u[2 * MAX_FIXED_SECTIONS], v[2 * MAX_FIXED_SECTIONS];
    for (int k = 0; k < 2 * nsec; k++) { u[k] = za[k]; v[k] = zb[k]; }
    for (Py_ssize_t i = 0; i < n; i++) {
        double ca = xa[i * stride], cb = xb[i * stride];
        for (int s = 0; s < nsec; s++) {
            const double *c = sos + 6 * s;
            const double wa = c[0] * ca + u[2 * s], wb = c[0] * cb + v[2 * s];
            u[2 * s] = c[1] * ca - c[4] * wa + u[2 * s + 1];
            v[2 * s] = c[1] * cb - c[4] * wb + v[2 * s + 1];
            u[2 * s + 1] = c[2] * ca - c[5] * wa;
            v[2 * s + 1] = c[2] * cb - c[5] * wb;
            ca = wa;
            cb = wb;
        }
        xa[i * stride] = ca;
        xb[i * stride] = cb;
    }
    for (int k = 0; k < 2 * nsec; k++) { za[k] = u[k]; zb[k] = v[k]; }
}

static void sos_run2(const double *sos, Py_ssize_t nsec, double *za, double *xa, Py_ssize_t na,
                     double *zb, double *xb, Py_ssize_t nb, Py_ssize_t stride) {
    const Py_ssize_t both = na < nb ? na : nb;
    switch (nsec) {  /* Butterworth orders 1-8 (the detector's default: 4, two sections) */
    case 1: sos_pair(sos, 1, za, xa, zb, xb, both, stride); break;
    case 2: sos_pair(sos, 2, za, xa, zb, xb, both, stride); break;
    case 3: sos_pair(sos, 3, za, xa, zb, xb, both, stride); break;
    case 4: sos_pair(sos, 4, za, xa, zb, xb, both, stride); break;
    default:
        sos_run(sos, nsec, za, xa, both, stride);
        sos_run(sos, nsec, zb, xb, both, stride);
    }
    if (na > both) sos_run(sos, nsec, za, xa + both * stride, na - both, stride);
    if (nb > both) sos_run(sos, nsec, zb, xb + both * stride, nb - both, stride);
}

/* the odd extension of x (n samples) by pad on each side into y (n + 2 pad) */
static void odd_extend(const double *x, Py_ssize_t n, Py_ssize_t pad, double *y) {
    const double head = 2 * x[0], tail = 2 * x[n - 1];
    for (Py_ssize_t k = 0; k < pad; k++) y[k] = head - x[pad - k];
    memcpy(y + pad, x, (size_t)n * sizeof(double));
    for (Py_ssize_t k = 0; k < pad; k++) y[pad + n + k] = tail - x[n - 2 - k];
}

/* filtfilt(sos, zi, (x, pad, work, out), ...): impact_band.highpass (scipy's sosfiltfilt: odd extension by pad
 * samples, forward from zi * first, backward from zi * last) of one or two signals, each into its out; work
 * holds len(x) + 2 pad samples. Two signals run step by step together: the same values, in less time. */
PyObject *k_filtfilt(PyObject *self, PyObject *args) {
    Py_buffer sb = {0}, zb = {0}, xb[2] = {{0}}, wb[2] = {{0}}, ob[2] = {{0}};
    Py_ssize_t pad[2] = {0, 0}, n[2] = {0, 0}, len[2] = {0, 0};
    PyObject *sig[2] = {NULL, NULL}, *ret = NULL;
    int got = 0;
    double *zi = NULL;
    if (!PyArg_ParseTuple(args, "y*y*O|O", &sb, &zb, &sig[0], &sig[1])) return NULL;
    const Py_ssize_t nsec = sb.len / 48, m = sig[1] ? 2 : 1;
    for (; got < m; got++) {
        if (!PyTuple_Check(sig[got])) {
            PyErr_SetString(PyExc_TypeError, "filtfilt: each signal is a tuple (x, pad, work, out)");
            goto done;
        }
        if (!PyArg_ParseTuple(sig[got], "y*nw*w*", &xb[got], &pad[got], &wb[got], &ob[got])) goto done;
        n[got] = xb[got].len / 8;
        len[got] = n[got] + 2 * pad[got];
        if (!need(&xb[got], 8, "x") || pad[got] < 1 || pad[got] >= n[got] || wb[got].len / 8 < len[got] ||
            ob[got].len != xb[got].len) {
            got++;
            goto bad;
        }
    }
    if (sb.len != 48 * nsec || zb.len != 16 * nsec || nsec < 1) goto bad;
    zi = (double *)malloc((size_t)(4 * nsec) * sizeof(double));
    if (!zi) { PyErr_NoMemory(); goto done; }
    {
        const double *sos = (const double *)sb.buf, *zi0 = (const double *)zb.buf;
        double *y0 = (double *)wb[0].buf, *y1 = m > 1 ? (double *)wb[1].buf : NULL, *z1 = zi + 2 * nsec;
        Py_BEGIN_ALLOW_THREADS
        for (Py_ssize_t j = 0; j < m; j++) {
            double *y = (double *)wb[j].buf;
            odd_extend((const double *)xb[j].buf, n[j], pad[j], y);
            for (Py_ssize_t k = 0; k < 2 * nsec; k++) zi[2 * nsec * j + k] = zi0[k] * y[0];
        }
        if (m > 1) sos_run2(sos, nsec, zi, y0, len[0], z1, y1, len[1], 1);
        else sos_run(sos, nsec, zi, y0, len[0], 1);
        for (Py_ssize_t j = 0; j < m; j++) {
            const double *y = (const double *)wb[j].buf;
            for (Py_ssize_t k = 0; k < 2 * nsec; k++) zi[2 * nsec * j + k] = zi0[k] * y[len[j] - 1];
        }
        /* backwards, in place */
        if (m > 1) sos_run2(sos, nsec, zi, y0 + len[0] - 1, len[0], z1, y1 + len[1] - 1, len[1], -1);
        else sos_run(sos, nsec, zi, y0 + len[0] - 1, len[0], -1);
        for (Py_ssize_t j = 0; j < m; j++)
            memcpy(ob[j].buf, (const double *)wb[j].buf + pad[j], (size_t)n[j] * sizeof(double));
        Py_END_ALLOW_THREADS
    }
    ret = Py_None;
    Py_INCREF(ret);
    goto done;
bad:
    if (!PyErr_Occurred())
        PyErr_SetString(PyExc_ValueError, "filtfilt: bad buffers (sos n x 6, zi n x 2; each signal (x, pad, work, "
                        "out) with 1 <= pad < len(x), len(work) >= len(x) + 2 pad, len(out) = len(x))");
done:
    free(zi);
    for (int j = 0; j < got; j++) {
        PyBuffer_Release(&xb[j]);
        PyBuffer_Release(&wb[j]);
        PyBuffer_Release(&ob[j]);
    }
    PyBuffer_Release(&sb);
    PyBuffer_Release(&zb);
    return ret;
}

/* envelope(hp, size, env_out, mag_out): the RMS envelope and |hp|. The running mean is ndimage's (scipy 1.17):
 * the line extended by its edge values (size / 2 before, the rest after), a running sum of the window (the
 * first one summed, then each step adding entering - leaving), divided by size at each output. */
PyObject *k_envelope(PyObject *self, PyObject *args) {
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
PyObject *k_noise_floor(PyObject *self, PyObject *args) {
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
