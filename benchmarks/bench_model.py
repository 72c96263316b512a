"""Timing of the rigid four-bar model (no assertions; targets in docs/model.md).

    .venv/bin/python benchmarks/bench_model.py [--repeats 21]

1. Kinetostatics over one revolution at 0.4 deg (900 angles, 277 rpm, spring + gravity), target <= 5 ms:
   closed form (default) and batched 9x9 ``np.linalg.solve``, against a naive baseline that solves the 9x9 system
   angle by angle in a Python loop (same run, same kinematics).
2. Spring optimisation (differential evolution, 360 angles), target <= 10 s: the vectorised superposition model
   (``optimise_spring``) against a baseline that calls the full ``kinetostatics`` for every candidate.
Figures are medians of repeats.
"""
from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.optimize import differential_evolution

from labrig.analysis.model.kinematics import crank_grid, kinematics, rpm_to_rad_s
from labrig.analysis.model.kinetostatics import assemble_matrix, forces_from_kinematics, kinetostatics
from labrig.analysis.model.mechanism import Spring, default_mechanism
from labrig.analysis.model.spring import optimise_spring
from _timing import median_time  # noqa: E402  (benchmarks/ is on sys.path when run as a script)




def naive_loop(mech, th, w):
    kin = kinematics(mech, th, w)
    M, rhs = assemble_matrix(mech, kin)
    out = np.empty((th.size, 9))
    for i in range(th.size):
        out[i] = np.linalg.solve(M[i], rhs[i])
    return out


def naive_spring_optimisation(mech, speed_rpm, n_angles, seed):
    th = np.arange(n_angles) * (2 * np.pi / n_angles)
    w = rpm_to_rad_s(speed_rpm)

    def objective(x):
        f = kinetostatics(mech.with_params(spring=Spring(x[0], x[1])), th, w)
        ma = f.moment_A
        val = max(-ma.max(), ma.min())
        s = f.spring_length.min()
        return np.abs(f.T2).max() + 100 * max(0.0, 0.1 - val) + 100 * max(0.0, 0.11 - s) / 0.11

    eps = 1e-4
    return differential_evolution(objective, [(eps * mech.L3, (1 - eps) * mech.L3), (eps * mech.L4, (1 - eps) * mech.L4)],
                                  seed=seed, maxiter=300, popsize=20, tol=1e-8, polish=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=21)
    ap.add_argument("--opt-repeats", type=int, default=5)
    args = ap.parse_args()

    mech = default_mechanism(g=9.81, b3=0.362, b4=0.031)
    th = crank_grid(0.4)
    w = rpm_to_rad_s(277)
    kinetostatics(mech, th, w)  # warm-up

    t_closed = median_time(lambda: kinetostatics(mech, th, w), args.repeats)
    t_matrix = median_time(lambda: kinetostatics(mech, th, w, method="matrix"), args.repeats)
    t_naive = median_time(lambda: naive_loop(mech, th, w), max(3, args.repeats // 4))
    kin = kinematics(mech, th, w)
    t_kin = median_time(lambda: kinematics(mech, th, w), args.repeats)
    t_forces_only = median_time(lambda: forces_from_kinematics(mech, kin), args.repeats)
    # same answers
    ref = naive_loop(mech, th, w)
    dev = np.abs(kinetostatics(mech, th, w).T2 - ref[:, 8]).max()

    print(f"kinetostatics, one revolution at 0.4 deg ({th.size} angles), spring + gravity; median of repeats")
    print(f"  closed form (default)         {t_closed * 1e3:8.3f} ms   target <= 5 ms")
    print(f"    of which kinematics         {t_kin * 1e3:8.3f} ms, forces {t_forces_only * 1e3:.3f} ms")
    print(f"  batched 9x9 np.linalg.solve   {t_matrix * 1e3:8.3f} ms")
    print(f"  naive per-angle solve loop    {t_naive * 1e3:8.3f} ms   (baseline)")
    print(f"  speed-up closed/naive {t_naive / t_closed:6.1f}x, batched/naive {t_naive / t_matrix:6.1f}x; "
          f"max |T2 closed - T2 naive| = {dev:.2e} N·m")

    m0 = default_mechanism()
    optimise_spring(m0, 277, seed=0)  # warm-up
    t_opt = median_time(lambda: optimise_spring(m0, 277, seed=0), args.opt_repeats)
    t_opt_free = median_time(lambda: optimise_spring(m0, 277, seed=0, optimise_k_s0=True), args.opt_repeats)
    t0 = time.perf_counter()
    res = naive_spring_optimisation(m0, 277, 360, 0)
    t_opt_naive = time.perf_counter() - t0
    opt = optimise_spring(m0, 277, seed=0)
    print("spring optimisation at 277 rpm, 360 angles, differential evolution; median of repeats")
    print(f"  vectorised superposition (b3,b4)      {t_opt:8.3f} s   target <= 10 s  "
          f"(peak |T2| {opt.max_abs_T2_Nm:.4f} N·m, {opt.nfev} evaluations)")
    print(f"  vectorised superposition (b3,b4,k,s0) {t_opt_free:8.3f} s")
    print(f"  naive full kinetostatics per candidate {t_opt_naive:7.3f} s   (baseline, 1 run, "
          f"peak |T2| {res.fun:.4f} N·m, {res.nfev} evaluations)")
    print(f"  speed-up {t_opt_naive / t_opt:6.1f}x")


if __name__ == "__main__":
    main()
