"""The ``labrig`` command line: a thin layer over the library API.

Errors are one line on stderr naming the problem and what to do; exit code 2 for bad usage or
input, 1 for runtime failures; ``--debug`` (anywhere on the line) shows the traceback instead.
``--quiet``/``-q`` and ``--verbose``/``-v`` (anywhere on the line, for every command) set how much labrig
tells on stderr (see :mod:`labrig.log`).
"""
from __future__ import annotations

import os
import sys
import traceback
from pathlib import Path
from typing import Any, List, Optional

import typer
from typer.core import TyperGroup

from labrig import __version__
from labrig._json import dumps
from labrig.errors import LabrigError, UsageError
from labrig.cli_options import (CONDITION_FLAGS, clearance_option, conditions_from_options, coupler_option, force_option,
                                new_output, speed_option)
from labrig.log import configure as configure_logging
from labrig.progress import ProgressLine, prepare_message
from labrig.rig import NOMINAL_CONDITIONS, check_number

#: longest ``simulate-device --duration`` (s): a year
MAX_SERVE_S = 365 * 86400.0


def _readable_metavars(command) -> None:
    """Options without a metavar of their own show their name (``--duration DURATION``), not ``<float>``;
    for ``command`` and every command under it."""
    for param in getattr(command, "params", ()):
        if getattr(param, "metavar", "") is None and not getattr(param, "is_flag", False) and param.name:
            param.metavar = param.name.upper()
        if hasattr(param, "display_type_rich") and getattr(param, "param_type_name", "") == "argument":
            param.display_type_rich = lambda ctx: None  # "FILE", not "FILE <path>": the help says what it is
    for sub in getattr(command, "commands", {}).values():
        _readable_metavars(sub)


def _built(name: str, mount) -> Any:
    """The click command ``name`` as the root app would build it (``mount(parent)`` adds it to a parent app)."""
    parent = typer.Typer(rich_markup_mode=None, pretty_exceptions_enable=False)
    parent.command("_")(lambda: None)  # two entries: typer builds a group, not a lone command
    mount(parent)
    return typer.main.get_command(parent).commands[name]


def _load_replay():
    from labrig.replay import replay_command

    return _built("replay", lambda parent: parent.command("replay")(replay_command))


def _load_model():
    from labrig.cli_model import model_app

    model_app.command("simulate")(model_simulate)
    return _built("model", lambda parent: parent.add_typer(model_app, name="model"))


#: sub-commands whose modules import the compiled model and the simulator (~1 s): loaded when named, so that
#: every other command (and the first line of `labrig demo`) starts at once; (loader, help line)
LAZY_COMMANDS = {
    "replay": (_load_replay, "Replay a recorded session: as a device on a pty (--pty), or re-acquired into a new session (--to)."),
    "model": (_load_model, "Mechanism model: kinematics, forces, impacts, spring optimisation, simulation."),
}


