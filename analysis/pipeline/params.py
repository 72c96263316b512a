"""The parameters of a session analysis (:class:`PipelineParams`) and the drive's defaults for torque from current."""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from labrig.analysis.signals.impacts import ImpactParams
from labrig.rig import MOTOR_NO_LOAD_CURRENT_A, MOTOR_TORQUE_CONSTANT_NM_A, PULLEY_RATIO

#: defaults of the drive (the simulator's ``MotorDrive``: MAGMOTOR C/S 40 Z2 500, pulley 3:1; labrig.rig)
DEFAULT_KT_NM_PER_A = MOTOR_TORQUE_CONSTANT_NM_A
DEFAULT_NOLOAD_CURRENT_A = MOTOR_NO_LOAD_CURRENT_A
DEFAULT_PULLEY_RATIO = PULLEY_RATIO
PROFILE_CHANNELS = ("accel", "strain", "torque", "speed")


@dataclass(frozen=True)
class PipelineParams:
    """Parameters of :func:`analyse_session`.

    Attributes
    ----------
    impacts : ImpactParams
        Impact detector parameters.
    kt_Nm_per_A, noload_current_A, pulley_ratio, efficiency : float
        Drive constants for torque from current: ``T = ratio * eta * Kt * (I - I_noload)`` (N·m at the crank).
    strain_zero : "first_revolution" | "calibration" | float
        Bridge zero: mean over the first complete revolution (default), the calibration's ``zero_offset_V``,
        or a voltage (V).
    strain_vibration : bool
        Per-revolution vibration fit + spectrum of the strain for *every* revolution (slow). Off: only the
        revolutions of the first buffer (``vibration_revolutions``) are analysed, which gives the session's
        dominant strain frequency.
    vibration_revolutions : int
        Revolutions used for the dominant frequency when ``strain_vibration`` is off.
    n_bins : int
        Crank-angle grid of the cycle profiles (points per revolution).
    speed_weighted_angle : bool
        Use the tachometer between index pulses (falls back to linear where the speed is not positive).
    edge_guard_s : float
        Impacts (detected and true) within this time of the record's first or last sample are dropped: a burst
        cut by an edge cannot be dated. (Gaps mask locally instead: ``impacts.gap_guard_s``.)
    min_revolution_coverage : float
        A revolution counts in the per-revolution tables and the impact rates if at least this fraction of its
        samples was recorded (gaps bridged linearly); its coverage is reported.
    min_cluster_fraction, min_cluster_rate : float
        Impact clusters vs minor transients (:func:`labrig.analysis.signals.impact_clusters.classify_clusters`): an impact
        cluster's median size is at least ``min_cluster_fraction`` x the strongest cluster's, and it recurs in
        at least ``min_cluster_rate`` of the revolutions (a clearance joint knocks at the same crank angle
        revolution after revolution; a handful of transients at one angle is not an impact pattern).
    score_tolerance_s : float
        Matching tolerance against the truth (s).
    model_comparison : bool
        Compute the clearance model's steady-state cycle for the comparison (cached; ~1 s per condition).
    keep_revolutions : int
        Individual revolutions of the acceleration kept for the overlay plot.
    cycle_profiles : bool
        Accumulate the cycle-average curves over crank angle (needed by the overlay and campaign figures;
        about a quarter of the pipeline's time).
    ideal_joint_baseline : bool
        Optional aid, off by default (the detector needs no model). On, with the session's coupler known:
        subtract the ideal-joint (rigid-body) sensor-axis acceleration at the **measured** mean crank speed
        (index pulses) and the crank angle (linear between the pulses) before impact detection, and set
        ``impacts.ideal_peak_m_s2`` to its peak |a| (unless given), so an impact must also stand out of that
        curve by ``impacts.min_excess_fraction`` x its peak (the former rigid-body scale, docs/analysis.md §2).
    impacts_only : bool
        Read and analyse only what the impacts need (acceleration, tachometer for the crank angle, index
        pulses): no strain, no torque.
    """

    impacts: ImpactParams = field(default_factory=ImpactParams)
    kt_Nm_per_A: float = DEFAULT_KT_NM_PER_A
    noload_current_A: float = DEFAULT_NOLOAD_CURRENT_A
    pulley_ratio: float = DEFAULT_PULLEY_RATIO
    efficiency: float = 1.0
    strain_zero: Any = "first_revolution"
    strain_vibration: bool = False
    vibration_revolutions: int = 16
    n_bins: int = 720
    speed_weighted_angle: bool = True
    edge_guard_s: float = 0.05
    min_revolution_coverage: float = 0.5
    min_cluster_fraction: float = 0.25
    min_cluster_rate: float = 0.2
    score_tolerance_s: float = 0.003
    model_comparison: bool = True
    keep_revolutions: int = 12
    cycle_profiles: bool = True
    ideal_joint_baseline: bool = False
    impacts_only: bool = False
