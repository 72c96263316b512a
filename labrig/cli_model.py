"""``labrig model``: the rigid four-bar model from the command line (mounted by labrig.cli as ``model``).

Commands: ``kinematics``, ``forces``, ``impacts``, ``spring-optimise``, ``identify``. Tables go to stdout as CSV (one row per
crank angle) or, with ``--json``, as one JSON document; warnings go to stderr. Errors are raised as
:class:`labrig.errors.UsageError` / :class:`labrig.errors.ModelError` (one line; the main CLI maps them to exit
codes 2 / 1).
"""
from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Optional

import numpy as np
import typer

from labrig.analysis.model.kinematics import crank_grid, follower_point, kinematics, rpm_to_rad_s
from labrig.analysis.model.kinetostatics import forces_from_kinematics, sign_changes
from labrig.analysis.model.mechanism import (COUPLERS, THESIS_OPTIMUM_SPRING, Mechanism, check_consistency,
                                       default_mechanism, load_params_toml, mid_link_spring, parse_params)
from labrig.analysis.model.spring import evaluate_spring, optimise_spring
from labrig.cli_options import check_plot, conditions_from_options, force_option, speed_option
from labrig.config import check_mechanism_values
from labrig.errors import UsageError
from labrig.rig import DEFAULT_COUPLER, DEFAULT_SPEED_RPM, SAMPLE_PERIOD_S, SPRING_FREE_LENGTH_M, \
    SPRING_STIFFNESS_N_PER_M


model_app = typer.Typer(no_args_is_help=True, add_completion=False,
                        help="Rigid four-bar model: kinematics, pin forces, impact prediction, spring optimisation.")

SpeedOpt = speed_option(DEFAULT_SPEED_RPM)
ForceOpt = force_option()
SpringOpt = typer.Option(None, "--spring", help="Attach the spring at b3,b4 (m from A along AB, from C along CB).")
ParamOpt = typer.Option(None, "--param", help="Override a parameter, NAME=VALUE (repeatable), e.g. I3=3.4e-3, g=9.81.")
FileOpt = typer.Option(None, "--params-file", help="TOML file of NAME = VALUE overrides (--param wins).")
CouplerOpt = typer.Option(DEFAULT_COUPLER, "--coupler", help=f"Coupler bar: {', '.join(COUPLERS)}.")
StepOpt = typer.Option(0.4, "--step-deg", help="Crank angle step (deg) over one revolution.")
JsonOpt = typer.Option(False, "--json", help="Print one JSON document instead of a CSV table.")
PlotOpt = typer.Option(None, "--plot", help="Also write a plot (PNG, SVG or PDF by extension).")


def build_mechanism(coupler: str, params: Optional[list[str]], params_file: Optional[Path],
                    spring: Optional[str]) -> Mechanism:
    """Mechanism from CLI options (file < --param < --spring)."""
    overrides: dict = {}
    if params_file is not None:
        overrides.update(load_params_toml(params_file))
    overrides.update(parse_params(params or []))
    if spring is not None:
        parts = [p.strip() for p in spring.split(",")]
        if len(parts) != 2:
            raise UsageError(f"--spring needs b3,b4 in m (e.g. 0.362,0.031), got {spring!r}")
        try:
            overrides["b3"], overrides["b4"] = (float(p) for p in parts)
        except ValueError:
            raise UsageError(f"--spring needs two numbers b3,b4 in m, got {spring!r}") from None
    check_mechanism_values(overrides, where="--param")
    mech = default_mechanism(overrides.pop("coupler", coupler), **overrides)
    for w in check_consistency(mech):
        typer.echo(f"warning: {w}", err=True)
    return mech


def _check_speed(speed_rpm: float | str) -> float:
    """The crank speed (rpm) by the rules of :class:`labrig.rig.Conditions` (one message wherever it is typed)."""
    return conditions_from_options(speed_rpm=speed_rpm).speed_rpm


