"""``formation serve``: components served to a remote master (a transport's serving side)."""

from __future__ import annotations

import json
import sys
import threading
from pathlib import Path

from cosim_core.errors import ScenarioError
from orchestrator.cli.output import emit


def _served_component(name: str, what: str, fmu_dir):
    """A component to serve: a model name of this project, an .fmu file, or
    ``python:module:Class`` (a Python object with the component interface)."""
    from cosim_core.component import LocalFMU
    from cosim_core.errors import ScenarioError
    from fmus.build import MODELS
    from orchestrator.run.runner import ensure_fmus

    if what.startswith("python:"):
        import importlib

        try:
            _, module, cls = what.split(":")
            return getattr(importlib.import_module(module), cls)(name)
        except (ValueError, ImportError, AttributeError) as exc:
            raise ScenarioError(f"serve: cannot load {what!r} ({exc})") from None
    if what in MODELS:
        return LocalFMU(name, ensure_fmus(fmu_dir) / f"{what}.fmu")
    if Path(what).suffix == ".fmu":
        return LocalFMU(name, what)
    raise ScenarioError(f"serve: {what!r} is neither a model ({', '.join(MODELS)}), an .fmu file nor "
                        f"python:module:Class")


def cmd_serve(args) -> int:
    import signal

    hosts, plans = {}, {}
    sc = None
    if args.scenario:
        from orchestrator.model.scenario import load_scenario, resolve

        sc = load_scenario(resolve(args.scenario))
    for item in args.instances:
        name, sep, what = item.partition("=")
        if not sep or not name or not what:
            raise ScenarioError(f"serve: expected INSTANCE=MODEL_OR_FMU, got {item!r}")
        hosts[name] = _served_component(name, what, args.fmus)
        if sc is not None:
            from orchestrator.run.runner import component_plan

            plans[name] = component_plan(sc, args.fmus, name)
    from cosim_core.checks import number
    from cosim_core.transports import get

    number(args.rate, "serve --rate", 0.0, 1e5, lo_open=True)
    transport = get(args.transport, "serve")
    if transport.serve is None:
        raise ScenarioError(f"serve: transport {transport.name!r} has no serving side")
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *a: stop.set())
    server = transport.serve(hosts, args, plans)
    emit(args, {"event": "ready", "transport": transport.name, "instances": list(hosts)}, "ready")
    try:
        while not stop.wait(0.2):
            pass
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
        for name, counts in (server.stats() if hasattr(server, "stats") else {}).items():  # traffic, bad messages
            if args.json:
                emit(args, {"event": "served", "instance": name, "counts": counts}, "")
            else:
                print(f"served {name}: {json.dumps(counts)}", file=sys.stderr, flush=True)
    return 0



def add_command(sub, serving: bool, fmus_help: str) -> None:
    """``serve``: the command that runs on the other end of a link (its transports' options
    only when it is the command: loading them imports their stacks)."""
    sv = sub.add_parser("serve", help="serve components to a remote master (a transport's serving side)")
    from cosim_core.transports import available

    servable = {n: t for n, t in available().items() if t.serve is not None} if serving else {}
    tr = sv.add_mutually_exclusive_group(required=True)
    for n in servable:
        tr.add_argument(f"--{n}", dest="transport", action="store_const", const=n, help=f"serve over {n}")
    sv.add_argument("instances", nargs="+", metavar="INSTANCE=MODEL_OR_FMU",
                    help="e.g. leader.ctrl=LeaderController, f1.aux=path/AuxDetector.fmu, x=python:mod:Class")
    sv.add_argument("--free-running", action="store_true", help="run on the server's clock instead of lockstep")
    sv.add_argument("--rate", type=float, default=100.0, help="free-running rate [Hz]")
    sv.add_argument("--fmus", help=fmus_help)
    sv.add_argument("--scenario", help="take the served components' parameters (and, with --signals used, "
                                       "their signals) from this scenario")
    sv.add_argument("--signals", choices=["all", "used"], default="all",
                    help="every Real input/output of the FMU, or those the scenario's system uses")
    for n, t in servable.items():
        if t.add_arguments is not None:
            t.add_arguments(sv.add_argument_group(f"{n} options"))
    sv.set_defaults(func=cmd_serve)
