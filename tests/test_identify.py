"""Identification of the rig's unknowns (analysis/model/identify.py): objective, cache, parallel sweep."""
import math

import numpy as np
import pytest

from labrig.analysis.model.identify import (BANDWIDTHS_HZ, THESIS_POINTS, RigParameters, RunCache, _conditions,
                                            evaluate, sweep)
from labrig.analysis.model.response import daq_view, identified_cycle, mode_convergence
from labrig.rig import COUPLER_BENDING_MODES, COUPLER_NAMES, IDENTIFIED_RIG


def _fake_runs(scale):
    """Runs whose every peak is the thesis value times ``scale(point)``."""
    runs = {}
    for kind, c, cl, rpm, ref, _ in THESIS_POINTS:
        r = runs.setdefault((c, cl, rpm), {"accel_peak_m_s2": {f"{b:.0f}": 0.0 for b in BANDWIDTHS_HZ},
                                           "strain_peak_microstrain": 0.0})
        if kind == "accel":
            r["accel_peak_m_s2"] = {f"{b:.0f}": ref * scale(c, cl, rpm) for b in BANDWIDTHS_HZ}
        else:
            r["strain_peak_microstrain"] = ref
    return runs


def test_objective_is_the_mean_squared_log_ratio():
    e = evaluate(RigParameters(), _fake_runs(lambda c, cl, rpm: 1.0), 900.0)
    assert e.objective == 0.0 and e.worst_ratio == 1.0 and e.ordering_ok
    # one point a factor 2 off, out of 14 acceleration points
    e = evaluate(RigParameters(), _fake_runs(lambda c, cl, rpm: 2.0 if (c, cl, rpm) == ("steel-2mm", 1.0, 554.0)
                                             else 1.0), 900.0)
    assert e.objective == pytest.approx(math.log(2.0) ** 2 / 14) and e.worst_ratio == pytest.approx(2.0)
    # a flexible bar above the rigid one breaks the thesis' ordering
    e = evaluate(RigParameters(), _fake_runs(lambda c, cl, rpm: 3.0 if c == "steel-1.5mm" else 1.0), 900.0)
    assert not e.ordering_ok


def test_identified_point_matches_the_cycle_and_cache_and_pool_agree(tmp_path):
    # the sweep on two processes, cached on disk; a second sweep reads every run from the cache (an executor
    # that would fail if asked to compute proves it) and agrees with a direct computation
    p = RigParameters.identified()
    cache = RunCache(tmp_path / "cache")
    runs = sweep([p], cache, workers=2)[p]
    assert len(list((tmp_path / "cache").glob("*.json"))) == len(_conditions())

    class NoCompute:
        def submit(self, *a):
            raise AssertionError("a cached run was recomputed")

        map = submit

    again = sweep([p], RunCache(tmp_path / "cache"), executor=NoCompute())[p]
    assert again == runs
    bw = IDENTIFIED_RIG["bandwidth_hz"]
    a = identified_cycle(554.0, 1.0, "steel-5mm").follower_accel_m_s2
    assert runs["steel-5mm", 1.0, 554.0]["accel_peak_m_s2"][f"{bw:.0f}"] == pytest.approx(
        np.abs(daq_view(a, 554.0, bandwidth_hz=bw)).max(), rel=1e-9)
    e = evaluate(p, runs, bw)
    assert e.worst_ratio < 1.3 and e.ordering_ok
    # another candidate is another run (the key holds the whole description)
    q = RigParameters.identified().__class__(**{**p.__dict__, "friction": 0.33})
    assert cache.key(p, ("steel-5mm", 1.0, 554.0)) != cache.key(q, ("steel-5mm", 1.0, 554.0))
    assert cache.key(p, ("steel-5mm", 0.0, 554.0)) == cache.key(q, ("steel-5mm", 0.0, 554.0))  # ideal joint


@pytest.mark.slow
@pytest.mark.parametrize("coupler", [c for c in COUPLER_NAMES if c in COUPLER_BENDING_MODES])
def test_number_of_modes_is_the_converged_one(coupler):
    n, table = mode_convergence(coupler)
    assert n == COUPLER_BENDING_MODES[coupler]
    # the check is not vacuous: one mode fewer is off by more than the tolerance somewhere
    assert np.max(np.abs(table[n - 1] / table[max(table)] - 1)) > 0.03