def _csv(header: list[str], columns: list[np.ndarray]) -> str:
    data = np.column_stack(columns)
    lines = [",".join(header)]
    lines += [",".join(f"{v:.10g}" for v in row) for row in data]
    return "\n".join(lines)


def _mech_summary(mech: Mechanism, speed_rpm: float) -> dict:
    d = {k: getattr(mech, k) for k in ("L1", "L2", "L3", "L4", "theta1", "m2", "m3", "m4", "I2", "I3", "I4",
                                       "rg2", "rg3", "rg4", "branch", "gravity")}
    d["coupler"] = mech.coupler.name if mech.coupler else None
    d["spring"] = None
    if mech.spring is not None:
        s = mech.spring
        d["spring"] = {"b3_m": s.b3, "b4_m": s.b4, "k_N_m": s.k, "s0_m": s.s0}
    d["speed_rpm"] = speed_rpm
    return d


def _mark_impacts(ax, angles_deg) -> None:
    for i, a in enumerate(angles_deg):
        ax.axvline(a, color="red", ls="--", lw=0.8, label="predicted impact (M_A = 0)" if i == 0 else None)


def _save(fig, plot: Path) -> None:
    try:
        fig.savefig(plot)
    except OSError as exc:
        raise UsageError(f"cannot write plot {plot}: {exc}") from None


def _finish(fig, ax, title: str, plot: Path, impact_deg=None) -> None:
    """Grid, legends (and predicted impacts), title; save by extension and close."""
    import matplotlib.pyplot as plt

    for a in ax:
        if impact_deg is not None:
            _mark_impacts(a, impact_deg)
        a.grid(True, alpha=0.3)
        a.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize=8)  # beside, never on the data
    fig.suptitle(title)
    fig.tight_layout()
    _save(fig, plot)
    plt.close(fig)


def _figure(nrows: int):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(nrows, 1, figsize=(10, 2.6 * nrows + 0.6), sharex=True, squeeze=False)
    return plt, fig, axes[:, 0]


@model_app.command("kinematics")
def kinematics_cmd(speed: str = SpeedOpt, spring: Optional[str] = SpringOpt, param: Optional[list[str]] = ParamOpt,
                   params_file: Optional[Path] = FileOpt, coupler: str = CouplerOpt, step_deg: float = StepOpt,
                   point_mm: float = typer.Option(20.0, "--point-mm", help="Follower point distance from B (mm)."),
                   json_out: bool = JsonOpt, plot: Optional[Path] = PlotOpt, force: bool = ForceOpt) -> None:
    """Link angular velocities/accelerations and the follower-point acceleration over one revolution."""
    check_plot(plot, force)
    speed = _check_speed(speed)
    mech = build_mechanism(coupler, param, params_file, spring)
    th = crank_grid(step_deg)
    kin = kinematics(mech, th, rpm_to_rad_s(speed))
    _, _, acc = follower_point(mech, kin, point_mm * 1e-3)
    amag = np.hypot(acc[:, 0], acc[:, 1])
    deg = np.degrees(th)
    if json_out:
        out = {"mechanism": _mech_summary(mech, speed), "point_mm": point_mm,
               "follower_point_accel_max_m_s2": float(amag.max()),
               "crank_angle_deg": deg.tolist(), "theta3_deg": np.degrees(kin.theta3).tolist(), "theta4_deg": np.degrees(kin.theta4).tolist(),
               "omega3_rad_s": kin.omega3.tolist(), "omega4_rad_s": kin.omega4.tolist(),
               "alpha3_rad_s2": kin.alpha3.tolist(), "alpha4_rad_s2": kin.alpha4.tolist(),
               "point_accel_x_m_s2": acc[:, 0].tolist(), "point_accel_y_m_s2": acc[:, 1].tolist(),
               "point_accel_m_s2": amag.tolist()}
        typer.echo(json.dumps(out))
    else:
        typer.echo(_csv(["crank_angle_deg", "theta3_deg", "theta4_deg", "omega3_rad_s", "omega4_rad_s",
                         "alpha3_rad_s2", "alpha4_rad_s2", "point_accel_x_m_s2", "point_accel_y_m_s2",
                         "point_accel_m_s2"],
                        [deg, np.degrees(kin.theta3), np.degrees(kin.theta4), kin.omega3, kin.omega4, kin.alpha3,
                         kin.alpha4, acc[:, 0], acc[:, 1], amag]))
    if plot is not None:
        plt, fig, ax = _figure(3)
        ax[0].plot(deg, kin.omega3, label="ω3 coupler")
        ax[0].plot(deg, kin.omega4, label="ω4 follower")
        ax[0].set_ylabel("angular velocity (rad/s)")
        ax[1].plot(deg, kin.alpha3, label="α3 coupler")
        ax[1].plot(deg, kin.alpha4, label="α4 follower")
        ax[1].set_ylabel("angular acceleration (rad/s²)")
        ax[2].plot(deg, amag, label=f"|a| follower point {point_mm:g} mm from B")
        ax[2].set_ylabel("acceleration (m/s²)")
        ax[2].set_xlabel("crank angle θ2 (deg)")
        _finish(fig, ax, f"Rigid four-bar kinematics at {speed:g} rpm", plot)


