"""The rig facts the thesis leaves open (labrig.rig): each one expressible, each checked independently."""
import math

import numpy as np
import pytest

from labrig.analysis.model.clearance import ClearanceJoint, Drive, simulate
from labrig.analysis.model.contact import ContactLaw, rig_contact_law
from labrig.analysis.model.kinetostatics import kinetostatics
from labrig.analysis.model.mechanism import COUPLERS, default_mechanism, mirrored, with_follower_mass
from labrig.analysis.model.response import daq_view, steady_state_cycle
from labrig.errors import UsageError
from labrig.rig import COUPLER_BENDING_MODES, DAQ_BANDWIDTH_HZ, RIGID_COUPLER

LAW = rig_contact_law()


def test_rigid_reference_has_no_modes_and_flexible_bars_their_converged_number():
    for name, c in COUPLERS.items():
        cyc = steady_state_cycle(415, 0.0, name)
        if name == RIGID_COUPLER:
            assert c.rigid and c.modes == 0 and cyc.params["n_modes"] == 0
            assert np.all(cyc.strain_top_microstrain == 0)
        else:
            assert c.modes == COUPLER_BENDING_MODES[name] == cyc.params["n_modes"] >= 1
            assert np.abs(cyc.strain_top_microstrain).max() > 10


@pytest.mark.parametrize("name", ["steel-5mm", "steel-1.5mm"])
def test_clockwise_crank_is_the_mirror_image(name):
    # independent of response.py's mirror bookkeeping: the integrator itself with omega2 < 0 against the
    # mirrored mechanism turning counter-clockwise; every angle negated, every force magnitude equal
    mech = default_mechanism(name, g=9.81, gravity_angle_deg=-60)
    joint = ClearanceJoint(0.5e-3, law=LAW)
    t = np.linspace(0, 0.3, 3001)
    cw = simulate(mech, joint, 415, 0.3, t_out=t, n_modes=COUPLERS[name].modes, direction=-1)
    mi = simulate(mirrored(mech), joint, 415, 0.3, t_out=t, n_modes=COUPLERS[name].modes)
    assert np.allclose(cw.theta2, -mi.theta2) and np.allclose(cw.theta4, -mi.theta4, atol=1e-6)
    # impacts are stiff: the two step sequences differ by rounding, so compare peaks and the rms difference
    assert cw.onset_peak_force_N.max() == pytest.approx(mi.onset_peak_force_N.max(), rel=1e-2)
    assert np.sqrt(np.mean((cw.normal_force_N - mi.normal_force_N) ** 2)) < 1e-3 * mi.normal_force_N.max()
    if mi.modal_q.size:                                   # mirrored, the n3 face is the other one
        assert np.allclose(cw.modal_q, -mi.modal_q, atol=1e-3 * np.abs(mi.modal_q).max())
    assert cw.energy_residual_fraction < 1e-3
    # and the rotation direction matters: the clockwise rig is not the counter-clockwise one
    ccw = simulate(mech, joint, 415, 0.3, t_out=t, n_modes=COUPLERS[name].modes)
    assert np.max(np.abs(np.abs(ccw.theta4) - np.abs(cw.theta4))) > 1e-3
    # steady_state_cycle(direction=-1) returns the clockwise rig on its own crank angles
    cyc = steady_state_cycle(415, 1.0, name, mech, direction=-1)
    mc = steady_state_cycle(415, 1.0, name, mirrored(mech))
    n = cyc.crank_angle_rad.size
    assert np.allclose(cyc.follower_accel_m_s2, -mc.follower_accel_m_s2[(-np.arange(n)) % n])
    with pytest.raises(UsageError, match="direction"):
        steady_state_cycle(415, 1.0, name, direction=0)


@pytest.mark.parametrize("name", ["steel-5mm", "aluminium-3mm"])
def test_journal_side(name):
    mech = default_mechanism(name)
    nm = COUPLERS[name].modes
    runs = {}
    for law in (ContactLaw(restitution=0.5, friction=0.0), LAW):
        for side in ("coupler", "follower"):
            res = simulate(mech, ClearanceJoint(0.5e-3, law=law, journal_on=side), 415, 0.3, n_modes=nm,
                           drive=Drive())
            assert res.energy_residual_fraction < 1e-3
            runs[law.friction, side] = res
    # frictionless: which link carries the journal cannot matter (limiting case)
    assert np.allclose(runs[0.0, "coupler"].theta4, runs[0.0, "follower"].theta4, atol=1e-9)
    # with friction the couples R_j F_t and -R_s F_t change links, and the motion changes
    assert np.max(np.abs(runs[LAW.friction, "coupler"].theta4 - runs[LAW.friction, "follower"].theta4)) > 1e-5
    with pytest.raises(UsageError, match="journal_on"):
        ClearanceJoint(0.5e-3, journal_on="crank")


