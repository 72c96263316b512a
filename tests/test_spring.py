"""Spring placement optimisation: the optimum is checked with the full, independent kinetostatic model."""
from __future__ import annotations

import numpy as np
import pytest

from labrig.analysis.model.kinematics import crank_grid, rpm_to_rad_s
from labrig.analysis.model.kinetostatics import kinetostatics, sign_changes
from labrig.analysis.model.mechanism import THESIS_OPTIMUM_SPRING, Spring, default_mechanism, mid_link_spring
from labrig.analysis.model.spring import _SpringModel, evaluate_spring, optimise_spring
from labrig.errors import ModelError, UsageError


def full_model(mech, spring, rpm, step_deg=0.1):
    th = crank_grid(step_deg)
    return th, kinetostatics(mech.with_params(spring=spring), th, rpm_to_rad_s(rpm))


def test_superposition_model_matches_full_kinetostatics():
    mech = default_mechanism(g=9.81, theta1=0.2)
    model = _SpringModel(mech, 415, 240)
    springs = [Spring(0.362, 0.031), Spring(0.1, 0.2, k=800.0, s0=0.05), mid_link_spring()]
    T2, MA, s = model.evaluate([x.b3 for x in springs], [x.b4 for x in springs], [x.k for x in springs],
                               [x.s0 for x in springs])
    for i, sp in enumerate(springs):
        f = kinetostatics(mech.with_params(spring=sp), model.theta2, rpm_to_rad_s(415))
        assert np.abs(f.T2 - T2[i]).max() < 1e-12 * np.abs(f.T2).max()
        assert np.abs(f.moment_A - MA[i]).max() < 1e-12 * np.abs(f.moment_A).max()
        assert np.allclose(f.spring_length, s[i], rtol=1e-13)


@pytest.mark.parametrize("inertias", ["consistent", "printed"])
def test_optimum_keeps_m_a_one_signed_and_beats_the_thesis_cases(inertias):
    mech = default_mechanism(thesis_printed_inertias=(inertias == "printed"))
    opt = optimise_spring(mech, 277, seed=0)
    assert opt.feasible and opt.moment_A_sign in (1, -1)
    sp = opt.spring
    assert 0 < sp.b3 < mech.L3 and 0 < sp.b4 < mech.L4 and sp.k == 279.0 and sp.s0 == 0.110
    # independent re-check on a 10x finer grid with the full model
    th, f = full_model(mech, sp, 277)
    assert sign_changes(th, f.moment_A, periodic=True).size == 0
    assert np.min(opt.moment_A_sign * f.moment_A) > 0.5 * opt.margin_Nm
    assert (f.spring_length >= sp.s0 * (1 - 1e-6)).all()          # extension spring stays stretched
    assert abs(np.abs(f.T2).max() - opt.max_abs_T2_Nm) < 2e-3 * opt.max_abs_T2_Nm
    # at least as good as the one-signed reference designs, and no spring cannot be beaten by much
    for ref in (THESIS_OPTIMUM_SPRING, mid_link_spring(mech)):
        r = evaluate_spring(mech, ref, 277, n_angles=opt.n_angles)
        if not r["moment_A_sign_changes_deg"]:
            assert opt.max_abs_T2_Nm <= r["max_abs_input_torque_Nm"] + 1e-6


def test_optimisation_is_reproducible_with_a_seed():
    mech = default_mechanism()
    a = optimise_spring(mech, 277, seed=4)
    b = optimise_spring(mech, 277, seed=4)
    assert a.spring == b.spring and a.max_abs_T2_Nm == b.max_abs_T2_Nm


def test_thesis_sign_convention_and_free_stiffness():
    mech = default_mechanism()
    neg = optimise_spring(mech, 415, sign=-1, seed=1)
    th, f = full_model(mech, neg.spring, 415)
    assert neg.moment_A_sign == -1 and f.moment_A.max() < 0
    free = optimise_spring(mech, 277, optimise_k_s0=True, seed=0)
    assert free.feasible
    th, f = full_model(mech, free.spring, 277)
    assert sign_changes(th, f.moment_A, periodic=True).size == 0


def test_infeasible_problem_raises_model_error():
    # printed inertias at 554 rpm: no spring with k = 279 N/m within the bounds keeps M_A one-signed
    with pytest.raises(ModelError, match="one-signed"):
        optimise_spring(default_mechanism(thesis_printed_inertias=True), 554, seed=0)


def test_bad_arguments():
    with pytest.raises(UsageError):
        optimise_spring(default_mechanism(), 277, sign=2)
    with pytest.raises(UsageError):
        optimise_spring(default_mechanism(), 277, n_angles=3)
