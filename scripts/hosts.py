"""The shipped scenarios in third-party masters against this one (issue: interop).

    python scripts/hosts.py                      # all seven, portable mode, every installed host
    python scripts/hosts.py --standard           # ... and the standard export too
    python scripts/hosts.py attack_free --hosts ecos --stop 30
    python scripts/hosts.py paper2_covert1 --hosts omsimulator --stop 100 --standard --fmucheck

Hosts: libcosim, ecos, fmpy's SSP runner, an FMU container, and OMSimulator where it is
installed (on PATH or FORMATION_OMSIMULATOR). ``--fmucheck``: the FMI Compliance Checker
(``fmuCheck``, on PATH or FORMATION_FMUCHECK) on each of the six FMUs, 0-150 s at 10 ms.

For each scenario and host: the residual and auxiliary alarm times per robot, the largest
difference from this master's alarm times in steps, the largest pose difference per robot and
whether the run is bit-identical to this master's. Exit 1 if, in portable mode, an alarm time
differs by more than one step or attack_free raises an alarm.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fmus.build import MODELS  # noqa: E402
from orchestrator.model.scenario import shipped_scenarios  # noqa: E402
from orchestrator.run.hostcheck import compare  # noqa: E402
from orchestrator.run.runner import ensure_fmus  # noqa: E402
from orchestrator.run.thirdparty import HOSTS, installed_hosts, run_fmucheck  # noqa: E402


def _fmt(alarms: dict) -> str:
    return " ".join(f"{r}:{t:.2f}" for r, t in alarms.items() if t is not None) or "-"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scenarios", nargs="*", help="default: the seven shipped scenarios")
    ap.add_argument("--hosts", nargs="+", default=installed_hosts(), choices=HOSTS, help="default: every installed")
    ap.add_argument("--standard", action="store_true", help="also the standard (non-portable) export")
    ap.add_argument("--stop", type=float, help="stop time (default: the scenario's)")
    ap.add_argument("--fmus")
    ap.add_argument("--fmucheck", action="store_true", help="also the FMI Compliance Checker on the six FMUs")
    args = ap.parse_args(argv)
    names = args.scenarios or [p.stem for p in shipped_scenarios()]
    fmu_dir = ensure_fmus(args.fmus)
    bad = 0
    print(f"{'scenario':20} {'mode':9} {'host':11} {'alarms':28} {'aux alarms':28} {'steps':>5} "
          f"{'max |pose diff| per robot [m]':40} {'identical':9} {'wall':>6}")
    for name in names:
        for portable in ([True, False] if args.standard else [True]):
            for r in compare(name, args.hosts, fmu_dir, portable, args.stop):
                apart = r.steps_apart()
                diffs = " ".join(f"{k}:{v:.2e}" for k, v in r.pose_diff.items())
                print(f"{name:20} {'portable' if portable else 'standard':9} {r.host:11} {_fmt(r.alarms):28} "
                      f"{_fmt(r.aux_alarms):28} {apart if apart < 10**9 else 'MISS':>5} {diffs:40} "
                      f"{'yes' if r.identical() else 'no':9} {r.wall:6.1f}", flush=True)
                if portable and (apart > 1 or (name == "attack_free" and any(
                        t is not None for t in (*r.alarms.values(), *r.aux_alarms.values())))):
                    bad += 1
    print(f"portable mode: {'all agree within one step' if not bad else f'{bad} run(s) disagree'}")
    if args.fmucheck:
        bad += _fmucheck(fmu_dir)
    return 1 if bad else 0


def _fmucheck(fmu_dir) -> int:
    """fmuCheck on each FMU, 0-150 s at 10 ms: one line each; the number that did not pass."""
    failed = 0
    for model in MODELS:
        t0 = time.perf_counter()
        r = run_fmucheck(fmu_dir / f"{model}.fmu", 150.0, 0.01)
        ok = r["exit"] == 0 and r["finished"] and r["warnings"] == 0 and r["errors"] == 0 and r["fmu_reported"] == 0
        failed += not ok
        print(f"fmuCheck {model:20} exit {r['exit']} FMU reported {r['fmu_reported']} warning(s)/error(s); checker "
              f"{r['warnings']} warning(s), {r['errors']} error(s); reached 150 s: {r['finished']} "
              f"{time.perf_counter() - t0:6.1f} s {'ok' if ok else 'FAILED: ' + r['log'][-300:]}", flush=True)
    return failed


if __name__ == "__main__":
    sys.exit(main())
