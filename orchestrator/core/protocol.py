"""The component protocol the master talks to (a local FMU, a Zenoh or CAN remote, a plugin's
transport), and the optional traffic statistics a component may report."""

from __future__ import annotations

from typing import Protocol, runtime_checkable


@runtime_checkable
class SupportsStats(Protocol):
    """Optional: a component that reports traffic statistics (remote ones) for the summary."""

    def stats(self) -> dict: ...


class Component:
    """Protocol every component implements (local FMU, Zenoh remote, CAN remote)."""

    name: str
    variables: dict  # name -> VarInfo
    typed = False  # True: set_inputs/get_outputs carry every FMI type, not only Real

    def setup(self, start_time: float, stop_time: float, parameters: dict, inputs: list, outputs: list) -> None:
        """Instantiate, apply parameters, enter/exit initialisation. ``inputs``/``outputs`` fix
        the order of the values exchanged with :meth:`set_inputs` and :meth:`get_outputs`."""
        raise NotImplementedError

    def set_inputs(self, values: list, which: tuple | None = None) -> None:
        """Set the inputs: all (``values`` in the order of ``inputs``), or those at the positions
        in ``which`` (``values`` then holds theirs, in that order; the others keep theirs)."""
        raise NotImplementedError

    def step(self, t: float, h: float) -> None:
        raise NotImplementedError

    def get_outputs(self) -> list:
        raise NotImplementedError

    lazy_outputs = False  # True: get_extra also reads Real outputs (recorded ones no input reads)

    def get_extra(self, names: list) -> list:
        """Values of outputs read at recording instants only: the non-Real ones, and with
        ``lazy_outputs`` the Real ones no input reads."""
        raise NotImplementedError

    def terminate(self) -> None:
        raise NotImplementedError


def terminate_all(components) -> None:
    """Terminate every component; one whose terminate fails (a link gone, a session close that
    timed out) is logged and the others are still terminated: a terminate never fails a run
    whose results are computed."""
    import logging

    for c in components:
        try:
            c.terminate()
        except Exception as exc:
            logging.getLogger(__name__).warning("%s: terminate failed: %s: %s", getattr(c, "name", "?"),
                                                type(exc).__name__, exc)
