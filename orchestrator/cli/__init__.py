"""``formation``: the project's command line.

    formation run SCENARIO... --out DIR     co-simulate scenarios (names, .toml, .ssp/.ssd, or 'all')
    formation list                          the shipped scenarios and campaigns
    formation info FILE                     an FMU's, a system's or a scenario's variables and parameters
    formation export SCENARIO --out F.ssp   the scenario's system as SSP (.ssp or .ssd)
    formation validate FILE...              check scenario (.toml) or system (.ssp/.ssd) files
    formation build-fmus --out DIR [--fmi 3] build every FMU (FMI 2.0 or 3.0), reproducibly
    formation serve --zenoh INSTANCE=MODEL  serve components to a remote master (bridges)
    formation dbc SCENARIO COMPONENT --out F.dbc   the CAN layout of a component
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from pathlib import Path

from cosim_core import interrupt
from cosim_core.errors import FormationError, RunInterrupted, ScenarioError
from orchestrator.cli.output import emit

logger = logging.getLogger(__name__)


def cmd_list(args) -> int:
    from orchestrator.campaign.plan import CAMPAIGN_DIR, load_campaign
    from orchestrator.model.scenario import load_scenario, shipped_scenarios

    scenarios = [load_scenario(p) for p in shipped_scenarios()]
    campaigns = [(p, load_campaign(p)) for p in sorted(CAMPAIGN_DIR.glob("*.toml"))]
    text = ["scenarios (formation run NAME):", *(f"  {sc.name:<22} {sc.title}" for sc in scenarios),
            "campaigns (formation campaign NAME):",
            *(f"  {p.stem:<22} {len(c.runs)} runs + {len(c.calibration_runs)} calibration runs on {c.base.name}"
              for p, c in campaigns)]
    emit(args, {"scenarios": [{"name": sc.name, "title": sc.title, "file": str(sc.path)} for sc in scenarios],
                "campaigns": [{"name": p.stem, "runs": len(c.runs), "calibration_runs": len(c.calibration_runs),
                               "base": c.base.name, "file": str(p)} for p, c in campaigns]}, "\n".join(text))
    return 0



def cmd_export(args) -> int:
    from cosim_core.ssp import write_ssp
    from orchestrator.model.scenario import load_scenario, resolve
    from orchestrator.run.runner import ensure_fmus, scenario_system

    sc = load_scenario(resolve(args.scenario))
    system, _ = scenario_system(sc, ensure_fmus(args.fmus), args.portable)
    path = write_ssp(system, args.out, {"start": sc.run.start, "stop": sc.run.stop, "step": sc.run.step})
    emit(args, {"path": str(path), "components": len(system.components), "connections": len(system.connections)},
         f"wrote {path} ({len(system.components)} components, {len(system.connections)} connections)")
    return 0


def cmd_validate(args) -> int:
    from cosim_core.component import describe_fmu
    from cosim_core.ssp import read_ssp
    from cosim_core.system import check
    from orchestrator.model.scenario import SYSTEM_SUFFIXES, load_scenario, resolve
    from orchestrator.run.paths import listing
    from orchestrator.run.runner import ensure_fmus, scenario_system

    bad, report = 0, []
    for f in args.files:  # every file is checked; each bad one gets its line
        try:
            p = resolve(f)
            if p.suffix.lower() == ".fmu":
                _validate_fmu(p)
            if _is_campaign(p):  # a campaign file: checked as `formation campaign` reads it
                report.append(_validate_campaign(f, p, args))
                continue
            sc = load_scenario(p)
            if p.suffix.lower() in SYSTEM_SUFFIXES:
                system, _ = read_ssp(p)
            else:
                system, _ = scenario_system(sc, ensure_fmus(args.fmus) if sc.system is None else None)
            variables = {n: describe_fmu(s.source)[1] for n, s in system.components.items() if not s.remote}
            if set(variables) == set(system.components):
                check(system, variables)
            writes = listing(sc, system, args.out)  # what a run would write (formation run --out OUT)
        except FormationError as exc:
            if not args.json:
                print(f"formation: error: {exc}", file=sys.stderr)
            report.append({"file": f, "ok": False, "error": str(exc)})
            bad += 1
            continue
        ignored = system.annotations.get("ignored_parameters")
        note = f"; parameter values for no variable, ignored as SSP says: {', '.join(ignored)}" if ignored else ""
        report.append({"file": f, "ok": True, "components": len(system.components),
                       "connections": len(system.connections), "ignored_parameters": list(ignored or []),
                       "writes": [{"path": path, "what": what} for path, what in writes]})
        if not args.json:
            print(f"{f}: ok ({len(system.components)} components, {len(system.connections)} connections){note}")
            print("\n".join(f"  writes {path} ({what})" for path, what in writes))
    if args.json:
        emit(args, {"files": report, "ok": not bad}, "")
    return 2 if bad else 0


def _is_campaign(path) -> bool:
    """A .toml file with a [campaign] table (unreadable ones are the scenario reader's to refuse)."""
    import tomllib

    if path.suffix.lower() != ".toml" or not path.is_file():
        return False
    try:
        return isinstance(tomllib.loads(path.read_text("utf-8")).get("campaign"), dict)
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError):
        return False


