"""``formation run``: scenarios co-simulated one after the other, each line printed as it
finishes, the report indexing every scenario of the output folder."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

from cosim_core import interrupt
from cosim_core.errors import FormationError, RunInterrupted, ScenarioError, SystemDescriptionError
from orchestrator.cli.output import emit
from orchestrator.report.figures import in_order
from orchestrator.run.profile import headline


class Progress:
    """Progress on stderr: a one-line bar on a terminal (or with --progress); elsewhere a line
    every ``every`` seconds, so a log shows a long run is alive; nothing with -q."""

    def __init__(self, label: str, bar: bool, lines: bool = True, every: float = 10.0):
        self.label, self.bar, self.lines = label, bar, lines
        self.t0, self.last, self.last_line, self.every = time.perf_counter(), -1, time.perf_counter(), every

    def __call__(self, k: int, n: int):
        pct = int(100 * k / max(n, 1))
        now = time.perf_counter()
        if self.bar:
            if pct == self.last:
                return
            self.last = pct
            sys.stderr.write(f"\r{self.label:<22} [{'#' * (pct // 4):<25}] {pct:3d}% {now - self.t0:6.1f} s")
            if k >= n:
                sys.stderr.write("\n")
            sys.stderr.flush()
        elif self.lines and now - self.last_line >= self.every and k < n:
            self.last_line = now
            print(f"{self.label}: {pct}% ({k} of {n} steps, {now - self.t0:.0f} s)", file=sys.stderr, flush=True)


def scenario_paths(names):
    from orchestrator.model.scenario import resolve, shipped_scenarios

    if names == ["all"]:
        return shipped_scenarios()
    return [resolve(n) for n in names]


def parse_set(items) -> tuple:
    """``--set COMPONENT.PARAMETER=VALUE``: (name, value), the value a number, true or false, or
    text; the component is found in each scenario's system (the longest name that fits)."""
    out = []
    for item in items or ():
        name, eq, text = item.partition("=")
        if not eq or "." not in name.strip(".") or not text:
            raise ScenarioError(f"--set {item!r}: expected COMPONENT.PARAMETER=VALUE (e.g. f1.ctrl.gain.k1=4)")
        low = text.strip().lower()
        if low in ("true", "false"):
            value = low == "true"
        else:
            try:
                value = int(text) if text.strip().lstrip("+-").isdigit() else float(text)
            except ValueError:
                value = text
        out.append((name.strip(), value))
    return tuple(out)


def with_flags(sc, given: dict, sets: tuple):
    """The scenario with the command line's [run] flags and --set values; a flag that does not
    fit is the flag's error, not the scenario file's."""
    try:
        return sc.replace(run=given or None, overrides=tuple(sc.overrides) + tuple(sets))
    except ScenarioError as exc:
        flags = " ".join(f"--{k} {v:g}" if isinstance(v, float) else f"--{k} {v}" for k, v in given.items())
        text = str(exc)
        for prefix in (f"{sc.path}: ", f"{sc.path}:"):
            text = text.removeprefix(prefix)
        raise ScenarioError(f"{flags}: {text} (scenario {sc.name})") from None


def check_out(out: Path) -> None:
    """The output folder is writable, before anything is simulated; the folders this check
    creates are removed again (bad input later leaves nothing behind)."""
    created = []
    try:
        for d in reversed([out, *out.parents]):
            if not d.exists():
                d.mkdir()
                created.append(d)
        probe = out / f".write-probe-{id(out)}"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise FormationError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    finally:
        for d in reversed(created):
            try:
                d.rmdir()
            except OSError:
                pass


def _line(sc, oc, out: Path, status: int) -> tuple[str, int]:
    """The line of one run and the command's exit status so far."""
    exc = oc.error
    if exc is None:
        return f"{sc.name}: ok in {oc.result.wall_time:.1f} s; {_outcome(oc)}", status
    kept = f"results up to then in {out / sc.name}"
    if isinstance(exc, RunInterrupted):
        return f"{sc.name}: {exc}; {kept}", interrupt.exit_status(exc)
    return f"{sc.name}: FAILED: {exc} ({kept})", status or 1


def cmd_run(args) -> int:
    from orchestrator.model.scenario import load_scenario
    from orchestrator.run.runner import ensure_fmus

    scenarios = [load_scenario(p) for p in scenario_paths(args.scenarios)]
    given = {k: v for k, v in (("start", args.start), ("stop", args.stop), ("step", args.step),
                               ("format", args.format), ("realtime", args.realtime)) if v is not None}
    sets = parse_set(args.set)
    scenarios = [with_flags(sc, given, sets) if (given or sets) else sc for sc in scenarios]
    out = Path(args.out)
    check_out(out)
    # this project's FMUs are built only for what uses them (a system file brings its own)
    fmu_dir = ensure_fmus(args.fmus, args.fmi) if any(sc.system is None for sc in scenarios) else args.fmus
    scenarios, live = live_server(args, scenarios)
    try:
        return _run_each(args, scenarios, out, fmu_dir, [live] if live else [])
    finally:
        if live is not None:
            live.close()


