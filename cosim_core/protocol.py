"""The component contract the master talks to (a local FMU, a Zenoh or CAN remote, a plugin's
transport): the required methods of :class:`Component`, and the optional capabilities a
component may offer, each a protocol below with what it promises and when the master uses
it. :func:`capabilities` resolves them once, when the master plans a run; the loop never
probes a component.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
from typing import Protocol, runtime_checkable


@runtime_checkable
class SupportsStats(Protocol):
    """Optional: a component that reports traffic statistics (remote ones) for the summary."""

    def stats(self) -> dict: ...


class Component(ABC):
    """What every component implements (local FMU, Zenoh remote, CAN remote, a plugin's): a
    class that leaves one of these methods out cannot be instantiated."""

    name: str
    variables: dict  # name -> VarInfo
    typed = False  # True: set_inputs/get_outputs carry every FMI type, not only Real

    @abstractmethod
    def setup(self, start_time: float, stop_time: float, parameters: dict, inputs: list, outputs: list) -> None:
        """Instantiate, apply parameters, enter/exit initialisation. ``inputs``/``outputs`` fix
        the order of the values exchanged with :meth:`set_inputs` and :meth:`get_outputs`."""
        raise NotImplementedError

    @abstractmethod
    def set_inputs(self, values: list, which: tuple | None = None) -> None:
        """Set the inputs: all (``values`` in the order of ``inputs``), or those at the positions
        in ``which`` (``values`` then holds theirs, in that order; the others keep theirs)."""
        raise NotImplementedError

    @abstractmethod
    def step(self, t: float, h: float) -> None:
        raise NotImplementedError

    @abstractmethod
    def get_outputs(self) -> list:
        raise NotImplementedError

    lazy_outputs = False  # True: get_extra also reads Real outputs (recorded ones no input reads)

    @abstractmethod
    def get_extra(self, names: list) -> list:
        """Values of outputs read at recording instants only: the non-Real ones, and with
        ``lazy_outputs`` the Real ones no input reads."""
        raise NotImplementedError

    @abstractmethod
    def terminate(self) -> None:
        raise NotImplementedError


@runtime_checkable
class SplitReads(Protocol):
    """Outputs read in parts and inputs set in parts (flag ``split_reads = True``): the
    state-only outputs (they come first in ``outputs``) with :meth:`get_state_outputs`, the
    others by position ranges with :meth:`get_range` at the stages that compute them, and
    ``set_inputs(values, which)`` with the inputs final at a stage. Used by the Jacobi ordering
    for a component whose outputs are all Real: each value is read once, when it is final."""

    split_reads: bool

    def get_state_outputs(self) -> list: ...

    def get_range(self, a: int, b: int) -> list: ...


@runtime_checkable
class EvalStep(Protocol):
    """Evaluation and step in one exchange (``fusable`` true): ``eval_step(t, h, extra)`` sets
    nothing, returns (the outputs at t with the inputs last set, what it brings besides:
    recorded extras), then steps to t + h. Used by the Jacobi ordering for a component staged
    once whose inputs are all final at its stage: one round trip per step instead of two."""

    fusable: bool

    def eval_step(self, t: float, h: float, extra=None) -> tuple: ...


@runtime_checkable
class DeferredStep(Protocol):
    """An :class:`EvalStep` component that answers before it steps (``deferred_step`` true):
    the outputs after the step arrive with the next exchange. Used when nobody reads them
    before its stage; otherwise ``undefer()`` (if it has it) makes it step first."""

    deferred_step: bool


@runtime_checkable
class Undefer(Protocol):
    def undefer(self) -> None: ...


@runtime_checkable
class PlanExtras(Protocol):
    """Told once which recorded extras to bring, and how often (``plan_extras(names, every)``):
    a remote component then sends them with its step answer at recording instants."""

    def plan_extras(self, names: list, every: int) -> None: ...


@dataclass(frozen=True)
class Capabilities:
    """What one component offers, resolved once (:func:`capabilities`)."""

    typed: bool = False  # every FMI type crosses set_inputs/get_outputs
    lazy_outputs: bool = False  # get_extra also reads Real outputs (recorded ones no input reads)
    split_reads: bool = False
    fusable: bool = False
    deferred_step: bool = False
    undefer: bool = False
    plan_extras: bool = False


def capabilities(comp) -> Capabilities:
    """The capabilities ``comp`` offers: a flag counts only with the methods it promises."""
    def flag(name):
        return bool(getattr(comp, name, False))
    fusable = flag("fusable") and isinstance(comp, EvalStep)
    return Capabilities(typed=flag("typed"), lazy_outputs=flag("lazy_outputs"),
                        split_reads=flag("split_reads") and isinstance(comp, SplitReads), fusable=fusable,
                        deferred_step=flag("deferred_step"), undefer=isinstance(comp, Undefer),
                        plan_extras=isinstance(comp, PlanExtras))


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
