/* The analysis' per-sample loops, compiled (labrig.analysis.signals._kernel): this file is the module and its
 * method table; the loops are in _kernel_band.c, _kernel_peaks.c and _kernel_crank.c (shared: _kernel.h).
 *
 * Optional: when this extension is not built (no C compiler at install time), kernel.py runs the same
 * steps with numpy and scipy. Every function here gives bit for bit what its numpy/scipy counterpart gives
 * (tests/test_kernel.py compares them on random, quantised and real signals):
 *
 *   filtfilt         impact_band.highpass: scipy.signal.sosfiltfilt's odd extension and two sosfilt passes,
 *                    of two signals at once (step by step) when given two
 *   envelope         sqrt(scipy.ndimage.uniform_filter1d(hp * hp, size, mode="nearest")), and |hp|
 *   local_peaks      scipy.signal.find_peaks' local maxima (plateau midpoints) with its height test
 *   select_distance  scipy.signal.find_peaks' distance rule, given the same np.argsort of the heights
 *   noise_floor      impact_band._noise_from_hp of one block: the masked medians (radix select) and the RMS
 *                    (numpy's pairwise sums)
 *   window_max       impact_episodes.window_peaks: the largest (|value|) in each window, only there
 *   group_episodes   impact_episodes.group_episodes: bursts into episodes (bounce trains), their representatives
 *   burst_peaks,     impact_episodes' burst peaks and episode onsets, each window walked per burst instead of
 *   episode_onsets   gathered into a bursts x longest-window matrix
 *   speed_angle      cycles.crank_angle's speed-weighted crank angle and revolution of every sample
 *   interp_many      np.interp of several signals at the same points (the cycle profiles' crank-angle grid)
 *
 * Arrays come in as buffers (numpy arrays, C-contiguous; float64 / intp / uint8 as named), outputs are
 * buffers the caller allocates. No numpy headers: the module builds with the Python headers alone. The loops
 * run without the GIL.
 */
#include "_kernel.h"

static PyMethodDef methods[] = {
    {"filtfilt", k_filtfilt, METH_VARARGS, "filtfilt(sos, zi, (x, pad, work, out)[, (x, pad, work, out)]): zero-phase sos filter of one or two signals"},
    {"envelope", k_envelope, METH_VARARGS, "envelope(hp, size, env_out, mag_out): RMS envelope and |hp|"},
    {"local_peaks", k_local_peaks, METH_VARARGS, "local_peaks(x, hmin, h_low, out) -> m: local maxima with x >= hmin"},
    {"select_distance", k_select_distance, METH_VARARGS, "select_distance(peaks, order, distance, keep)"},
    {"speed_angle", k_speed_angle, METH_VARARGS, "speed_angle(...) -> status: speed-weighted crank angle"},
    {"interp_many", k_interp_many, METH_VARARGS, "interp_many(x, xp, fps, outs) -> done: np.interp of several fp on one grid"},
    {"noise_floor", k_noise_floor, METH_VARARGS, "noise_floor(hp, mag, half, half_rms, subsample) -> sigma"},
    {"window_max", k_window_max, METH_VARARGS, "window_max(values, lo, hi, absolute, out)"},
    {"burst_peaks", k_burst_peaks, METH_VARARGS, "burst_peaks(mag, onset, env_peak, half, out)"},
    {"episode_onsets", k_episode_onsets, METH_VARARGS, "episode_onsets(env, mag, start, rep, height, level, frac, half, lower, out)"},
    {"group_episodes", k_group_episodes, METH_VARARGS, "group_episodes(starts, ends, peaks, heights, quiet, max_span, rep, begin, first)"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_kernel",
                                    "The analysis' per-sample loops (see kernel.py).", -1, methods};

PyMODINIT_FUNC PyInit__kernel(void) { return PyModule_Create(&module); }
