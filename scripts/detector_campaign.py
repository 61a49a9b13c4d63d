"""The shipped detector campaign (orchestrator/campaigns/detectors.toml) on Dask, and what it
supports: wall time, attack-free hours per noise level, and per residual, noise level and
detector the AUC, the detection probability and median delay at the design threshold, the
false-alarm rate with its one-sided 95 % bound, and the magnitude below which detection is no
longer certain (probability < 0.9).

    python scripts/detector_campaign.py --out out/detectors            # local cluster, 2 workers
    python scripts/detector_campaign.py --out DIR --scheduler tcp://host:8786
    python scripts/detector_campaign.py --out DIR --campaign FILE      # another campaign file

A rerun with the same --out continues where it stopped (Ctrl-C safe)."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def f(x, fmt: str) -> str:
    return "-" if x is None else format(x, fmt)


def _dashboard(link) -> None:
    if link:  # bokeh (the campaign extra) draws it
        print(f"dashboard: {link}", file=sys.stderr, flush=True)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", required=True, help="campaign folder")
    ap.add_argument("--campaign", default="detectors", help="campaign file or shipped name (default detectors)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--scheduler", help="address of a running Dask scheduler")
    ap.add_argument("--fmus", help="folder of built FMUs")
    args = ap.parse_args(argv)
    from cosim_core.errors import FormationError
    from orchestrator.campaign.execute import run_campaign
    from orchestrator.campaign.plan import load_campaign
    from orchestrator.campaign.report import write_report
    from orchestrator.cli.campaign import dashboard

    try:
        c = load_campaign(args.campaign)
        t0 = time.monotonic()
        totals = run_campaign(c, args.out, workers=args.workers, scheduler=args.scheduler, fmu_dir=args.fmus,
                              on_client=lambda client: _dashboard(dashboard(client)))
        wall = time.monotonic() - t0
        write_report(Path(args.out))
    except FormationError as exc:
        print(f"detector_campaign: {exc}", file=sys.stderr)
        return 2
    rep = json.loads((Path(args.out) / "report.json").read_text())
    print(f"{c.name}: {totals['runs']} runs + {len(c.calibration_runs)} calibration runs, {totals['ran_now']} run now "
          f"in {wall:.0f} s on {args.scheduler or f'{args.workers} local workers'}; {totals['failed_now']} failed")
    hours = {}
    for e in rep["kinds"]["obs"]:
        hours[e["noise"]] = e["hours"]
    print("attack-free robot-hours per noise level: " + ", ".join(f"{lv:g}: {h:.2f} h" for lv, h in hours.items()))
    print(f"{'residual':8} {'noise':>5} {'detector':8} {'AUC':>6} {'Pd':>6} {'delay':>6} {'FA':>4} {'FA/h':>7} "
          f"{'95%/h':>7} {'ok':>3} {'Pd>=0.9 from':>12} {'Pd<0.9 at':>9}")
    for kind, cells in rep["kinds"].items():
        for e in cells:
            print(f"{kind:8} {e['noise']:5g} {e['detector']:8} {f(e['auc'], '6.3f')} {f(e['pd'], '6.3f')} "
                  f"{f(e['median_delay'], '6.3f')} {e['false_alarms']:4d} {f(e['fa_per_hour'], '7.3f')} "
                  f"{e['fa_upper95']:7.3f} {'yes' if e['supported'] else 'no':>3} "
                  f"{f(e['certain_from_magnitude'], '12g')} {f(e['below_certain_at'], '9g')}")
    print("claims: " + rep["claims"]["line"])
    return 0 if totals["failed_now"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
