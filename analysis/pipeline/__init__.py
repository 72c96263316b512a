"""Session-aware analysis: one pass over a recorded (or model) session, chunk by chunk.

:func:`analyse_session` reads a session (a path, or anything shaped like :class:`labrig.session.SessionReader`:
``read(names, start, stop)``, ``events("crank_index")``, ``channels`` (name -> spec with ``units``,
``calibration``, ``raw_dtype``, ``scale``, ``offset``), ``conditions``, ``truth``, ``gaps``, ``n_samples``,
``sample_period_s``, ``simulated``) in chunks of ``chunk_samples`` and computes

* crank angle from the index pulses (repaired: missed / doubled pulses reported), speed-weighted with the
  tachometer between pulses;
* impacts (:class:`labrig.analysis.signals.impacts.ImpactStream`, chunk-exact; with the session's speed and coupler
  the ideal-joint acceleration at the crank angle is the baseline and its peak the impact scale) with
  revolution and crank angle, per revolution counts and the session summary (impacts per revolution, angle clusters, peak statistics);
* strain: bridge volts -> microstrain with the channel's recorded calibration, tare on the first revolution's
  mean (or the recorded zero offset, or a given voltage); model sessions' ``strain`` is microstrain already;
* crank torque from the motor current (Kt, pulley ratio, no-load current; defaults = the simulator's
  ``MotorDrive``) or a model session's ``input_torque``; crank speed fluctuation;
* data quality: gaps, saturation (samples at an ADC rail) per channel;
* the score against the session's truth (``score_impacts``) and the comparison of the detected impact
  angles with the impact rule (``predicted_impact_angles``) and the clearance model
  (``steady_state_cycle(...).impact_angles_rad``).

Memory is bounded by the chunk size (plus per-revolution tables and per-impact rows), independent of the
session length. Per-revolution quantities are computed on a buffer that starts at an index pulse and carries
the unfinished revolution into the next chunk, so every revolution is processed whole, once; the speed-weighted
crank angle between two pulses depends only on the samples between them, so it is chunk-exact too. The result
equals the in-memory path (``chunk_samples >= n_samples``) up to floating-point summation order of the cycle
averages (test_pipeline).

The package is split by what each part holds (the way h5py's ``_hl/`` is): ``params`` (:class:`PipelineParams`,
the drive defaults), ``result`` (:class:`SessionAnalysis`), ``streaming`` (the one pass over the chunks: the
channel plan, the chunk reader, the impact collector, the revolution accumulator), ``summary`` (the summaries
built from the accumulated state), ``conditions`` (the session's conditions and the model's predictions) and
``analyse`` (:func:`analyse_session`; the impacts figure is in :mod:`labrig.analysis.plots`). The public names are importable from here.

This package never imports ``labrig.drivers``.
"""
from labrig.analysis.pipeline.analyse import analyse_session
from labrig.analysis.pipeline.conditions import SPEED_MISMATCH_FRACTION, _ideal_joint_curve  # noqa: F401
from labrig.analysis.pipeline.params import DEFAULT_KT_NM_PER_A, DEFAULT_NOLOAD_CURRENT_A, DEFAULT_PULLEY_RATIO, \
    PROFILE_CHANNELS, PipelineParams
from labrig.analysis.pipeline.result import SessionAnalysis
from labrig.analysis.pipeline.streaming import _rev_matrices  # noqa: F401

__all__ = ["PipelineParams", "SessionAnalysis", "analyse_session",
           "DEFAULT_KT_NM_PER_A", "DEFAULT_NOLOAD_CURRENT_A", "DEFAULT_PULLEY_RATIO", "PROFILE_CHANNELS",
           "SPEED_MISMATCH_FRACTION"]
