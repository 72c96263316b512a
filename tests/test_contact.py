"""Contact laws of the clearance joint (analysis/model/contact.py): stiffness, single impacts, friction."""
import math

import numpy as np
import pytest

from labrig.analysis.model.contact import (RIG_FRICTION, ContactLaw, cylinder_linear_stiffness, friction_force,
                                     hertz_stiffness_eq21, normal_force, normal_force_array, rig_contact_law,
                                     single_impact, step_function)


def test_eq21_stiffness_by_hand():
    # steel journal r = 3.5 mm in a 4.0 mm sleeve: h = (1 - 0.29²)/(π 207e9) each
    h = (1 - 0.29**2) / (math.pi * 207e9)
    r_eff = 3.5e-3 * 4.0e-3 / 0.5e-3
    expected = 4.0 / (3.0 * math.pi * 2 * h) * math.sqrt(r_eff)
    assert hertz_stiffness_eq21(3.5e-3, 4.0e-3) == pytest.approx(expected, rel=1e-12)
    assert 1e10 < expected < 5e10                       # N/m^1.5, order of magnitude check
    # smaller clearance -> more conformal -> stiffer
    assert hertz_stiffness_eq21(3.5e-3, 3.75e-3) > hertz_stiffness_eq21(3.5e-3, 4.0e-3)
    with pytest.raises(ValueError):
        hertz_stiffness_eq21(3.5e-3, 3.5e-3)


def test_cylinder_linear_stiffness():
    e_star = 1 / (2 * (1 - 0.29**2) / 207e9)
    assert cylinder_linear_stiffness(0.01) == pytest.approx(math.pi / 4 * e_star * 0.01)


def test_step_function_matches_cubic():
    x = np.linspace(-1e-5, 3e-5, 101)
    got = np.array([step_function(v, 0.0, 0.0, 2e-5, 7.0) for v in x])
    u = np.clip(x / 2e-5, 0, 1)
    assert np.allclose(got, 7.0 * u * u * (3 - 2 * u))
    assert step_function(1e-5, 0.0, 0.0, 2e-5, 7.0) == pytest.approx(3.5)


def test_normal_force_zero_outside_and_clamped():
    for model in (0, 1, 2):
        assert normal_force(-1e-6, 1.0, model, 1e10, 1.5, 0.5, 100.0, 1e-5, 0.1) == (0.0, 0.0)
        # strongly separating: no adhesive (negative) force
        f, fel = normal_force(1e-7, -100.0, model, 1e10, 1.5, 0.5, 1e6, 1e-8, 0.1)
        assert f == 0.0 and fel > 0
    f = normal_force_array([1e-6, 2e-6], 0.0, ContactLaw(), 1e10)
    assert np.allclose(f, 1e10 * np.array([1e-6, 2e-6]) ** 1.5)


@pytest.mark.parametrize("e", [1.0, 0.95, 0.9])
def test_single_impact_lankarani_nikravesh_restitution(e):
    law = ContactLaw(model="lankarani-nikravesh", restitution=e)
    K = hertz_stiffness_eq21(3.5e-3, 4.0e-3)
    v_out, duration, fmax = single_impact(0.05, 0.2, law, K)
    # LN is derived for e close to 1; within 0.015 for e >= 0.9
    assert v_out / 0.2 == pytest.approx(e, abs=0.015)
    assert duration > 0


def test_lankarani_nikravesh_overestimates_low_restitution():
    # known limitation (the reason the default law is Flores): e = 0.5 rebounds at ~0.72
    v_out, _, _ = single_impact(0.05, 0.3, ContactLaw(model="lankarani-nikravesh", restitution=0.5), 2e10)
    assert 0.65 < v_out / 0.3 < 0.8


@pytest.mark.parametrize("e", [0.9, 0.7, 0.5])
def test_single_impact_flores_restitution(e):
    law = ContactLaw(model="flores", restitution=e)
    v_out, _, _ = single_impact(0.05, 0.3, law, 2e10)
    assert v_out / 0.3 == pytest.approx(e, abs=0.035)
    # independent of mass and speed (the hysteresis is scaled by the impact speed)
    v2, _, _ = single_impact(0.2, 0.05, law, 2e10)
    assert v2 / 0.05 == pytest.approx(v_out / 0.3, abs=2e-3)


def test_elastic_hertz_impact_peak_and_duration():
    # e = 1: energy conserved; peak force from (n+1)/2 m v² = K δmax^(n+1)/(n+1)... i.e. ½ m v² = K δ^(n+1)/(n+1)
    m, v, K, n = 0.05, 0.2, 2e10, 1.5
    law = ContactLaw(model="lankarani-nikravesh", restitution=1.0)
    v_out, duration, fmax = single_impact(m, v, law, K)
    dmax = ((n + 1) * m * v**2 / (2 * K)) ** (1 / (n + 1))
    assert v_out == pytest.approx(v, rel=1e-4)
    assert fmax == pytest.approx(K * dmax**n, rel=1e-3)
    # Hertz contact duration 2.94 dmax / v (exact for n = 1.5)
    assert duration == pytest.approx(2.943 * dmax / v, rel=5e-3)


def test_adams_impact_dissipates_more_with_more_damping():
    K = 2e10
    outs = [single_impact(0.05, 0.2, ContactLaw(model="adams-impact", c_max=c, d_max=1e-7), K)[0] / 0.2
            for c in (0.0, 50.0, 200.0)]
    assert outs[0] == pytest.approx(1.0, rel=1e-4)
    assert outs[0] > outs[1] > outs[2] > 0


def test_friction_regularised_coulomb():
    assert friction_force(10.0, 1.0, 0.1, 1e-3) == pytest.approx(-1.0, rel=1e-6)
    assert friction_force(10.0, -1.0, 0.1, 1e-3) == pytest.approx(1.0, rel=1e-6)
    assert friction_force(10.0, 0.0, 0.1, 1e-3) == 0.0
    vs = np.linspace(-0.01, 0.01, 41)
    f = np.array([friction_force(10.0, v, 0.1, 1e-3) for v in vs])
    assert np.all(np.abs(f) <= 1.0 + 1e-12) and np.all(f * vs <= 0)


def test_unknown_model_rejected():
    with pytest.raises(ValueError):
        _ = ContactLaw(model="bogus").model_id


def test_rig_contact_law_is_the_bare_law_with_dry_friction():
    rig = rig_contact_law()
    assert 0.3 <= RIG_FRICTION <= 0.4 and rig.friction == RIG_FRICTION      # dry steel on steel
    assert rig.stiffness is None and rig.model == "flores" and rig.restitution == 0.5   # eq. 21, unchanged
    assert ContactLaw().friction == 0.0                                      # the bare law stays frictionless
    assert rig == ContactLaw(friction=RIG_FRICTION)
    soft = rig_contact_law(stiffness=1e9, exponent=1.0)
    assert soft.stiffness == 1e9 and soft.exponent == 1.0 and soft.friction == RIG_FRICTION
