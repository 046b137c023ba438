"""A third-party plant exported with pythonfmu: the CmmPlant physics reduced to one arm mode.

Not produced by cmmvib's build: its own variable names and units (torque ``tau_in`` [N.m],
disturbance ``F_dist`` [N]; motor speed ``omega_rpm`` [rpm], carriage position ``x_mm``
[mm], velocity ``v_carriage`` [m/s], accelerometer ``acc_out`` [mV]). Equations (the
same as fmus/CmmPlant/readme.md with one arm mode, fixed extension, no noise):

    F_b = k (r theta - x) + c (r w - v)        J w' = tau - r F_b
    m a = F_b - b v + F_d                      x' = v, v' = a
    q'' + 2 zeta w_q q' + w_q^2 q = -Gamma a   tip = a + q''
    z'' + 2 zeta_f w_f z' + w_f^2 z = w_f^2 S tip      acc_out = z + offset

integrated by classical RK4 with a fixed 62.5 us step (whole sub-steps per
communication step), states zero at the start.
"""

import math
from xml.etree.ElementTree import Element, SubElement

from pythonfmu import Fmi2Causality, Fmi2Slave, Fmi2Variability, Real

SUB_STEP = 62.5e-6
TWO_PI = 2.0 * math.pi
RPM_PER_RAD_S = 60.0 / TWO_PI
#: name -> (unit, base-unit exponents, factor) declared in the model description.
UNITS = {
    "N.m": ({"kg": "1", "m": "2", "s": "-2"}, None),
    "N": ({"kg": "1", "m": "1", "s": "-2"}, None),
    "rpm": ({"rad": "1", "s": "-1"}, repr(TWO_PI / 60.0)),
    "mm": ({"m": "1"}, "0.001"),
    "m/s": ({"m": "1", "s": "-1"}, None),
    "mV": ({"kg": "1", "m": "2", "s": "-3", "A": "-1"}, "0.001"),
    "kg": ({"kg": "1"}, None),
    "kg.m2": ({"kg": "1", "m": "2"}, None),
    "m": ({"m": "1"}, None),
    "N/m": ({"kg": "1", "s": "-2"}, None),
    "N.s/m": ({"kg": "1", "s": "-1"}, None),
    "Hz": ({"s": "-1"}, None),
    "mV.s2/m": ({"kg": "1", "m": "1", "s": "-1", "A": "-1"}, "0.001"),
}


class VendorPlant(Fmi2Slave):

    author = "a vendor (cmmvib test suite)"
    description = "X-axis drive with one arm mode, exported with pythonfmu"

    #: variable -> unit, for the model description.
    units = {
        "tau_in": "N.m", "F_dist": "N", "omega_rpm": "rpm", "x_mm": "mm", "v_carriage": "m/s",
        "acc_out": "mV", "J_rotor": "kg.m2", "r_pulley": "m", "k_belt": "N/m", "c_belt": "N.s/m",
        "m_carriage": "kg", "b_guide": "N.s/m", "f_mode": "Hz", "f_lpf": "Hz", "S_sensor": "mV.s2/m",
        "offset_mV": "mV",
    }

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.tau_in = 0.0
        self.F_dist = 0.0
        self.omega_rpm = 0.0
        self.x_mm = 0.0
        self.v_carriage = 0.0
        self.acc_out = 0.0
        self.J_rotor = 2e-4
        self.r_pulley = 0.02
        self.k_belt = 3e6
        self.c_belt = 300.0
        self.m_carriage = 15.0
        self.b_guide = 20.0
        self.f_mode = 15.0
        self.gamma_mode = 0.77
        self.zeta_mode = 0.015
        self.S_sensor = 1000.0 / 9.80665
        self.f_lpf = 50.0
        self.zeta_lpf = 0.7071067811865476
        self.offset_mV = 0.0
        self.state = [0.0] * 8  # theta, w, x, v, q, qd, z, zd
        for name in ("tau_in", "F_dist"):
            self.register_variable(Real(name, causality=Fmi2Causality.input))
        for name in ("omega_rpm", "x_mm", "v_carriage", "acc_out"):
            self.register_variable(Real(name, causality=Fmi2Causality.output))
        for name in ("J_rotor", "r_pulley", "k_belt", "c_belt", "m_carriage", "b_guide", "f_mode",
                     "gamma_mode", "zeta_mode", "S_sensor", "f_lpf", "zeta_lpf", "offset_mV"):
            self.register_variable(Real(name, causality=Fmi2Causality.parameter,
                                        variability=Fmi2Variability.tunable))

    def to_xml(self, model_options=dict()):
        """pythonfmu's description plus units, output dependencies and initial unknowns
        (pythonfmu 0.7 writes none of them)."""
        root = super().to_xml(model_options)
        definitions = Element("UnitDefinitions")
        for name, (exponents, factor) in UNITS.items():
            unit = SubElement(definitions, "Unit", name=name)
            attributes = dict(exponents)
            if factor:
                attributes["factor"] = factor
            SubElement(unit, "BaseUnit", attributes)
        position = list(root).index(root.find("CoSimulation")) + 1
        root.insert(position, definitions)
        for variable in root.find("ModelVariables"):
            unit = self.units.get(variable.get("name"))
            if unit:
                variable.find("Real").set("unit", unit)
            if variable.get("causality") == "output":
                variable.set("initial", "exact")
                variable.find("Real").set("start", "0")
        structure = root.find("ModelStructure")
        outputs = structure.find("Outputs")
        for unknown in outputs:
            unknown.set("dependencies", "")  # outputs follow the states only: no feedthrough
        # Outputs are 'exact' (0) at the start: no InitialUnknowns.
        return root

    def _derivatives(self, s):
        r = self.r_pulley
        belt = self.k_belt * (r * s[0] - s[2]) + self.c_belt * (r * s[1] - s[3])
        a = (belt - self.b_guide * s[3] + self.F_dist) / self.m_carriage
        wq = TWO_PI * self.f_mode
        qdd = -self.gamma_mode * a - 2.0 * self.zeta_mode * wq * s[5] - wq * wq * s[4]
        tip = a + qdd
        wf = TWO_PI * self.f_lpf
        zdd = wf * wf * (self.S_sensor * tip - s[6]) - 2.0 * self.zeta_lpf * wf * s[7]
        return [s[1], (self.tau_in - r * belt) / self.J_rotor, s[3], a, s[5], qdd, s[7], zdd]

    def do_step(self, current_time, step_size):
        h = SUB_STEP
        s = self.state
        for _ in range(max(1, int(round(step_size / h)))):
            k1 = self._derivatives(s)
            k2 = self._derivatives([x + 0.5 * h * k for x, k in zip(s, k1)])
            k3 = self._derivatives([x + 0.5 * h * k for x, k in zip(s, k2)])
            k4 = self._derivatives([x + h * k for x, k in zip(s, k3)])
            s = [x + h / 6.0 * (a + 2.0 * b + 2.0 * c + d) for x, a, b, c, d in zip(s, k1, k2, k3, k4)]
        self.state = s
        self._outputs()
        return True

    def exit_initialization_mode(self):
        self._outputs()  # the outputs at the start time follow the parameters (offset)

    def _outputs(self):
        s = self.state
        self.omega_rpm = s[1] * RPM_PER_RAD_S
        self.x_mm = s[2] * 1000.0
        self.v_carriage = s[3]
        self.acc_out = s[6] + self.offset_mV
