"""Transports: how a component of a system is reached when it runs elsewhere (a Zenoh peer, a
CAN node, ODrive motor drivers, ...). The core knows them only through this registry.

A transport is a :class:`Transport` registered under the entry-point group
``formation_cosim.transports`` (python-can registers its interfaces the same way): the
project's own are declared in its ``pyproject.toml``, and an installed package adds one by
declaring its own entry point, e.g. ``[project.entry-points."formation_cosim.transports"]
toy = "toy_transport:TRANSPORT"``. A scenario then names it in ``[remote."<component>"]
transport = "toy"``.

Each transport brings a typed, frozen options class (built from the ``[remote.*]`` table or the
SSP annotation by :func:`parse_options`: unknown keys are rejected with the closest valid key
suggested), the factory of its remote component (the master side), and optionally the serving
side of ``formation serve --<name>`` with its command-line options.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from importlib import metadata
from typing import Callable

from . import checks
from .checks import typed_table
from .context import CONTEXT
from .errors import ScenarioError

logger = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "formation_cosim.transports"
COMMAND_GROUP = "formation_cosim.commands"  # `formation <name>` commands a transport package adds


@dataclass(frozen=True)
class Transport:
    name: str
    options: type  # a frozen dataclass; field metadata "check": (value, where, err) -> value
    remote: Callable  # (name, spec, system_name, options, index) -> Component; index: n-th of this transport
    serve: Callable | None = None  # (hosts, args, plans) -> object with close()
    add_arguments: Callable | None = None  # (argparse argument group) -> None
    description: str = ""
    outputs: tuple = ()  # outputs its components add to the FMU's (recorded by default with the formation's)


@dataclass(frozen=True)
class Command:
    """A ``formation`` subcommand of a transport package (entry point group
    :data:`COMMAND_GROUP`). Its module is imported to build the command line, so it imports its
    transport's stack only inside ``run``. ``run(args, app)`` gets the application's services
    (``app.system(scenario, fmus)`` -> (scenario, system, fmu_dir); ``app.signals(scenario,
    fmu_dir, component)`` -> (parameters, inputs, outputs) as the master runs it), so a
    transport never imports the application."""

    name: str
    help: str
    add_arguments: Callable  # (argparse parser) -> None
    run: Callable  # (args, app) -> exit status


def _checked(ep, cls, what: str):
    """The object of entry point ``ep`` if it is a ``cls`` named as the entry point, else None
    (logged): a broken plugin never takes the others down."""
    try:
        obj = ep.load()
    except ModuleNotFoundError:
        raise  # an extra not installed: the caller says which
    except Exception as exc:
        logger.warning("%s %r (%s) could not be loaded: %s: %s", what, ep.name, ep.value, type(exc).__name__, exc)
        return None
    if isinstance(obj, cls) and obj.name == ep.name:
        return obj
    logger.warning("entry point %r (%s) is not a %s named %r", ep.name, ep.value, cls.__name__, ep.name)
    return None


def commands() -> list[Command]:
    """The registered commands, in name order (a broken one is logged and left out)."""
    out = []
    for ep in sorted(metadata.entry_points(group=COMMAND_GROUP), key=lambda e: e.name):
        try:
            cmd = _checked(ep, Command, "command")
        except ModuleNotFoundError as exc:
            logger.warning("command %r needs %s (not installed)", ep.name, exc.name)
            cmd = None
        if cmd is not None:
            out.append(cmd)
    return out


def _entry_points() -> dict:
    if CONTEXT.entry_points is None:
        CONTEXT.entry_points = {ep.name: ep for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP),
                                                             key=lambda e: e.name)}
    return CONTEXT.entry_points


def _load(ep) -> Transport | None:
    """The transport of one entry point, loaded once: None if its extra is not installed (the
    hint names the extras its entry point declares, ``module:TRANSPORT [extra]``) or it is broken."""
    if ep.name in CONTEXT.loaded:
        return CONTEXT.loaded[ep.name]
    try:
        t = _checked(ep, Transport, "transport")
    except ModuleNotFoundError as exc:  # an extra not installed: said when it is asked for
        dist = getattr(ep.dist, "name", None)
        hint = f"pip install '{dist}[{','.join(ep.extras)}]'" if dist and ep.extras else "install it"
        CONTEXT.missing[ep.name] = (exc.name or str(exc), hint)
        logger.debug("transport %r needs %s (not installed)", ep.name, exc.name)
        t = None
    CONTEXT.loaded[ep.name] = t
    return t


def available() -> dict[str, Transport]:
    """Every registered transport that loads, by name (each entry point loaded once)."""
    return {name: t for name, ep in _entry_points().items() if (t := _load(ep)) is not None}


def reset() -> None:
    """Forget the entry points and the loaded transports (read again on the next use)."""
    CONTEXT.entry_points = None
    CONTEXT.loaded.clear()
    CONTEXT.missing.clear()


def get(name, where: str, err=ScenarioError) -> Transport:
    """The transport ``name``: only its own entry point is loaded."""
    eps = _entry_points()
    t = _load(eps[name]) if isinstance(name, str) and name in eps else None
    if t is not None:
        return t
    if isinstance(name, str) and name in CONTEXT.missing:
        module, hint = CONTEXT.missing[name]
        raise err(f"{where}: transport {name!r} needs the Python package {module!r}, not installed ({hint})")
    raise err(f"{where}: transport must be one of {', '.join(map(repr, available())) or '(none installed)'}, "
              f"got {name!r}")


def parse_options(table, where: str, err=ScenarioError):
    """(Transport, its options) from a ``[remote.*]`` table; every key checked."""
    if not isinstance(table, dict):
        raise err(f"{where}: must be a table, got {type(table).__name__} {table!r}")
    transport = get(table.get("transport"), where, err)
    rest = {k: v for k, v in table.items() if k != "transport"}
    return transport, typed_table(transport.options, rest, where, err, f" for transport {transport.name!r}")


def from_file(table, where: str, err, home, roots=()) -> dict:
    """A ``[remote.*]`` table (or SSP annotation) of a user's file, checked (:func:`parse_options`),
    its paths under the rule of :mod:`.checks`: each file it reads (an option checked by
    ``checks.read_path``) resolved in ``home``, the folder of that file, or one of ``roots``;
    each file it writes (``checks.written_path``) kept relative, the run's output folder's
    (placed there when the run knows it). Paths set from Python are not this function's."""
    transport, _ = parse_options(table, where, err)

    def confined(value, kind, at):
        if kind == "read":
            return str(checks.read_inside(value, home, at, err, roots))
        return str(checks.written_inside(value, None, at, err))

    out = dict(table)
    for key, kind in checks.path_fields(transport.options).items():
        value = out.get(key)
        if isinstance(kind, dict) and isinstance(value, dict):  # e.g. bus = { config = "..." }
            out[key] = {k: confined(v, kind[k], f"{where} {key}.{k}") if k in kind else v for k, v in value.items()}
        elif isinstance(kind, str) and value is not None:
            out[key] = confined(value, kind, f"{where} {key}")
    return out

def written(table, err=ScenarioError) -> dict:
    """{option: path} of the files a ``[remote.*]`` table says the run writes."""
    transport, _ = parse_options(table, "remote", err)
    return {k: table[k] for k, kind in checks.path_fields(transport.options).items()
            if kind == "write" and table.get(k) is not None}
