"""Crank input torque from motor current, crank speed and its fluctuation.

The DC permanent-magnet motor drives the crank through a pulley pair of ratio 3 (motor:crank, thesis §3.5),
so the torque at the crank is ``T_crank = ratio * eta * Kt * (I - I_noload)`` (N·m), where ``Kt`` (N·m/A) is the
motor torque constant, ``I_noload`` the current that only overcomes the motor's own friction, and ``eta`` the
belt efficiency (1 by default). The crank speed fluctuation per revolution is ``(max - min) / mean``
(coefficient of speed fluctuation; the flywheel of 0.026 kg·m² keeps it small).
"""
from __future__ import annotations

import numpy as np
import pandas as pd

from labrig.analysis.signals.cycles import FS, CrankAngle, clean_index_pulses, per_revolution_reduce
from labrig.errors import AnalysisError, UsageError
from labrig.rig import PULLEY_RATIO, rpm_to_rad_s



def crank_torque_from_current(current_A: np.ndarray, *, kt_Nm_per_A: float, noload_current_A: float = 0.0,
                              ratio: float = PULLEY_RATIO, efficiency: float = 1.0) -> np.ndarray:
    """Crank input torque (N·m) from motor current (A): ``ratio * efficiency * Kt * (I - I_noload)``.

    >>> crank_torque_from_current(np.array([1.2, 3.2]), kt_Nm_per_A=0.085, noload_current_A=1.2)
    array([0.  , 0.51])
    """
    if not kt_Nm_per_A > 0:
        raise UsageError(f"torque constant must be positive, got {kt_Nm_per_A} N·m/A")
    if not ratio > 0 or not 0 < efficiency <= 1:
        raise UsageError("pulley ratio must be positive and efficiency in (0, 1]")
    return ratio * efficiency * kt_Nm_per_A * (np.asarray(current_A, dtype=float) - noload_current_A)


def speed_from_index(index_samples: np.ndarray, fs: float = FS, *, clean: bool = True) -> pd.DataFrame:
    """Mean crank speed of each revolution from index-pulse intervals.

    Returns
    -------
    DataFrame with ``revolution``, ``start_sample``, ``t_mid_s`` (middle of the revolution), ``speed_rpm``.
    """
    pulses = np.asarray(index_samples, dtype=np.int64)
    if clean:
        pulses, _, _ = clean_index_pulses(pulses)
    pulses = np.sort(pulses)
    if pulses.size < 2:
        raise AnalysisError("need at least two index pulses for a speed")
    d = np.diff(pulses).astype(float)
    return pd.DataFrame({
        "revolution": np.arange(d.size),
        "start_sample": pulses[:-1],
        "t_mid_s": (pulses[:-1] + d / 2) / fs,
        "speed_rpm": 60.0 * fs / d,
    })


def speed_fluctuation_per_revolution(speed_rpm: np.ndarray, crank: CrankAngle) -> pd.DataFrame:
    """Crank speed statistics of each complete revolution from a speed signal (rpm, one value per sample).

    Returns
    -------
    DataFrame with ``revolution``, ``start_sample``, ``mean_rpm``, ``min_rpm``, ``max_rpm``,
    ``fluctuation`` = (max - min) / mean (-). :func:`speed_fluctuation_columns` gives the same columns as arrays.
    """
    return pd.DataFrame(speed_fluctuation_columns(speed_rpm, crank))


def speed_fluctuation_columns(speed_rpm: np.ndarray, crank: CrankAngle) -> dict[str, np.ndarray]:
    """The columns of :func:`speed_fluctuation_per_revolution` as arrays (no DataFrame: a chunked pass that
    collects rows per chunk saves ~1 ms a chunk)."""
    red = per_revolution_reduce(speed_rpm, crank)
    return {
        "revolution": red["revolution"],
        "start_sample": red["start"],
        "mean_rpm": red["mean"],
        "min_rpm": red["min"],
        "max_rpm": red["max"],
        "fluctuation": (red["max"] - red["min"]) / red["mean"],
    }


def speed_fluctuation_from_index(index_samples: np.ndarray, fs: float = FS, *, window_rev: int | None = None) -> dict:
    """Speed fluctuation from index intervals alone (only revolution-to-revolution variation is visible).

    Parameters
    ----------
    window_rev : int, optional
        If given, also the (max - min) / mean over each block of ``window_rev`` revolutions.

    Returns
    -------
    dict with ``mean_rpm``, ``min_rpm``, ``max_rpm``, ``fluctuation`` ((max - min) / mean of the per-revolution
    speeds) and ``per_block`` (DataFrame or None).
    """
    df = speed_from_index(index_samples, fs)
    s = df["speed_rpm"].to_numpy()
    out = {"mean_rpm": float(s.mean()), "min_rpm": float(s.min()), "max_rpm": float(s.max()),
           "fluctuation": float((s.max() - s.min()) / s.mean()), "per_block": None}
    if window_rev:
        nb = s.size // window_rev
        if nb:
            blk = s[: nb * window_rev].reshape(nb, window_rev)
            out["per_block"] = pd.DataFrame({"first_revolution": np.arange(nb) * window_rev,
                                             "mean_rpm": blk.mean(1),
                                             "fluctuation": (blk.max(1) - blk.min(1)) / blk.mean(1)})
    return out


def torque_per_revolution(torque_Nm: np.ndarray, crank: CrankAngle, speed_rpm: np.ndarray | None = None) -> pd.DataFrame:
    """Mean, min and max crank torque per complete revolution, and the mean input power if a speed is given.

    Returns
    -------
    DataFrame with ``revolution``, ``start_sample``, ``mean_Nm``, ``min_Nm``, ``max_Nm`` and, with a speed,
    ``mean_power_W`` (mean of T * omega over the revolution). :func:`torque_columns` gives them as arrays.
    """
    return pd.DataFrame(torque_columns(torque_Nm, crank, speed_rpm))


def torque_columns(torque_Nm: np.ndarray, crank: CrankAngle, speed_rpm: np.ndarray | None = None
                   ) -> dict[str, np.ndarray]:
    """The columns of :func:`torque_per_revolution` as arrays."""
    red = per_revolution_reduce(torque_Nm, crank)
    cols = {"revolution": red["revolution"], "start_sample": red["start"], "mean_Nm": red["mean"],
            "min_Nm": red["min"], "max_Nm": red["max"]}
    if speed_rpm is not None:
        power = np.asarray(torque_Nm, dtype=float) * rpm_to_rad_s(np.asarray(speed_rpm, dtype=float))
        cols["mean_power_W"] = per_revolution_reduce(power, crank)["mean"]
    return cols