def _forces(mech, speed, step_deg):
    th = crank_grid(step_deg)
    kin = kinematics(mech, th, rpm_to_rad_s(speed))
    f = forces_from_kinematics(mech, kin)
    z = sign_changes(th, f.moment_A, periodic=True)
    return th, f, z


@model_app.command("forces")
def forces_cmd(speed: str = SpeedOpt, spring: Optional[str] = SpringOpt, param: Optional[list[str]] = ParamOpt,
               params_file: Optional[Path] = FileOpt, coupler: str = CouplerOpt, step_deg: float = StepOpt,
               json_out: bool = JsonOpt, plot: Optional[Path] = PlotOpt, force: bool = ForceOpt) -> None:
    """Drive torque T2, pin forces and the moment M_A = AB x R34 over one revolution (thesis Figs 7, 9, 16-20)."""
    check_plot(plot, force)
    speed = _check_speed(speed)
    mech = build_mechanism(coupler, param, params_file, spring)
    th, f, z = _forces(mech, speed, step_deg)
    deg = np.degrees(th)
    zdeg = np.degrees(z)
    R34 = f.R34
    if json_out:
        out = {"mechanism": _mech_summary(mech, speed),
               "max_abs_input_torque_Nm": float(np.abs(f.T2).max()),
               "moment_A_sign_changes_deg": [float(v) for v in zdeg],
               "moment_A_min_Nm": float(f.moment_A.min()), "moment_A_max_Nm": float(f.moment_A.max()),
               "max_abs_R34_N": float(np.hypot(R34[:, 0], R34[:, 1]).max()),
               "crank_angle_deg": deg.tolist(), "T2_Nm": f.T2.tolist(), "moment_A_Nm": f.moment_A.tolist(),
               "R12_N": f.R12.tolist(), "R32_N": f.R32.tolist(), "R34_N": R34.tolist(), "R14_N": f.R14.tolist(),
               "spring_force_N": f.spring_force.tolist()}
        typer.echo(json.dumps(out))
    else:
        cols = [deg, f.T2, f.moment_A, f.R12[:, 0], f.R12[:, 1], f.R32[:, 0], f.R32[:, 1], R34[:, 0], R34[:, 1],
                f.R14[:, 0], f.R14[:, 1], np.hypot(f.spring_force[:, 0], f.spring_force[:, 1])]
        typer.echo(_csv(["crank_angle_deg", "T2_Nm", "moment_A_Nm", "R12x_N", "R12y_N", "R32x_N", "R32y_N",
                         "R34x_N", "R34y_N", "R14x_N", "R14y_N", "spring_force_N"], cols))
    if plot is not None:
        plt, fig, ax = _figure(2)
        ax[0].plot(deg, f.T2, label="T2 drive torque")
        ax[0].set_ylabel("torque (N·m)")
        ax[1].plot(deg, f.moment_A, label="M_A = AB × R34")
        ax[1].axhline(0.0, color="k", lw=0.6)
        ax[1].set_ylabel("moment about A (N·m)")
        ax[1].set_xlabel("crank angle θ2 (deg)")
        _finish(fig, ax, f"Rigid four-bar kinetostatics at {speed:g} rpm"
                + ("" if mech.spring is None else f", spring b3={mech.spring.b3:g} m b4={mech.spring.b4:g} m"),
                plot, impact_deg=zdeg)