def _validate_campaign(f: str, path, args) -> dict:
    from orchestrator.campaign.plan import load_campaign

    c = load_campaign(path)
    if not args.json:
        print(f"{f}: ok (campaign {c.name}: {len(c.runs)} runs and {len(c.calibration_runs)} calibration runs of "
              f"scenario {c.base.name}; formation campaign {f} runs it)")
    return {"file": f, "ok": True, "campaign": c.name, "runs": len(c.runs), "calibration_runs": len(c.calibration_runs)}


def _validate_fmu(path) -> None:
    """An FMU checked by fmpy's validation of its model description (as ``fmpy validate``)."""
    from fmpy.validation import validate_fmu

    problems = validate_fmu(str(path))
    if problems:
        raise ScenarioError(f"{path}: {len(problems)} problem(s) in its model description: {problems[0]}")


def cmd_build(args) -> int:
    from fmus.build import build_fmus, core_hash

    versions = FMI_CHOICES[args.fmi]
    out, lines = {}, []
    for fmi in versions:  # both: DIR/fmi2 and DIR/fmi3
        folder = Path(args.out) / f"fmi{fmi}" if len(versions) > 1 else Path(args.out)
        paths = build_fmus(folder, record_env=args.record_env, fmi=fmi)
        out[f"fmi{fmi}"] = {"fmus": {m: str(p) for m, p in paths.items()}, "core": core_hash(fmi)}
        lines += [*(f"{m}: {p}" for m, p in paths.items()), f"core {core_hash(fmi)} (FMI {fmi}.0)"]
    emit(args, out[f"fmi{versions[0]}"] if len(versions) == 1 else out, "\n".join(lines))
    return 0


class _App:
    """The application's services for the commands a transport package adds
    (:class:`cosim_core.transports.Command`)."""

    emit = staticmethod(emit)  # (args, obj, text): the command's report, text or --json

    @staticmethod
    def system(scenario: str, fmus):
        """(scenario, its system, the FMU folder) for a scenario name or file."""
        from orchestrator.model.scenario import load_scenario, resolve
        from orchestrator.run.runner import ensure_fmus, scenario_system

        sc = load_scenario(resolve(scenario))
        fmu_dir = ensure_fmus(fmus) if sc.system is None else fmus
        return sc, scenario_system(sc, fmu_dir)[0], fmu_dir

    @staticmethod
    def signals(sc, fmu_dir, component: str):
        from orchestrator.run.runner import component_plan

        return component_plan(sc, fmu_dir, component)


def _add_transport_commands(sub) -> None:
    from cosim_core.transports import commands

    for cmd in commands():
        p = sub.add_parser(cmd.name, help=cmd.help)
        cmd.add_arguments(p)
        p.set_defaults(func=lambda args, cmd=cmd: cmd.run(args, _App))


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        v = version("formation-cosim")
    except PackageNotFoundError:
        v = "not installed"
    from fmus.build import core_hash

    return f"formation {v} (FMU core {core_hash()})"


def cmd_run(args) -> int:
    from orchestrator.cli.run import cmd_run as run

    return run(args)


