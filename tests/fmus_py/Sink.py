"""Test FMU (pythonfmu): inputs only (Real, Integer, Boolean), a String parameter, no output.

Every ``doStep`` appends ``t u k b`` to the file named by ``log_path``, so a test can
see that the master stepped it and with which inputs.
"""

from pythonfmu import Boolean, Fmi2Causality, Fmi2Slave, Fmi2Variability, Integer, Real, String


class Sink(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.k = 0
        self.b = False
        self.log_path = ""
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(
            Integer("k", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete)
        )
        self.register_variable(
            Boolean("b", causality=Fmi2Causality.input, variability=Fmi2Variability.discrete)
        )
        self.register_variable(
            String("log_path", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        )

    def do_step(self, current_time, step_size):
        with open(self.log_path, "a") as f:
            f.write(f"{current_time!r} {self.u!r} {self.k} {int(bool(self.b))}\n")
        return True