@model_app.command("impacts")
def impacts_cmd(speed: str = SpeedOpt, spring: Optional[str] = SpringOpt, param: Optional[list[str]] = ParamOpt,
                params_file: Optional[Path] = FileOpt, coupler: str = CouplerOpt, step_deg: float = StepOpt,
                json_out: bool = JsonOpt, plot: Optional[Path] = PlotOpt, force: bool = ForceOpt) -> None:
    """Predicted impacts in joint B: crank angles where M_A changes sign (thesis section 3.3)."""
    check_plot(plot, force)
    speed = _check_speed(speed)
    mech = build_mechanism(coupler, param, params_file, spring)
    th, f, z = _forces(mech, speed, step_deg)
    w = rpm_to_rad_s(speed)
    rows = []
    for a in z:
        i = int(np.argmin(np.abs(np.angle(np.exp(1j * (th - a))))))
        j = (i + 1) % th.size
        slope = f.moment_A[j] - f.moment_A[i - 1]
        R = f.R34[i]
        rows.append({"crank_angle_deg": float(np.degrees(a)),
                     "direction": "negative_to_positive" if slope > 0 else "positive_to_negative",
                     "R34_N": float(np.hypot(*R)),
                     "sample_index": float(a / (abs(w) * SAMPLE_PERIOD_S)) if w else None,
                     "t_s": float(a / abs(w)) if w else None})
    if json_out:
        typer.echo(json.dumps({"mechanism": _mech_summary(mech, speed),
                               "moment_A_sign_changes_deg": [r["crank_angle_deg"] for r in rows],
                               "impacts_per_revolution": len(rows), "impacts": rows}))
    else:
        typer.echo("crank_angle_deg,direction,R34_N,sample_index,t_s")
        for r in rows:
            typer.echo(f"{r['crank_angle_deg']:.3f},{r['direction']},{r['R34_N']:.6g},"
                       f"{r['sample_index']:.1f},{r['t_s']:.6f}" if w else
                       f"{r['crank_angle_deg']:.3f},{r['direction']},{r['R34_N']:.6g},,")
    if plot is not None:
        plt, fig, ax = _figure(1)
        deg = np.degrees(th)
        ax[0].plot(deg, f.moment_A, label="M_A = AB × R34")
        ax[0].axhline(0.0, color="k", lw=0.6)
        _mark_impacts(ax[0], [r["crank_angle_deg"] for r in rows])
        ax[0].set_ylabel("moment about A (N·m)")
        ax[0].set_xlabel("crank angle θ2 (deg)")
        ax[0].grid(True, alpha=0.3)
        ax[0].legend(loc="best", fontsize=8)
        fig.suptitle(f"Predicted impacts at {speed:g} rpm: {len(rows)} per revolution")
        fig.tight_layout()
        _save(fig, plot)
        plt.close(fig)


