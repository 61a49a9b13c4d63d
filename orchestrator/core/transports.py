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

from .checks import typed_table
from .errors import ScenarioError

logger = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "formation_cosim.transports"


@dataclass(frozen=True)
class Transport:
    name: str
    options: type  # a frozen dataclass; field metadata "check": (value, where, err) -> value
    remote: Callable  # (name, spec, system_name, options, index) -> Component; index: n-th of this transport
    serve: Callable | None = None  # (hosts, args, plans) -> object with close()
    add_arguments: Callable | None = None  # (argparse argument group) -> None
    description: str = ""
    outputs: tuple = ()  # outputs its components add to the FMU's (recorded by default with the formation's)


_REGISTRY: dict | None = None


_MISSING: dict = {}  # transport -> the module it needs that is not installed
EXTRAS = {"can": "can", "odrive": "can", "cia402": "can", "zenoh": "zenoh"}  # this package's own


def available() -> dict[str, Transport]:
    """Every registered transport by name (entry points, loaded once)."""
    global _REGISTRY
    if _REGISTRY is None:
        found = {}
        for ep in sorted(metadata.entry_points(group=ENTRY_POINT_GROUP), key=lambda e: e.name):
            try:
                t = ep.load()
            except ModuleNotFoundError as exc:  # an extra not installed: said when it is asked for
                _MISSING[ep.name] = exc.name or str(exc)
                logger.debug("transport %r needs %s (not installed)", ep.name, exc.name)
                continue
            except Exception as exc:  # a broken plugin must not take the others down
                logger.warning("transport %r (%s) could not be loaded: %s: %s", ep.name, ep.value,
                               type(exc).__name__, exc)
                continue
            if not isinstance(t, Transport) or t.name != ep.name:
                logger.warning("entry point %r (%s) is not a Transport named %r", ep.name, ep.value, ep.name)
                continue
            found[ep.name] = t
        _REGISTRY = found
    return _REGISTRY


def reset() -> None:
    """Forget the loaded registry (the next :func:`available` reads the entry points again)."""
    global _REGISTRY
    _REGISTRY = None
    _MISSING.clear()


def get(name, where: str, err=ScenarioError) -> Transport:
    transports = available()
    if isinstance(name, str) and name in _MISSING:
        extra = EXTRAS.get(name)
        hint = f"pip install 'formation-cosim[{extra}]'" if extra else "install it"
        raise err(f"{where}: transport {name!r} needs the Python package {_MISSING[name]!r}, not installed ({hint})")
    if not isinstance(name, str) or name not in transports:
        raise err(f"{where}: transport must be one of {', '.join(map(repr, transports)) or '(none installed)'}, "
                  f"got {name!r}")
    return transports[name]


def parse_options(table, where: str, err=ScenarioError):
    """(Transport, its options) from a ``[remote.*]`` table; every key checked."""
    if not isinstance(table, dict):
        raise err(f"{where}: must be a table, got {type(table).__name__} {table!r}")
    transport = get(table.get("transport"), where, err)
    rest = {k: v for k, v in table.items() if k != "transport"}
    return transport, typed_table(transport.options, rest, where, err, f" for transport {transport.name!r}")