def build_parser(argv=None) -> argparse.ArgumentParser:
    """The command line; the transports are loaded only for ``serve`` (their options)."""
    serving = "serve" in (sys.argv[1:] if argv is None else argv)
    ap = argparse.ArgumentParser(prog="formation", description=__doc__.split("\n")[0], parents=[_logging(True)])
    ap.add_argument("--version", action="version", version=_version())
    sub = _Sub(ap.add_subparsers(dest="command", required=True))
    _add_run_command(sub)
    s = sub.add_parser("list", help="list the shipped scenarios and campaigns")
    s.set_defaults(func=cmd_list)
    from orchestrator.cli.info import add_command as add_info

    add_info(sub, FMUS_HELP)
    e = sub.add_parser("export", help="write a scenario's system as SSP")
    e.add_argument("scenario", help="a scenario name or .toml file")
    e.add_argument("--out", required=True, help="a .ssp package, or an .ssd (its FMUs copied to resources/ beside it)")
    e.add_argument("--fmus", help=FMUS_HELP)
    e.add_argument("--portable", action="store_true", default=None,
                   help="export in portable mode, for masters that do not resolve direct feedthrough")
    e.set_defaults(func=cmd_export)
    v = sub.add_parser("validate", help="check scenario, system or FMU files")
    v.add_argument("files", nargs="+", help="scenario names or .toml files, .ssp/.ssd systems, .fmu files")
    v.add_argument("--fmus", help=FMUS_HELP)
    v.add_argument("--ssp-path", action="append", metavar="DIR", help=SSP_PATH_HELP)
    v.add_argument("--out", default="out", help="list the files a run with this --out would write (default: out)")
    v.set_defaults(func=cmd_validate)
    b = sub.add_parser("build-fmus", help="build all FMUs into a folder")
    b.add_argument("--out", required=True, metavar="DIR", help="the folder the six FMUs are written to")
    b.add_argument("--record-env", action="store_true",
                   help="record this Python environment's paths in each FMU (resources/python_env.json), so a "
                        "C host on this machine finds numpy without FORMATION_PYTHON_ENV; the FMUs then differ "
                        "between machines")
    b.add_argument("--fmi", choices=sorted(FMI_CHOICES), default="2",
                   help="FMI 2.0 (pythonfmu, the default), FMI 3.0 (pythonfmu3), or both (into DIR/fmi2 and DIR/fmi3)")
    b.set_defaults(func=cmd_build)
    from orchestrator.cli.serve import add_command as add_serve

    add_serve(sub, serving, FMUS_HELP)
    _add_transport_commands(sub)
    from orchestrator.cli.campaign import add_commands

    add_commands(sub)
    return ap


def _add_run_command(sub) -> None:
    """``run``: its arguments."""
    r = sub.add_parser("run", help="co-simulate scenarios and write results, figures and a report")
    r.add_argument("scenarios", nargs="+",
                   help="scenario names, .toml scenario files, .ssp/.ssd system files, .fmu files (run alone with "
                        "their default experiment, as fmpy simulate does), or 'all'")
    r.add_argument("--out", default="out", help="output folder (default: out)")
    r.add_argument("--fmus", help=FMUS_HELP)
    r.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                   help="without --fmus: run the FMI 2.0 FMUs (the default) or the FMI 3.0 ones, built into the cache "
                        "on first use")
    r.add_argument("--progress", action="store_true", help="show the progress bar even when not on a terminal")
    r.add_argument("--portable", action="store_true", default=None,
                   help="portable mode: no output depends on an input (docs/tutorial/another-tool.md)")
    r.add_argument("--start", type=float, help="start time [s] of every scenario (its [run] start)")
    r.add_argument("--stop", type=float, help="stop time [s] of every scenario (its [run] stop)")
    r.add_argument("--step", type=float, help="communication step [s] of every scenario (its [run] step)")
    r.add_argument("--set", action="append", metavar="COMPONENT.PARAMETER=VALUE",
                   help="a parameter of a component, e.g. f1.ctrl.gain.k1=4 (repeatable)")
    from orchestrator.model.scenario import FORMATS

    r.add_argument("--format", choices=FORMATS, help="results.csv (default), results.parquet (a table) or "
                                                     "results.mcap (for Foxglove and MCAP readers)")
    r.add_argument("--realtime", type=float, metavar="FACTOR",
                   help="pace every step to the wall clock, FACTOR times real time (its [run] realtime)")
    r.add_argument("--live", nargs="?", const="127.0.0.1:8765", metavar="HOST:PORT",
                   help="serve the run to Foxglove as it goes (a WebSocket server, default 127.0.0.1:8765; paced "
                        "at --realtime, default 1)")
    r.add_argument("--live-wait", type=float, metavar="SECONDS",
                   help="with --live: wait up to SECONDS for a client to subscribe before the first step")
    r.add_argument("--style", choices=("screen", "paper"), default="screen",
                   help="the figures: screen (the report's, titled) or paper (a journal column: 3.5 in wide, 8 pt, "
                        "no title, PDF too)")
    r.add_argument("-q", "--quiet", action="store_true", help="print only failures")
    r.add_argument("--no-figures", action="store_true",
                   help="write results, summary and report without figures (a short run's wall time is then "
                        "its simulation's)")
    r.add_argument("--ssp-path", action="append", metavar="DIR", help=SSP_PATH_HELP)
    r.set_defaults(func=cmd_run)