@model_app.command("spring-optimise")
def spring_optimise_cmd(speed: str = SpeedOpt, seed: int = typer.Option(0, "--seed", help="Optimiser seed."),
                        param: Optional[list[str]] = ParamOpt, params_file: Optional[Path] = FileOpt,
                        coupler: str = CouplerOpt,
                        optimise_k_s0: bool = typer.Option(False, "--optimise-k-s0",
                                                           help="Also optimise stiffness k and free length s0."),
                        sign: str = typer.Option("either", "--sign",
                                                 help="Sign M_A must keep: either, negative (thesis), positive."),
                        margin: float = typer.Option(0.1, "--margin-Nm", help="Required min |M_A| (N·m)."),
                        json_out: bool = JsonOpt, plot: Optional[Path] = PlotOpt, force: bool = ForceOpt) -> None:
    """Optimise the spring attachment (min peak |T2| with M_A one-signed) and compare with the thesis cases."""
    check_plot(plot, force)
    speed = _check_speed(speed)
    signs = {"either": None, "negative": -1, "positive": 1}
    if sign not in signs:
        raise UsageError(f"--sign must be either, negative or positive, not {sign!r}")
    mech = build_mechanism(coupler, param, params_file, None)
    base_spring = mech.spring
    opt = optimise_spring(mech, speed, optimise_k_s0=optimise_k_s0, seed=seed, sign=signs[sign], margin_Nm=margin)
    k = base_spring.k if base_spring else SPRING_STIFFNESS_N_PER_M
    s0 = base_spring.s0 if base_spring else SPRING_FREE_LENGTH_M
    cases = {
        "no_spring": evaluate_spring(mech, None, speed),
        "mid_links": evaluate_spring(mech, mid_link_spring(mech, k, s0), speed),
        "thesis_optimum": evaluate_spring(mech, THESIS_OPTIMUM_SPRING, speed),
        "optimum": evaluate_spring(mech, opt.spring, speed),
    }
    if json_out:
        typer.echo(json.dumps({"mechanism": _mech_summary(mech.with_params(spring=None), speed),
                               "optimum": {"b3_m": opt.spring.b3, "b4_m": opt.spring.b4, "k_N_m": opt.spring.k,
                                           "s0_m": opt.spring.s0, "max_abs_input_torque_Nm": opt.max_abs_T2_Nm,
                                           "moment_A_sign": opt.moment_A_sign, "feasible": opt.feasible,
                                           "margin_Nm": opt.margin_Nm, "nfev": opt.nfev, "seed": seed},
                               "cases": cases}))
    else:
        typer.echo(f"optimum at {speed:g} rpm: b3={opt.spring.b3:.4f} m, b4={opt.spring.b4:.4f} m, "
                   f"k={opt.spring.k:.4g} N/m, s0={opt.spring.s0:.4g} m (M_A sign {opt.moment_A_sign:+d}, "
                   f"{opt.nfev} evaluations)")
        typer.echo("case,b3_m,b4_m,k_N_m,s0_m,max_abs_input_torque_Nm,moment_A_min_Nm,moment_A_max_Nm,"
                   "moment_A_sign_changes_deg")
        for name, c in cases.items():
            s = c["spring"]
            sp = ",,,," if s is None else f"{s['b3_m']:.4f},{s['b4_m']:.4f},{s['k_N_m']:.4g},{s['s0_m']:.4g},"
            ch = " ".join(f"{v:.1f}" for v in c["moment_A_sign_changes_deg"])
            typer.echo(f"{name},{sp}{c['max_abs_input_torque_Nm']:.4f},{c['moment_A_min_Nm']:.4f},"
                       f"{c['moment_A_max_Nm']:.4f},{ch}")
    if plot is not None:
        plt, fig, ax = _figure(2)
        th = crank_grid(0.4)
        deg = np.degrees(th)
        from labrig.analysis.model.kinetostatics import kinetostatics
        labels = {"no_spring": None, "mid_links": mid_link_spring(mech, k, s0),
                  "thesis_optimum": THESIS_OPTIMUM_SPRING, "optimum": opt.spring}
        # widest first, each case its own dash: a curve drawn over an equal one leaves the one beneath visible
        styles = ({"lw": 4.0, "alpha": 0.45, "ls": "-"}, {"lw": 2.2, "ls": "--"}, {"lw": 1.6, "ls": "-."},
                  {"lw": 1.0, "ls": ":"})
        for (name, sp), style in zip(labels.items(), styles):
            f = kinetostatics(mech.with_params(spring=sp), th, rpm_to_rad_s(speed))
            ax[0].plot(deg, f.T2, label=name.replace("_", " "), **style)
            ax[1].plot(deg, f.moment_A, label=name.replace("_", " "), **style)
        ax[0].set_ylabel("drive torque T2 (N·m)")
        ax[1].set_ylabel("M_A (N·m)")
        ax[1].axhline(0.0, color="k", lw=0.6)
        ax[1].set_xlabel("crank angle θ2 (deg)")
        _finish(fig, ax, f"Spring cases at {speed:g} rpm", plot)


