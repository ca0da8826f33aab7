"""Test FMU (pythonfmu): the storey of modelica/Floor.mo written independently, other names.

Same physics (thesis Eqs. 3-70 ... 3-79 as Floor.mo reads them) and the same
integrator as our framework at its default (one classical RK4 step of the
communication step, inputs held), but every variable is named differently, so
a system file can use it only through a port map.
"""

import math

from pythonfmu import Fmi2Causality, Fmi2Initial, Fmi2Slave, Fmi2Variability, Integer, Real

INPUTS = ("pos_below", "vel_below", "pos_above", "vel_above", "force_above", "ground_acc", "command")
PARAMS = {
    "mass": 6000.0,
    "k_below": 1.6e6,
    "c_below": 7200.0,
    "k_up": 0.0,
    "c_up": 0.0,
    "kd": 1.8e5,
    "cd": 7000.0,
    "alpha": -30.86,
    "gain": 1.0,
    "cv": 53.0,
    "kv": -340.0,
    "bet": 0.08,
    "r0": 0.43,
    "r1": 0.54,
}

#: direct feedthrough of each output (pythonfmu lists outputs without dependencies,
#: which FMI 2.0 reads as "depends on every input": an algebraic loop with a controller)
FEEDTHROUGH = {"pos": (), "vel": (), "force": ("command",), "interstorey": ("pos_below",)}


def _sign(x):
    return (x > 0) - (x < 0)


class Storey(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        for n in INPUTS:
            setattr(self, n, 0.0)
            self.register_variable(Real(n, causality=Fmi2Causality.input))
        for n, v in PARAMS.items():
            setattr(self, n, v)
            self.register_variable(
                Real(n, causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
            )
        self.mode = 2
        self.register_variable(
            Integer("mode", causality=Fmi2Causality.parameter, variability=Fmi2Variability.fixed)
        )
        self.pos = 0.0
        self.vel = 0.0
        self.force = 0.0
        self.interstorey = 0.0
        for n in ("pos", "vel"):
            self.register_variable(Real(n, causality=Fmi2Causality.output, initial=Fmi2Initial.exact))
        for n in ("force", "interstorey"):
            self.register_variable(Real(n, causality=Fmi2Causality.output, initial=Fmi2Initial.calculated))

    def to_xml(self, model_options=None):
        root = super().to_xml(model_options or {})
        names = [v.get("name") for v in root.find("ModelVariables")]
        for unk in root.find("ModelStructure").find("Outputs"):
            name = names[int(unk.get("index")) - 1]
            unk.set("dependencies", " ".join(str(names.index(d) + 1) for d in FEEDTHROUGH[name]))
        return root

    def _force(self, x, v):
        if self.mode == 0:
            return 0.0
        ue = self.command if self.mode == 2 else 0.0
        s = math.tanh(self.bet * v + (self.r0 + self.r1 * ue) * _sign(x))
        return (
            self.cd * v + self.kd * x + self.alpha * s + self.gain * ue + self.cv * ue * v + self.kv * ue * x
        )

    def _der(self, x, v):
        f = self._force(x, v)
        a = (
            -self.k_below * (x - self.pos_below)
            - self.c_below * (v - self.vel_below)
            + self.k_up * (self.pos_above - x)
            + self.c_up * (self.vel_above - v)
            - self.mass * self.ground_acc
            - f
            + self.force_above
        ) / self.mass
        return v, a

    def _outputs(self):
        self.force = self._force(self.pos, self.vel)
        self.interstorey = self.pos - self.pos_below

    def exit_initialization_mode(self):
        self._outputs()

    def do_step(self, current_time, step_size):
        h, x, v = step_size, self.pos, self.vel
        k1x, k1v = self._der(x, v)
        k2x, k2v = self._der(x + 0.5 * h * k1x, v + 0.5 * h * k1v)
        k3x, k3v = self._der(x + 0.5 * h * k2x, v + 0.5 * h * k2v)
        k4x, k4v = self._der(x + h * k3x, v + h * k3v)
        self.pos = x + h / 6.0 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        self.vel = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
        self._outputs()
        return True
