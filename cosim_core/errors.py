"""The project's exceptions: one root, subclasses that also derive from the builtin they resemble."""


class FormationError(Exception):
    """Root of every error this project raises on purpose."""


class SystemDescriptionError(FormationError, ValueError):
    """A system (SSP/SSD) is malformed or inconsistent: names, causality, types, loops."""


class ScenarioError(FormationError, ValueError):
    """A scenario file is malformed or names something that does not exist."""


class AlgebraicLoopError(SystemDescriptionError):
    """Direct-feedthrough outputs form a cycle."""


class ComponentError(FormationError, RuntimeError):
    """A component failed during the run (an FMU returned an error, a remote peer failed)."""

    def __init__(self, component: str, time: float, message: str, detail: str | None = None):
        super().__init__(f"component '{component}' failed at t={time:.6g} s: {message}")
        self.component, self.time, self.detail = component, time, detail or message


class DivergenceError(ComponentError):
    """The co-simulation produced a non-finite value."""


class RunInterrupted(FormationError, KeyboardInterrupt):
    """The run was stopped (Ctrl-C or SIGTERM); the results up to then were written."""

    def __init__(self, message: str = "stopped by the user", signum: int = 2):
        super().__init__(message)
        self.signum = signum


class ResultsError(FormationError, OSError):
    """Results could not be written (disk full, no permission); earlier results stay intact."""


class TerminationRequested(FormationError):
    """A component asked to end the simulation (FMI 2.0: doStep returned fmi2Discard and
    fmi2GetBooleanStatus(fmi2Terminated) is true). Not a failure: the master ends the run
    there, status ok, with the last sample at ``time`` (the FMU's last successful time)."""

    def __init__(self, component: str, time: float):
        super().__init__(f"component '{component}' asked to end the simulation at t={time:.6g} s")
        self.component, self.time = component, time
