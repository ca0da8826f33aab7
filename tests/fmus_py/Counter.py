"""Test FMU (pythonfmu): Integer and Boolean outputs only, no inputs, no Real output."""

from pythonfmu import Boolean, Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer


class Counter(Fmi2Slave):
    """``n`` counts the communication steps from ``start_n``; ``odd`` says whether ``n`` is odd."""

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.start_n = 0
        self.n = 0
        self.odd = False
        self.register_variable(
            Integer("start_n", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        )
        self.register_variable(
            Integer(
                "n",
                causality=Fmi2Causality.output,
                initial=Fmi2Initial.exact,
                variability=Fmi2Variability.discrete,
            )
        )
        self.register_variable(
            Boolean(
                "odd",
                causality=Fmi2Causality.output,
                initial=Fmi2Initial.exact,
                variability=Fmi2Variability.discrete,
            )
        )

    def exit_initialization_mode(self):
        self.n = self.start_n
        self.odd = self.n % 2 == 1

    def do_step(self, current_time, step_size):
        self.n += 1
        self.odd = self.n % 2 == 1
        return True