SSP_PATH_HELP = "a folder outside the package an SSP may also name files in (repeatable)"
FMI_CHOICES = {"2": (2,), "3": (3,), "both": (2, 3)}
FMUS_HELP = "folder of built FMUs (default: this version's, built into a cache on first use)"
LOG_LEVELS = ("debug", "info", "warning", "error")


def _logging(top: bool) -> argparse.ArgumentParser:
    """-v, --log-level, --log-file: accepted before the command and after it (a command's copy
    keeps what was given before it unless it is given again)."""
    p = argparse.ArgumentParser(add_help=False)
    default = {} if top else {"default": argparse.SUPPRESS}
    p.add_argument("-v", "--verbose", action="store_true", help="log this project's debug messages (--log-level debug)",
                   **({"default": False} if top else default))
    p.add_argument("--log-level", choices=LOG_LEVELS, help="how much this project logs (default: warning)",
                   **({"default": None} if top else default))
    p.add_argument("--log-file", metavar="FILE", help="log to FILE as well as to the terminal",
                   **({"default": None} if top else default))
    return p


class _Sub:
    """The subcommands, each with the logging options (see :func:`_logging`) and ``--json``."""

    def __init__(self, sub):
        self.sub, self.common = sub, _logging(False)
        self.common.add_argument("--json", action="store_true",
                                 help="print what the command reports as one JSON object (a server: one per event)")

    def add_parser(self, name, **kw):
        return self.sub.add_parser(name, parents=[self.common, *kw.pop("parents", [])], **kw)


def _configure_logging(args) -> None:
    level = logging.DEBUG if args.verbose else getattr(logging, (args.log_level or "warning").upper())
    handlers = [logging.StreamHandler()]
    if args.log_file:
        try:
            handlers.append(logging.FileHandler(args.log_file))
        except OSError as exc:
            raise ScenarioError(f"--log-file {args.log_file}: cannot write there ({exc.strerror or exc})") from None
    logging.basicConfig(level=logging.WARNING, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
                        if args.log_file else "%(levelname)s %(name)s: %(message)s", handlers=handlers, force=True)
    for name in ("orchestrator", "cosim_core", "bridges", "fmus", "formation_law", "formation_cosim"):
        logging.getLogger(name).setLevel(level)  # this project's loggers, not matplotlib's


def main(argv=None) -> int:
    args = build_parser(argv).parse_args(argv)
    if getattr(args, "ssp_path", None):
        from cosim_core.ssp_read import SEARCH_ENV

        os.environ[SEARCH_ENV] = os.pathsep.join([*args.ssp_path, *filter(None, [os.environ.get(SEARCH_ENV)])])
    if threading.current_thread() is threading.main_thread():
        interrupt.install()  # SIGTERM like Ctrl-C: what was computed is written (exit 143 / 130)
    try:
        _configure_logging(args)
        return args.func(args)
    except RunInterrupted as exc:
        print(f"formation: {exc}", file=sys.stderr)
        return interrupt.exit_status(exc)
    except KeyboardInterrupt:
        print("formation: stopped by the user", file=sys.stderr)
        return 130
    except FormationError as exc:
        print(f"formation: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # `formation info --json | head`: the reader stopped reading; nothing more to say
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())  # the interpreter's last flush must not fail again
        return 141  # as a shell reports a writer stopped by SIGPIPE


if __name__ == "__main__":
    sys.exit(main())
