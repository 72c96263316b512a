/* Peaks and episodes: find_peaks' local maxima and distance rule, the episodes of impact_episodes.py. */
#include "_kernel.h"

/* local_peaks(x, hmin, h_low, out) -> m: scipy's _local_maxima_1d (a sample, or the midpoint of a plateau, with a
 * smaller neighbour on each side), kept where hmin <= x[peak]; hmin has one value or one per sample, h_low is
 * min(hmin) (or lower). */
PyObject *k_local_peaks(PyObject *self, PyObject *args) {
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
PyObject *k_select_distance(PyObject *self, PyObject *args) {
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

/* window_max(values, lo, hi, absolute, out): out[i] = max of values[lo[i] .. hi[i]] (inclusive; of |values| if
 * absolute): impact_episodes.window_peaks without the pass over the samples between the windows. NaN-propagating
 * like np.maximum. */
PyObject *k_window_max(PyObject *self, PyObject *args) {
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

/* burst_peaks(mag, onset, env_peak, half, out): impact_episodes.burst_peaks, the sample of the largest |band| from
 * each burst's onset to its envelope peak + half (clipped to the samples) */
PyObject *k_burst_peaks(PyObject *self, PyObject *args) {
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
PyObject *k_episode_onsets(PyObject *self, PyObject *args) {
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
PyObject *k_group_episodes(PyObject *self, PyObject *args) {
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