class LabrigGroup(TyperGroup):
    """Typer group that turns every error into one line and the right exit code."""

    def list_commands(self, ctx):  # noqa: D102
        return list(super().list_commands(ctx)) + [n for n in LAZY_COMMANDS if n not in self.commands]

    def get_command(self, ctx, name):  # noqa: D102
        if name in LAZY_COMMANDS and name not in self.commands:
            loader, short = LAZY_COMMANDS[name]
            command = loader()
            command.name = name
            command.help = command.help or short
            command.short_help = short
            _readable_metavars(command)
            self.commands[name] = command
        return super().get_command(ctx, name)

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True, **extra):  # noqa: D102
        args = list(sys.argv[1:] if args is None else args)
        debug = "--debug" in args or os.environ.get("LABRIG_DEBUG") == "1"
        head, sep, tail = (args[: args.index("--")], ["--"], args[args.index("--") + 1:]) if "--" in args else (args, [], [])
        level = 1 if any(a in ("--verbose", "-v") for a in head) else -1 if any(a in ("--quiet", "-q") for a in head) else 0
        args = [a for a in head if a not in ("--debug", "--verbose", "-v", "--quiet", "-q")] + sep + tail
        configure_logging(level)
        _readable_metavars(self)
        try:
            rv = super().main(args=args, prog_name="labrig", complete_var=complete_var,
                              standalone_mode=False, **extra)
        except typer.Exit as exc:
            sys.exit(exc.exit_code)
        except typer.Abort:
            typer.echo("labrig: aborted", err=True)
            sys.exit(130)
        except typer.TyperException as exc:  # bad usage: unknown option, bad value, missing argument
            if type(exc).__name__ == "NoArgsIsHelpError" and getattr(exc, "ctx", None) is not None:
                typer.echo(exc.ctx.get_help())  # bare `labrig` (or `labrig model`): its help, not an error
                sys.exit(0)
            if debug:
                traceback.print_exc()
            ctx = getattr(exc, "ctx", None)
            command = ctx.command_path if ctx is not None else "labrig"
            message = " ".join(exc.format_message().split())
            typer.echo(f"labrig: error: {message} (see `{command} --help`)", err=True)
            sys.exit(getattr(exc, "exit_code", 2))
        except LabrigError as exc:
            if debug:
                traceback.print_exc()
            typer.echo(f"labrig: error: {exc}", err=True)
            sys.exit(exc.exit_code)
        except KeyboardInterrupt:
            typer.echo("labrig: interrupted", err=True)
            sys.exit(130)
        except OSError as exc:  # the system refused (disk, permissions, a vanished folder): a runtime fault
            if debug:
                traceback.print_exc()
            where = f"{exc.filename}: " if getattr(exc, "filename", None) else ""
            typer.echo(f"labrig: error: {where}{exc.strerror or exc}; check the path, its permissions and free space",
                       err=True)
            sys.exit(1)
        except Exception as exc:  # noqa: BLE001 - a bug: still one line, but say how to get the traceback
            if debug:
                traceback.print_exc()
            else:
                typer.echo(f"labrig: internal error: {type(exc).__name__}: {exc} (rerun with --debug and report it)", err=True)
            sys.exit(1)
        sys.exit(rv if isinstance(rv, int) else 0)


app = typer.Typer(cls=LabrigGroup, no_args_is_help=True, add_completion=True,
                  help="labrig — acquisition, analysis and mechanism model for the four-bar clearance-joint rig.",
                  pretty_exceptions_enable=False, rich_markup_mode=None)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"labrig {__version__}")
        raise typer.Exit()


@app.callback()
def _root(version: bool = typer.Option(False, "--version", callback=_version, is_eager=True, help="Print the version."),
          debug: bool = typer.Option(False, "--debug", help="Show tracebacks on errors."),
          verbose: bool = typer.Option(False, "--verbose", "-v", help="Tell more on stderr (any command, anywhere on the line)."),
          quiet: bool = typer.Option(False, "--quiet", "-q", help="Only warnings and errors on stderr (any command).")) -> None:
    """labrig — record, analyse and model the four-bar clearance-joint rig."""


def _echo_json(data: Any) -> None:
    typer.echo(dumps(data, indent=2, sort_keys=False))


