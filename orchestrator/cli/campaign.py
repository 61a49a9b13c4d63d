"""``formation campaign`` and ``formation campaign-report`` (orchestrator.campaign.execute,
orchestrator.campaign.report)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from cosim_core.errors import FormationError, RunInterrupted
from orchestrator.cli.output import emit


def _need_extras():
    import importlib.util

    missing = [m for m in ("distributed", "pyarrow") if importlib.util.find_spec(m) is None]
    if missing:
        raise FormationError(f"campaigns need {' and '.join(missing)}: pip install 'formation-cosim[campaign]'")


def cmd_campaign(args) -> int:
    _need_extras()
    from orchestrator.campaign.execute import finished, run_campaign
    from orchestrator.campaign.plan import load_campaign

    c = load_campaign(args.file)
    out = Path(args.out)
    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / ".write-probe"
        probe.write_text("")
        probe.unlink()
    except OSError as exc:
        raise FormationError(f"--out {out}: cannot write there ({exc.strerror or exc})") from None
    if args.workers < 1:
        raise FormationError(f"--workers {args.workers}: at least 1")
    if args.scheduler and args.scheduler_file:
        raise FormationError("--scheduler and --scheduler-file: give one")
    def on_client(client):
        link = dashboard(client)
        if link and not args.quiet:
            print(f"dashboard: {link}", file=sys.stderr, flush=True)

    try:
        totals = run_campaign(c, out, workers=args.workers, scheduler=args.scheduler, fmu_dir=args.fmus,
                              retry_failed=args.retry_failed, progress=not args.quiet,
                              scheduler_file=args.scheduler_file, connect_timeout=args.connect_timeout,
                              on_client=on_client)
    except (KeyboardInterrupt, RunInterrupted):
        print(f"\nformation campaign: interrupted; {len(finished(out))} of {len(c.runs)} runs are in {out}/table "
              "(run the same command again to run only the others)", file=sys.stderr)
        raise
    line = (f"{c.name}: {totals['in_table']} of {totals['runs']} runs in {out}/table; {totals['ran_now']} ran now "
            f"({totals['failed_now']} failed) in {totals['wall_time_s']:.1f} s"
            + (f", {totals['rescored_now']} rescored" if totals["rescored_now"] else ""))
    report = {} if args.no_report else _report(out)
    emit(args, {**totals, **report}, "\n".join([line, *(f"{k}: {v}" for k, v in report.items())]))
    return 0 if totals["failed_now"] == 0 else 1


def dashboard(client) -> str | None:
    """The link to the cluster's dashboard (None without bokeh, which draws it)."""
    import importlib.util

    if client is None or importlib.util.find_spec("bokeh") is None:
        return None
    try:
        return client.dashboard_link
    except Exception:  # a scheduler without its dashboard
        return None


def _report(out: Path) -> dict:
    """The campaign report written: its path and the line of its claims."""
    from orchestrator.campaign.report import write_report

    path = write_report(out)
    claims = json.loads((out / "report.json").read_text())["claims"]
    return {"report": str(path), "claims": claims["line"]}


def cmd_campaign_report(args) -> int:
    _need_extras()
    d = Path(args.dir)
    if not (d / "table").is_dir() or not (d / "calibration" / "table").is_dir():
        raise FormationError(f"{args.dir}: not a campaign folder (no table/ or calibration/table/)")
    report = _report(d)
    emit(args, report, "\n".join(f"{k}: {v}" for k, v in report.items()))
    return 0


def add_commands(sub) -> None:
    c = sub.add_parser("campaign", help="run a campaign of scenarios on Dask and score the detectors")
    c.add_argument("file", help="a shipped campaign (formation list shows them) or a campaign file (TOML)")
    c.add_argument("--out", required=True, help="campaign folder (table, series, report); a rerun continues it")
    c.add_argument("--workers", type=int, default=2, help="worker processes of the local cluster (default 2)")
    c.add_argument("--scheduler", help="address of an existing Dask scheduler (e.g. tcp://10.0.0.5:8786)")
    c.add_argument("--scheduler-file", metavar="FILE",
                   help="the file an existing scheduler wrote (dask scheduler --scheduler-file FILE)")
    c.add_argument("--connect-timeout", type=float, default=10.0, metavar="S",
                   help="seconds an existing scheduler has to answer (default 10)")
    c.add_argument("--fmus", help="folder of built FMUs, shared by every worker (default: built here into a cache; "
                                  "on a cluster, a folder every worker reads, or each worker builds its own)")
    c.add_argument("--retry-failed", action="store_true", help="run the failed runs of the table again")
    c.add_argument("--no-report", action="store_true", help="skip the report at the end")
    c.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    c.set_defaults(func=cmd_campaign)
    r = sub.add_parser("campaign-report", help="score a campaign folder again and write its report")
    r.add_argument("dir", help="a campaign folder (the --out of formation campaign)")
    r.set_defaults(func=cmd_campaign_report)
