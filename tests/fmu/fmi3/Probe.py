"""A pythonfmu3 slave that misbehaves on request (parameter ``mode``), for the checks of the
FMI 3.0 boundary (fmus/wrapper3.py): what a get_* method returns, an exception, a state."""

from pythonfmu3 import Float64, Fmi3Causality, Fmi3Slave, Fmi3Variability, Int32, String


class Probe(Fmi3Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.mode, self.x, self.y, self.s, self.seen, self.time = 0, 1.5, 2.5, "text", 0.0, 0.0
        self.register_variable(Int32("mode", causality=Fmi3Causality.parameter, variability=Fmi3Variability.tunable,
                                     start=0))
        self.register_variable(Float64("x", causality=Fmi3Causality.output))
        self.register_variable(Float64("y", causality=Fmi3Causality.output))
        self.register_variable(String("s", causality=Fmi3Causality.output))
        self.register_variable(Float64("seen", causality=Fmi3Causality.output))  # the start time it was told
        self.register_variable(Float64("time", causality=Fmi3Causality.independent,
                                       variability=Fmi3Variability.continuous))

    def setup_experiment(self, start_time):
        self.seen = start_time

    def get_float64(self, vrs):
        if self.mode == 1:
            return [self.x]  # one value, whatever was asked
        if self.mode == 2:
            raise RuntimeError("probe: get_float64 fails")
        if self.mode == 4:
            return [self.x, "not a number"][: len(vrs)]
        return super().get_float64(vrs)

    def get_string(self, vrs):
        if self.mode == 3:
            return [42] * len(vrs)  # not text
        return super().get_string(vrs)

    def do_step(self, current_time, step_size):
        return True
