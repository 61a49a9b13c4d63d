"""The ``formation`` commands of this package's transports, registered as entry points
(``formation_cosim.commands``): ``dbc`` (the CAN layout of a component), ``can-gateway`` (a
CAN channel of this machine joined to Zenoh) and ``keygen`` (a key file for the Zenoh links).
Only the standard library and the core are imported here: python-can, cantools and Zenoh are
imported when a command runs."""

from __future__ import annotations

import importlib.util
from pathlib import Path

from cosim_core.errors import FormationError, ScenarioError
from cosim_core.transports import Command


def _require(extra: str, *modules: str) -> None:
    missing = [m for m in modules if importlib.util.find_spec(m) is None]
    if missing:
        raise FormationError(f"this command needs {', '.join(missing)}: pip install 'formation-cosim[{extra}]'")


def _dbc_arguments(d) -> None:
    d.add_argument("scenario", help="a shipped scenario's name or a .toml file")
    d.add_argument("component", help="e.g. f1.ctrl")
    d.add_argument("--out", required=True, help="a .dbc file, or .arxml (AUTOSAR 4, through canmatrix)")
    d.add_argument("--signals", choices=["all", "used"], default="all",
                   help="every Real input/output of the FMU, or those the scenario's system uses")
    d.add_argument("--base-id", default="0x100", help="first CAN id of the component's block of 0x80")
    d.add_argument("--rate", type=float, help="free-running node rate [Hz]: the data frames' cycle time")
    d.add_argument("--fmus", help="folder of built FMUs (default: a cache built on first use)")


def _dbc(args, app) -> int:
    _require("can", "can", "cantools")
    from bridges.can import layout_for, write_dbc
    from bridges.options import can_base_id
    from cosim_core.component import describe_fmu

    sc, system, fmu_dir = app.system(args.scenario, args.fmus)
    if args.component not in system.components:
        raise ScenarioError(f"dbc: no component named {args.component!r} (components: {', '.join(system.components)})")
    _, variables = describe_fmu(system.components[args.component].source)
    base_id = can_base_id(args.base_id, "dbc --base-id", ScenarioError)
    if args.signals == "used":
        _, ins, outs = app.signals(sc, fmu_dir, args.component)
        layout = layout_for(variables, base_id, ins, outs)
    else:
        layout = layout_for(variables, base_id)
    cycle = None if args.rate is None else max(1, int(round(1000.0 / args.rate)))
    if str(args.out).endswith(".arxml"):  # through canmatrix, completed (bridges/can/dbc.py)
        import tempfile

        from bridges.can.dbc import dbc_to_arxml

        with tempfile.TemporaryDirectory() as td:
            path = dbc_to_arxml(write_dbc(layout, args.component, Path(td) / "layout.dbc", cycle), args.out)
    else:
        path = write_dbc(layout, args.component, args.out, cycle)
    app.emit(args, {"path": str(path), "input_frames": layout.in_frames(), "output_frames": layout.out_frames(),
                    "ids": [layout.base_id, layout.base_id + 0x7F]},
             f"wrote {path}: {layout.in_frames()} input frames, {layout.out_frames()} output frames, ids "
             f"0x{layout.base_id:03x}-0x{layout.base_id + 0x7f:03x}")
    return 0


def _gateway_arguments(g) -> None:
    g.add_argument("--interface", default="socketcan", help="python-can interface of the rig's bus")
    g.add_argument("--channel", default="can0", help="its channel (default can0)")
    g.add_argument("--key", required=True, help="Zenoh key of the bus, e.g. rig1/can0")
    g.add_argument("--listen", action="append", help="Zenoh endpoint to listen on (default tcp/127.0.0.1:7447)")
    g.add_argument("--connect", action="append", help="Zenoh endpoint to connect to")
    g.add_argument("--zenoh-config", help="Zenoh configuration file (JSON5): TLS, access control")
    g.add_argument("--key-file", help="key file shared with the clients (formation keygen writes one): every sample "
                                      "authenticated, frames of anyone without it never reach the bus")
    g.add_argument("--open", action="store_true",
                   help="join the bus to Zenoh beyond loopback without a key file: anyone who reaches it may send")


def _gateway(args, app) -> int:
    _require("hil", "can", "zenoh")
    from bridges.gateway import run_gateway

    return run_gateway(args, app.emit)


def _keygen_arguments(k) -> None:
    k.add_argument("file", help="the key file to write (never over an existing one); give it to `formation serve "
                                "--key-file` and to the master's key_file")


def _keygen(args, app) -> int:
    from bridges.auth import write_key

    path = write_key(args.file, FormationError)
    app.emit(args, {"path": str(path), "bits": 256},
             f"wrote {path}: a 256-bit key, readable by you only; copy it to the other end over a channel you trust")
    return 0


DBC = Command("dbc", "write the DBC of a component of a scenario's system", _dbc_arguments, _dbc)
KEYGEN = Command("keygen", "write a new key file for authenticated Zenoh links (formation serve --key-file)",
                 _keygen_arguments, _keygen)
CAN_GATEWAY = Command("can-gateway", "join a CAN channel of this machine to Zenoh (a test rig's end)",
                      _gateway_arguments, _gateway)