class _RunProgress:
    """"running 3/36: run, ETA 6 s" on stderr for each sweep of an identification (``sweep``'s ``progress``)."""

    def __init__(self, enabled: Optional[bool], where: str):
        self.enabled, self.where, self.line, self.computed = enabled, where, None, 0

    def __call__(self, done: int, total: int) -> None:
        from labrig.progress import ItemProgress

        if done == 0:
            self.close()
            self.line = ItemProgress("run", total, self.enabled)
        else:
            self.computed += 1
        if done < total:
            self.line(self.where)

    def close(self) -> None:
        if self.line is not None and self.line.enabled:
            self.line.stream.write("\r\x1b[K")  # the sweep's line goes: the next sweep or the table follows
            self.line.stream.flush()
        self.line = None


@model_app.command("identify")
def identify_cmd(cache: Path = typer.Option(Path(".labrig-identify-cache"), "--cache", metavar="DIR",
                                            help="Folder of the run cache (runs already in it are not run again)."),
                 workers: Optional[int] = typer.Option(None, "--workers", metavar="N", help="Local processes (default: all cores)."),
                 scheduler: Optional[str] = typer.Option(
                     None, "--scheduler", metavar="ADDRESS", help="Run on the Dask cluster whose scheduler is at ADDRESS "
                     "(tcp://HOST:PORT; needs labrig[cluster], and labrig on the workers)."),
                 connect_timeout: float = typer.Option(5.0, "--connect-timeout", metavar="SECONDS",
                                                       help="Seconds to wait for the scheduler to answer."),
                 json_file: Optional[Path] = typer.Option(None, "--json", metavar="FILE", help="Also write the result as JSON."),
                 progress: Optional[bool] = typer.Option(None, "--progress/--no-progress",
                                                         help="Progress on stderr [on when stderr is a terminal]."),
                 force: bool = ForceOpt) -> None:
    """Fit the rig's unknowns to every thesis point (docs/model.md §D9): best candidates, residuals, sensitivities."""
    from labrig.analysis.model.identify import (RunCache, as_json, identify_two_stage, report, sensitivities,
                                                sensitivity_lines, sweep_executor)
    from labrig import log
    from labrig.cli_options import new_output

    if workers is not None and workers < 1:
        raise UsageError(f"--workers must be 1 or more, not {workers}")
    if json_file is not None:
        new_output(json_file, force=force, option="--json")
    if cache.exists() and not cache.is_dir():
        raise UsageError(f"--cache {cache} is a file; give a folder for the run cache")
    if not connect_timeout > 0:
        raise UsageError(f"--connect-timeout must be a positive number of seconds, not {connect_timeout}")
    where = f"on {scheduler}" if scheduler else "on this machine"
    if scheduler is not None and log.verbosity < 1:  # its failures are our one line; -v shows distributed's log
        logging.getLogger("distributed").setLevel(logging.CRITICAL)
    line = _RunProgress(progress, where)
    try:
        with sweep_executor(workers, scheduler, connect_timeout) as executor:
            runs = RunCache(cache)
            evals = identify_two_stage(runs, workers, executor, progress=line)
            sens = sensitivities(evals[0], runs, workers, executor=executor, progress=line)
    finally:
        line.close()
    typer.echo(report(evals, top=10))
    for text in sensitivity_lines(sens):
        typer.echo(text)
    typer.echo(f"{line.computed} run(s) computed {where}, the others read from {cache}", err=True)
    if json_file is not None:
        json_file.write_text(json.dumps(as_json(evals, sens), indent=1))


__all__ = ["model_app", "build_mechanism"]