# --- acquisition ------------------------------------------------------------------------------
@app.command()
def acquire(
    port: Optional[List[str]] = typer.Option(None, "--port", help="Serial port or URL (repeat for several streams): /dev/ttyUSB0, socket://host:port, rfc2217://..., sim://rig?..."),
    simulate: bool = typer.Option(False, "--simulate", help="Record from the built-in simulated rig (default when neither --port nor the config's [[streams]] name a port)."),
    speed: Optional[str] = speed_option(),
    clearance: Optional[str] = clearance_option(),
    coupler: Optional[str] = coupler_option(),
    duration: Optional[float] = typer.Option(None, "--duration", help="Seconds to record [1.0]."),
    samples: Optional[int] = typer.Option(None, "--samples", help="Number of samples to record (instead of --duration)."),
    output: Optional[Path] = typer.Option(None, "--output", "-o", help="Session file [sessions/<time>_<conditions>.h5]."),
    force: bool = force_option(),
    config: Optional[Path] = typer.Option(None, "--config", help="Rig configuration TOML."),
    operator: Optional[str] = typer.Option(None, "--operator", help="Who ran the rig."),
    notes: Optional[str] = typer.Option(None, "--notes", help="Free text stored with the session."),
    seed: int = typer.Option(1, "--seed", help="Simulator noise seed."),
    fast: bool = typer.Option(False, "--fast", help="Simulator only: run as fast as possible (rate=max) instead of real time."),
    progress: Optional[bool] = typer.Option(None, "--progress/--no-progress", help="Live progress line [on when stderr is a terminal]."),
    watchdog: Optional[float] = typer.Option(None, "--watchdog", help="Seconds without valid data from a port that end the recording, the session closed interrupted [5]."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON."),
    live: bool = typer.Option(False, "--live", help="Show the recording in a live view on a local web page (URL printed)."),
    live_port: int = typer.Option(0, "--live-port", help="Port of the live view on 127.0.0.1 (0: a free one)."),
) -> None:
    """Record a session from the rig (or the simulated rig) into an HDF5 file.

    Without --speed/--clearance/--coupler (here or in --config) the simulated rig plays the nominal
    conditions; a real port records them as unknown, with a warning (`labrig annotate` corrects them).
    """
    from labrig.acquisition import WATCHDOG_S, acquire as run_acquire
    from labrig.config import load_config

    if port and simulate:
        raise UsageError("give either --port or --simulate, not both")
    if output is not None:
        new_output(output, force=force, session=True)
    cfg = load_config(config)
    # the conditions, built once: the config's, overridden by the options (each message names its option)
    cfg = cfg.with_conditions(where=CONDITION_FLAGS, speed_rpm=speed, clearance_mm=clearance, coupler=coupler)
    bar = ProgressLine(progress)
    if simulate or (not port and not cfg.streams) or any(str(p).startswith("sim://") for p in port or ()):
        bar.stage(prepare_message())

    def record(monitor=None, progress=bar):
        return run_acquire(port or None, simulate=simulate, duration_s=duration,
                           n_samples=samples, output=output, config=cfg, operator=operator, notes=notes, seed=seed,
                           rate="max" if fast else "real", progress=progress, monitor=monitor,
                           watchdog_s=WATCHDOG_S if watchdog is None else watchdog)

    try:
        if live:
            from labrig.live import record_live
            from labrig.live.run import chain

            result = record_live(lambda src: record(src, chain(bar, src.progress)), port=live_port,
                                 title="acquisition" + (f" to {output}" if output else ""))
        else:
            result = record()
    finally:
        bar.close()
    if as_json:
        _echo_json(result.summary())
    else:
        typer.echo(result.describe())
        for w in result.warnings:
            typer.echo(f"warning: {w}", err=True)
    if result.status != "complete":
        raise typer.Exit(1)


@app.command()
def info(file: Path = typer.Argument(..., help="Session file."),
         as_json: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
    """Describe a session (also while it is being recorded)."""
    from labrig.analysis.session_meta import KIND_LABELS, session_kind
    from labrig.session import open_session

    with open_session(file) as session:
        data = session.info()
    if as_json:
        _echo_json(data)
        return
    cond = {k: _shown(v) for k, v in (data.get("conditions") or {}).items()}
    typer.echo(f"{file}")
    typer.echo(f"  format      {data['format']} v{data['format_version']}   status {data['status']}"
               f"{' — ' + data['status_reason'] if data.get('status_reason') else ''}")
    typer.echo(f"  kind        {KIND_LABELS[session_kind(data)]}")
    typer.echo(f"  conditions  {cond.get('speed_rpm')} rpm, clearance {cond.get('clearance_mm')} mm, coupler {cond.get('coupler')}")
    typer.echo(f"  created     {data.get('created_utc') or 'not recorded'}   operator {data.get('operator') or 'not given'}")
    if data.get("notes"):
        typer.echo(f"  notes       {data['notes']}")
    typer.echo(f"  samples     {data['n_samples']} x {data['sample_period_s'] * 1e3:.3f} ms = {data['duration_s']:.3f} s")
    typer.echo("  channels    " + ", ".join(f"{k} [{v['units']}]" for k, v in data["channels"].items()))
    typer.echo(f"  gaps        {len(data['gaps'])}" + (f"  first {data['gaps'][:3]}" if data["gaps"] else ""))
    for name, count in data.get("events", {}).items():
        typer.echo(f"  events      {name}: {count}")


@app.command()
def view(file: Path = typer.Argument(..., help="Session file, being recorded by another process or finished."),
         live_port: int = typer.Option(0, "--live-port", help="Port of the live view on 127.0.0.1 (0: a free one)."),
         window: float = typer.Option(10.0, "--window", help="Seconds of every channel shown.")) -> None:
    """Show a session in a live view on a local web page (URL printed) until Ctrl-C: while another process records it (SWMR), or its last seconds."""
    from labrig.live import view_session

    if not window > 0:
        raise UsageError(f"--window must be positive seconds, got {window}")
    view_session(file, port=live_port, window_s=window)


@app.command()
def recover(file: Path = typer.Argument(..., help="Session file whose writer died (its .journal must be beside it).")) -> None:
    """Rebuild a complete session from its journal after a crash or power loss."""
    from labrig.session import journal_path, recover as run_recover

    if not journal_path(file).exists():  # nothing to recover from: the input's fault (exit 2)
        raise UsageError(f"{file}: no journal {journal_path(file).name} beside it, nothing to recover; "
                         f"`labrig info {file}` shows the session as it is")
    summary = run_recover(file)
    lost = (f"; {summary['lost_samples']} samples could not be restored ({summary['damaged_records']} damaged "
            f"journal record(s), {summary['damaged_bytes']} bytes, skipped)" if summary.get("damaged_records") else "")
    typer.echo(f"{summary.get('path', file)}: recovered {summary.get('n_samples')} samples, status "
               f"{summary.get('status')}{lost}")


@app.command()
def annotate(file: Path = typer.Argument(..., help="Session file (finished: no .lock or .journal beside it)."),
             speed: Optional[str] = speed_option(), clearance: Optional[str] = clearance_option(),
             coupler: Optional[str] = coupler_option(),
             operator: Optional[str] = typer.Option(None, "--operator", help="Who ran the rig."),
             notes: Optional[str] = typer.Option(None, "--notes", help="Free text stored with the session."),
             as_json: bool = typer.Option(False, "--json", help="Print the changes as JSON.")) -> None:
    """Correct a session's conditions, operator or notes (attributes only; the change and its time are kept in the file)."""
    from labrig.session import annotate_session

    if all(v is None for v in (speed, clearance, coupler, operator, notes)):
        raise UsageError("nothing to change: give --speed, --clearance, --coupler, --operator or --notes")
    changes = annotate_session(file, conditions={"speed_rpm": speed, "clearance_mm": clearance, "coupler": coupler},
                               where=CONDITION_FLAGS, operator=operator, notes=notes)
    if as_json:
        _echo_json({"path": str(file), "changes": changes})
        return
    if not changes:
        typer.echo(f"{file}: unchanged (the values given are the recorded ones)")
    for key, (before, after) in changes.items():
        typer.echo(f"{file}: {key} {_shown(before)} -> {_shown(after)}")


def _shown(value: Any) -> str:
    return "unknown" if value is None else str(value)


@app.command()
def ports(as_json: bool = typer.Option(False, "--json", help="Print JSON.")) -> None:
    """List serial ports, and the simulator URL scheme."""
    from serial.tools import list_ports

    found = [{"port": p.device, "description": p.description, "hwid": p.hwid} for p in list_ports.comports()]
    sim = {"port": "sim://rig?speed=277&clearance=1.0&coupler=steel-5mm&seed=1",
           "description": "labrig simulated rig DAQ (options: speed, clearance, coupler, seed, rate=real|max, noise, "
                          "corrupt, drop, stall_after, stall, disconnect_after, frame)"}
    if as_json:
        _echo_json({"ports": found, "simulator": sim})
        return
    if not found:
        typer.echo("no serial ports found")
    for p in found:
        typer.echo(f"{p['port']:24s} {p['description']}  [{p['hwid']}]")
    typer.echo(f"{sim['port']}  {sim['description']}")


@app.command("simulate-device")
def simulate_device(
    speed: str = speed_option(NOMINAL_CONDITIONS.speed_rpm),
    clearance: str = clearance_option(NOMINAL_CONDITIONS.clearance_mm),
    coupler: str = coupler_option(NOMINAL_CONDITIONS.coupler),
    seed: int = typer.Option(1, "--seed"),
    url: Optional[str] = typer.Option(None, "--url", help="Full sim:// URL with any simulator option (overrides the above)."),
    duration: Optional[float] = typer.Option(None, "--duration", help="Stop serving after this many seconds."),
) -> None:
    """Serve a simulated rig DAQ on a pseudo-terminal; prints the tty path on the first line."""
    from labrig.drivers.ptysim import serve_pty
    from labrig.drivers.simulator import RigSignals, SimConfig

    if duration is not None:
        check_number(duration, "duration", 0.0, MAX_SERVE_S, lo_open=True, unit="s", where="--duration")
    if url:
        cfg = SimConfig.from_url(url)
    else:
        cfg = SimConfig(conditions=conditions_from_options(speed_rpm=speed, clearance_mm=clearance, coupler=coupler),
                        seed=check_number(seed, "seed", 0, 2**63 - 1, integer=True, where="--seed"))

    RigSignals(cfg).cycle  # build the model before announcing, so the device answers at once  # noqa: B018

    def announce(tty: str) -> None:  # the path alone on stdout's first line (scripts read it), the hint on stderr
        typer.echo(tty)
        sys.stdout.flush()
        typer.echo(f"simulated rig DAQ on {tty}; record from it in another terminal with "
                   f"`labrig acquire --port {tty} --duration 3` (Ctrl-C here stops the device)", err=True)

    serve_pty(cfg, duration_s=duration, announce=announce)


def model_simulate(
    speed: str = speed_option(NOMINAL_CONDITIONS.speed_rpm),
    clearance: str = clearance_option(NOMINAL_CONDITIONS.clearance_mm),
    coupler: str = coupler_option(NOMINAL_CONDITIONS.coupler),
    duration: float = typer.Option(1.0, "--duration", help="Simulated seconds."),
    output: Optional[Path] = typer.Option(None, "--output", "-o", help="Model session file [sessions/model_<conditions>.h5]."),
    force: bool = force_option(),
    as_json: bool = typer.Option(False, "--json", help="Print the summary as JSON."),
) -> None:
    """Simulate the clearance-joint model and write it as a session (analyse and overlay it like a recording)."""
    from labrig.model_session import simulate_model_session

    conditions = conditions_from_options(speed_rpm=speed, clearance_mm=clearance, coupler=coupler)
    output = new_output(output or Path("sessions") / f"model_{conditions.label()}.h5", force=force, session=True)
    summary = simulate_model_session(output, conditions, duration_s=duration, echo=None if as_json else typer.echo)
    if as_json:
        _echo_json(summary)


@app.command()
def export(file: Path = typer.Argument(..., help="Session file."),
           csv: Optional[Path] = typer.Option(None, "--csv", help="CSV (or .tsv) file to write (physical units, units in the header)."),
           mat: Optional[Path] = typer.Option(None, "--mat", help="MATLAB .mat file to write (scipy.io.savemat, format 5)."),
           parquet: Optional[Path] = typer.Option(None, "--parquet", help="Parquet file to write (needs pyarrow: the 'parquet' extra)."),
           channel: Optional[List[str]] = typer.Option(None, "--channel", help="Only these channels (repeatable)."),
           force: bool = force_option()) -> None:
    """Export a session in physical units (t_s, one column per channel, strain in microstrain)."""
    from labrig.export import export_csv, export_mat, export_parquet
    from labrig.session import recording_warning

    targets = [(t, opt, fn) for t, opt, fn in ((csv, "--csv", export_csv), (mat, "--mat", export_mat),
                                               (parquet, "--parquet", export_parquet)) if t]
    if not targets:
        raise UsageError("give a target: --csv OUT.csv, --mat OUT.mat or --parquet OUT.parquet")
    for target, opt, _ in targets:
        new_output(target, force=force, option=opt, replaced=True)  # written aside, renamed at the end
    warning = recording_warning(file)
    if warning:
        typer.echo(f"warning: {warning}", err=True)
    for target, _, fn in targets:
        rows = fn(file, target, channels=channel, force=force)
        typer.echo(f"{target}: {rows} rows")


@app.command("import")
def import_(file: Path = typer.Argument(..., help="CSV/TSV, TDMS, MATLAB .mat or WAV file."),
            map_: Optional[List[str]] = typer.Option(None, "--map", metavar="CHANNEL=COLUMN", help="CHANNEL=COLUMN[:UNIT[*FACTOR][+OFFSET]], repeatable: accel=CH1:g, tach=CH2:rpm, strain_bridge=3:mV, index=CH4 (crank index pulse), digital=COLUMN. Channels: accel, tach, current, strain_bridge, strain, digital, index."),
            output: Optional[Path] = typer.Option(None, "--output", "-o", help="Session file to write [FILE with .h5]."),
            rate: Optional[float] = typer.Option(None, "--rate", help="Sample rate, Hz (instead of the file's time column or rate)."),
            time: Optional[str] = typer.Option(None, "--time", help="The time column / variable (s, or the unit in its header)."),
            speed: Optional[str] = speed_option(),
            clearance: Optional[str] = clearance_option(),
            coupler: Optional[str] = coupler_option(),
            config: Optional[Path] = typer.Option(None, "--config", help="rig.toml: its [calibration.<channel>] tables (bridge constants) and [rig] conditions."),
            fmt: Optional[str] = typer.Option(None, "--format", metavar="FORMAT", help="csv | tdms | mat | wav [from the suffix]."),
            index_threshold: Optional[float] = typer.Option(None, "--index-threshold", help="Level of the index pulse above which it is high [half way]."),
            operator: str = typer.Option("", "--operator", help="Who made the recording."),
            notes: str = typer.Option("", "--notes", help="Free text stored with the session."),
            force: bool = force_option(),
            as_json: bool = typer.Option(False, "--json", help="Print the result as JSON.")) -> None:
    """Import a recording (CSV/TSV, TDMS, MAT, WAV) into a session that every analysis command reads."""
    from labrig.config import load_config
    from labrig.importers import import_file, summary_line

    # the conditions the config or the options state; the rest unknown (or what the file records)
    cfg = load_config(config).with_conditions(where=CONDITION_FLAGS, speed_rpm=speed, clearance_mm=clearance,
                                              coupler=coupler)
    output = output or file.with_suffix(".h5")
    if output.resolve() == file.resolve():
        raise UsageError(f"--output {output} is the file to import; choose another session file name")
    new_output(output, force=force, session=True, replaced=True)  # written aside, renamed at the end
    summary = import_file(file, output, map_ or (), fmt=fmt, time_column=time, rate_hz=rate,
                          conditions=cfg.recorded_conditions.as_dict(), calibration=cfg.calibration,
                          operator=operator or cfg.operator, notes=notes or cfg.notes, force=force,
                          index_threshold=index_threshold)
    if as_json:
        _echo_json(summary)
    else:
        typer.echo(summary_line(summary))


def _mount_subapps() -> None:
    from labrig.cli_analyze import analyze_app, report_command

    app.add_typer(analyze_app, name="analyze", help="Analyse sessions: impacts, strain, measured-vs-model overlays, campaign comparison.")
    app.command("report")(report_command)
    # `replay` and `model` are loaded when named (LAZY_COMMANDS)


_mount_subapps()


@app.command()
def demo(
    output_dir: Path = typer.Option(Path("labrig-demo"), "--output-dir", help="Where the session, figures and report go."),
    duration: float = typer.Option(1.0, "--duration", help="Seconds to record."),
    fast: bool = typer.Option(False, "--fast", help="Do not pace the simulator at real time."),
    progress: Optional[bool] = typer.Option(None, "--progress/--no-progress", help="Progress on stderr [on when stderr is a terminal]."),
    force: bool = typer.Option(False, "--force", help="Write into a folder that holds files the demo did not make."),
) -> None:
    """The main job on built-in defaults: a simulated acquisition followed by its analysis summary."""
    from labrig.demo import run_demo

    run_demo(output_dir, duration_s=duration, fast=fast, echo=typer.echo, progress=progress, force=force)


@app.command()
def reproduce(
    output: Path = typer.Option(Path("labrig-reproduce"), "--output", help="Folder of the report, sessions and run cache."),
    quick: bool = typer.Option(False, "--quick", help="The documented subset (steel-5mm and steel-1.5mm, 0 and 1 mm, 1 s)."),
    force: bool = typer.Option(False, "--force", help="Overwrite a report already in the folder (cached runs are reused)."),
    workers: Optional[int] = typer.Option(None, "--workers", help="Processes (default: all local cores)."),
    update_docs: Optional[Path] = typer.Option(None, "--update-docs", help="Also write the table into this file's generated block (docs/model.md)."),
) -> None:
    """The thesis' campaign, simulated, recorded, analysed and held against every number of its text."""
    from labrig import log
    from labrig.reproduce import reproduce as run
    from labrig.reproduce_report import check_docs, markdown_table, update_docs as write_docs

    if update_docs is not None:
        check_docs(update_docs)  # before any work
    rep = run(output, quick=quick, force=force, workers=workers, progress=log.verbosity >= 0)
    s = rep.summary()
    typer.echo(f"{len(rep.points)} thesis numbers: model {s['model']['within']} within ±30 %, sessions "
               f"{s['session']['within']} ({rep.computed} runs computed, {rep.cached} cached); report {rep.files['html']}")
    if update_docs is not None:
        write_docs(update_docs, markdown_table(rep.points))


def main() -> None:
    """Console-script entry point.

    After the command has finished (files closed, journals synced), leave without the interpreter's
    garbage-collecting teardown: h5py objects collected after a disk-full error can crash HDF5 there
    (a segfault instead of our exit code).
    """
    try:
        app()
        code = 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


if __name__ == "__main__":
    main()