def live_server(args, scenarios):
    """The scenarios and the Foxglove server of ``--live`` (None without it); a live run is
    paced to the wall clock (``--realtime``, default 1) and runs in one process."""
    if args.live is None:
        return scenarios, None
    from orchestrator.run.live import LiveServer

    for sc in scenarios:
        if sc.run.processes > 1:
            raise ScenarioError(f"--live: {sc.name} runs in {sc.run.processes} processes; a live run is served "
                                f"from one (leave out --live, or [run] processes = 1)")
    scenarios = [sc if sc.run.realtime else sc.replace(run={"realtime": 1.0}) for sc in scenarios]
    live = LiveServer(args.live, " ".join(sc.name for sc in scenarios), wait=args.live_wait)
    print(f"live: {live.url} (Foxglove: Open connection, Foxglove WebSocket, this URL)", flush=True,
          file=sys.stderr if args.json else sys.stdout)
    return scenarios, live


def _run_each(args, scenarios, out: Path, fmu_dir, observers) -> int:
    from orchestrator.report.figures import write_report
    from orchestrator.report.style import use as figure_style
    from orchestrator.run.runner import run

    ran, status, done = [], 0, []
    bar = not args.quiet and (args.progress or sys.stderr.isatty())
    for sc in scenarios:
        try:
            oc = run(sc, out / sc.name, fmu_dir, progress=Progress(sc.name, bar, not args.quiet),
                     portable=args.portable, make_figures=not args.no_figures, observers=observers, style=args.style)
        except (ScenarioError, SystemDescriptionError):
            raise  # bad input: one line, exit 2
        except RunInterrupted as exc:  # before anything was computed
            oc, line, status = None, f"{sc.name}: {exc}", interrupt.exit_status(exc)
        except FormationError as exc:  # nothing computed (the results could not be written)
            oc, line, status = None, f"{sc.name}: FAILED: {exc}", status or 1
        else:
            line, status = _line(sc, oc, out, status)
        if args.json:
            done.append(_entry(sc, oc, line, out))
        elif not args.quiet or status:
            print(line, flush=True)
        if oc is not None and oc.summary is not None:
            ran.append(sc.name)
        if status > 1:  # interrupted: the report of what was computed, then stop
            break
    if ran:
        with interrupt.guard():  # a second Ctrl-C does not cut the report short
            summaries, figs = folder_summaries(out)
            with figure_style(args.style):
                report = write_report(summaries, out, figs)
        if not args.quiet and not args.json:
            print(f"report: {report}", flush=True)
    if args.json:
        emit(args, {"scenarios": done, "report": str(out / "report.md") if ran else None, "exit": status}, "")
    return status


def _entry(sc, oc, line: str, out: Path) -> dict:
    """A scenario's outcome for ``--json``: its status, folder, wall time, alarms, error."""
    s = (oc.summary if oc is not None else None) or {}
    robots = s.get("robots", {})
    return {"scenario": sc.name, "status": s.get("status", "error"), "folder": str(out / sc.name),
            "wall_time_s": oc.result.wall_time if oc is not None else None, "line": line,
            "alarms": {r: i.get("alarm_time") for r, i in robots.items() if i.get("alarm_time") is not None},
            "aux_alarms": {r: i["aux_alarm_time"] for r, i in robots.items() if i.get("aux_alarm_time") is not None},
            "error": None if oc is None or oc.error is None else str(oc.error)}


def folder_summaries(out: Path):
    """Every scenario of the output folder (a rerun of one scenario keeps the others in the
    report): its summary and figures, in name order."""
    summaries, figs = [], {}
    for d in sorted(p for p in out.iterdir() if p.is_dir() and (p / "summary.json").is_file()):
        try:
            s = json.loads((d / "summary.json").read_text())
        except (OSError, ValueError):
            continue
        summaries.append(s)
        figs[s.get("scenario", d.name)] = in_order((d / "figures").glob("*.png")) if (d / "figures").is_dir() else []
    return summaries, figs


def _outcome(oc) -> str:
    text = headline(oc.summary, oc.result)
    ended = oc.result.stats.get("ended_by")
    if ended:
        text += f"; ended at t={ended['time']:.6g} s at the request of '{ended['component']}'"
    return text