def test_gravity_direction_is_a_rotation_of_the_rig():
    # gravity turned by beta in a fixed rig = the rig turned by -beta under fixed gravity (same torque at the
    # same crank angle relative to the ground link)
    beta = math.radians(35.0)
    th = np.linspace(0, 2 * np.pi, 361)
    a = kinetostatics(default_mechanism("steel-2mm", g=9.81, gravity_angle=-np.pi / 2 + beta), th, 30.0)
    b = kinetostatics(default_mechanism("steel-2mm", g=9.81, theta1=-beta), th - beta, 30.0)
    assert np.allclose(a.T2, b.T2, atol=1e-10)
    assert not np.allclose(a.T2, kinetostatics(default_mechanism("steel-2mm", g=9.81), th, 30.0).T2, atol=1e-3)
    # and the clearance model keeps its energy account with gravity at any angle in the plane
    for name in ("steel-5mm", "steel-2mm"):
        mech = default_mechanism(name, g=9.81, gravity_angle_deg=25.0)
        res = simulate(mech, ClearanceJoint(0.5e-3, law=LAW), 277, 0.3, n_modes=COUPLERS[name].modes, drive=Drive())
        assert res.energy_residual_fraction < 1e-3


def test_accelerometer_mass_on_the_follower():
    mech = default_mechanism()
    r = mech.L4 - 0.020
    heavy = with_follower_mass(mech, 0.015, r)
    # about the pivot C the follower gains exactly m r²; its first moment m r
    def jc(m):
        return m.I4 + m.m4 * m.rg4**2

    assert jc(heavy) == pytest.approx(jc(mech) + 0.015 * r**2)
    assert heavy.m4 * heavy.rg4 == pytest.approx(mech.m4 * mech.rg4 + 0.015 * r)
    assert with_follower_mass(mech, 0.0, r) is mech
    a0 = np.abs(steady_state_cycle(415, 1.0, accel_mass_kg=0.0).follower_accel_m_s2).max()
    a1 = np.abs(steady_state_cycle(415, 1.0, accel_mass_kg=0.015).follower_accel_m_s2).max()
    assert a0 != a1
    with pytest.raises(UsageError):
        with_follower_mass(mech, -1.0, r)


def test_accelerometer_tilt_adds_the_centripetal_part():
    # ideal joint: a tilted sensor reads cos(b) alpha4 r - sin(b) omega4² r
    b = math.radians(10)
    a = steady_state_cycle(415, 0.0, accel_tilt_rad=b)
    a0 = steady_state_cycle(415, 0.0)
    from labrig.analysis.model.kinematics import kinematics
    mech = default_mechanism()
    kin = kinematics(mech, a0.crank_angle_rad, 415 * 2 * np.pi / 60)
    r = mech.L4 - 0.020
    assert np.allclose(a.follower_accel_m_s2, math.cos(b) * a0.follower_accel_m_s2 - math.sin(b) * kin.omega4**2 * r)


def test_daq_bandwidth():
    th = np.arange(3600) * 2 * np.pi / 3600
    rpm = 277.0
    f = rpm / 60.0
    x = np.sin(round(900 / f) * th)                      # ~900 Hz
    assert np.allclose(daq_view(x, rpm, bandwidth_hz=1200), x, atol=1e-9)
    assert np.abs(daq_view(x, rpm, bandwidth_hz=700)).max() < 1e-9
    assert np.allclose(daq_view(x, rpm), daq_view(x, rpm, bandwidth_hz=DAQ_BANDWIDTH_HZ))
    with pytest.raises(UsageError):
        daq_view(x, rpm, bandwidth_hz=0)


