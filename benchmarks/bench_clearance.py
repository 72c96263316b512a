"""Benchmark: clearance-joint simulation of 1 s at 554 rpm (rigid coupler, 1 mm clearance, default contact).

Reports the numba compile/first-call time separately, the median wall time per simulated second of the compiled
DOPRI5 path, and the straightforward ``scipy.integrate.solve_ivp`` run of the same model (same compiled
right-hand side, contact onsets as events) measured in the same run, with the ratio. No assertions.

    .venv/bin/python benchmarks/bench_clearance.py [--repeats 5] [--ivp-method RK45]
"""
from __future__ import annotations

import argparse
import statistics
import time

from labrig.analysis.model.clearance import ClearanceJoint, simulate
from labrig.analysis.model.contact import ContactLaw
from labrig.analysis.model.mechanism import default_mechanism


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--ivp-repeats", type=int, default=3)
    ap.add_argument("--ivp-method", default="RK45")
    ap.add_argument("--speed-rpm", type=float, default=554.0)
    ap.add_argument("--duration-s", type=float, default=1.0)
    ap.add_argument("--modes", type=int, default=0, help="coupler bending modes (0 = rigid coupler)")
    ap.add_argument("--coupler", default="steel-5mm")
    ap.add_argument("--friction", type=float, default=0.0,
                    help="Coulomb mu (0 = bare law, as in docs §3; the rig law of steady_state_cycle uses 0.33)")
    a = ap.parse_args()
    mech = default_mechanism(a.coupler)
    joint = ClearanceJoint(0.5e-3, law=ContactLaw(friction=a.friction))

    t0 = time.perf_counter()
    simulate(mech, joint, a.speed_rpm, 1e-3, n_modes=a.modes)
    first = time.perf_counter() - t0

    walls, steps = [], 0
    for _ in range(a.repeats):
        t0 = time.perf_counter()
        r = simulate(mech, joint, a.speed_rpm, a.duration_s, n_modes=a.modes)
        walls.append(time.perf_counter() - t0)
        steps = r.stats["n_steps"]
    ivp = []
    for _ in range(a.ivp_repeats):
        t0 = time.perf_counter()
        rr = simulate(mech, joint, a.speed_rpm, a.duration_s, method=a.ivp_method, n_modes=a.modes)
        ivp.append(time.perf_counter() - t0)
    med = statistics.median(walls) / a.duration_s
    med_ivp = statistics.median(ivp) / a.duration_s
    print(f"clearance joint, {a.coupler} (modes={a.modes}), c=0.5 mm radial, mu={a.friction:g}, "
          f"{a.speed_rpm:g} rpm, {a.duration_s:g} s simulated")
    print(f"  numba first call (compile or cache load + 1 ms run): {first:.3f} s")
    print(f"  numba DOPRI5       : {med:.4f} s wall per simulated s (median of {a.repeats}; {steps} steps, "
          f"{r.onset_t_s.size} contact onsets)")
    print(f"  solve_ivp {a.ivp_method:<8} : {med_ivp:.4f} s wall per simulated s (median of {a.ivp_repeats}; "
          f"nfev {rr.stats['nfev']}, {rr.stats['segments']} segments)")
    print(f"  ratio solve_ivp / numba = {med_ivp / med:.1f}x")


if __name__ == "__main__":
    main()