# ---------------------------------------------------------------------------------------------- one home
#: the linkage's facts in labrig.rig whose values are distinctive enough to find as literals elsewhere
LINKAGE_FACTS = ("GROUND_LENGTH_M", "COUPLER_LENGTH_M", "FOLLOWER_LENGTH_M", "CRANK_INERTIA_KG_M2", "FOLLOWER_MASS_KG",
                 "THESIS_PRINTED_I3_KG_M2", "THESIS_PRINTED_I4_KG_M2", "SPRING_STIFFNESS_N_PER_M",
                 "SPRING_FREE_LENGTH_M", "SPRING_OPTIMUM_B3_M", "SPRING_OPTIMUM_B4_M")


def _number_literals(values: dict[float, str]) -> list[str]:
    """``file:line literal (fact)`` for every number token of the installed package's modules, rig.py aside,
    whose value is one of ``values`` (comments and docstrings are not number tokens)."""
    import io
    import tokenize
    from pathlib import Path

    import labrig.analysis
    import labrig.drivers

    hits = []
    for pkg in (labrig, labrig.drivers, labrig.analysis):
        for path in Path(pkg.__file__).parent.rglob("*.py"):
            if path.name == "rig.py" and path.parent == Path(labrig.__file__).parent:
                continue
            for tok in tokenize.generate_tokens(io.StringIO(path.read_text()).readline):
                if tok.type == tokenize.NUMBER and not tok.string.lower().startswith(("0x", "0b", "0o")) \
                        and float(tok.string.replace("_", "").rstrip("jJ")) in values:
                    hits.append(f"{path}:{tok.start[0]} {tok.string} ({values[float(tok.string.replace('_', ''))]})")
    return sorted(set(hits))


def test_each_linkage_fact_has_one_home():
    import labrig.rig as rig

    values = {float(getattr(rig, name)): name for name in LINKAGE_FACTS}
    values[rig.COUPLER_MASSES_KG[RIGID_COUPLER]] = "COUPLER_MASSES_KG[RIGID_COUPLER]"
    assert len(values) == len(LINKAGE_FACTS) + 1  # distinct values, so each literal names one fact
    assert _number_literals(values) == []


def test_the_model_reads_the_linkage_from_the_rig():
    # the same objects, not equal numbers written again (a literal 0.256 elsewhere is another float object)
    import inspect

    import labrig.rig as rig
    from labrig.analysis.model.clearance import ClearanceResult
    from labrig.analysis.model.kinematics import follower_point
    from labrig.analysis.model.mechanism import THESIS_OPTIMUM_SPRING, Mechanism, Spring

    m = Mechanism()
    assert (m.L1, m.L2, m.L3, m.L4, m.theta1) == (rig.GROUND_LENGTH_M, rig.CRANK_LENGTH_M, rig.COUPLER_LENGTH_M,
                                                 rig.FOLLOWER_LENGTH_M, rig.GROUND_ANGLE_RAD)
    assert m.L1 is rig.GROUND_LENGTH_M and m.L3 is rig.COUPLER_LENGTH_M and m.L4 is rig.FOLLOWER_LENGTH_M
    assert m.m2 is rig.CRANK_MASS_KG and m.m4 is rig.FOLLOWER_MASS_KG and m.I2 is rig.CRANK_INERTIA_KG_M2
    assert m.m3 is rig.COUPLER_MASSES_KG[RIGID_COUPLER] and m.rg2 is rig.CRANK_CG_FROM_O_M
    assert m.gravity_angle is rig.GRAVITY_ANGLE_RAD
    assert Spring(0.1, 0.1).k is rig.SPRING_STIFFNESS_N_PER_M and Spring(0.1, 0.1).s0 is rig.SPRING_FREE_LENGTH_M
    assert (THESIS_OPTIMUM_SPRING.b3, THESIS_OPTIMUM_SPRING.b4) == (rig.SPRING_OPTIMUM_B3_M, rig.SPRING_OPTIMUM_B4_M)
    for fn in (follower_point, ClearanceResult.follower_point_acceleration, ClearanceResult.follower_sensor_acceleration):
        assert inspect.signature(fn).parameters["distance_from_B"].default is rig.ACCEL_SENSOR_DISTANCE_M
    # and default_mechanism builds the rig: the uniform follower from its length and mass
    d = default_mechanism()
    assert d.I4 == pytest.approx(rig.FOLLOWER_MASS_KG * rig.FOLLOWER_LENGTH_M**2 / 12.0, rel=1e-15)
