"""The generator: one motor that flaps both wings by turning their cranks at a constant rate.

The motor is the plant's PD-controlled crank actuators (plant.py); this system is its set point, the
desired crank state θ1(t) = θ1(0) + 2πf·t, θ̇1 = 2πf, the same for both cranks (the right crank is the
mirror of the left one, so the same planar angle turns both wings together).
"""


import dataclasses
import math

from pydrake.systems.framework import BasicVector, Context, LeafSystem

from aerobat_drake.config import check_positive, check_range


@dataclasses.dataclass
class GeneratorConfig:
    """The flapping motor."""

    frequency: float = 10.0
    """Flapping (crank) frequency, Hz (the paper's constant 10 Hz)."""
    initial_crank_angle: float = math.radians(-90.0)
    """θ1 at t = 0, rad (the reference's start, −90°)."""

    def validate(self, path: str) -> None:
        check_positive(f"{path}.frequency", self.frequency)
        check_range(f"{path}.frequency", self.frequency, 0.0, 100.0)
        check_range(f"{path}.initial_crank_angle", self.initial_crank_angle, -2 * math.pi, 2 * math.pi)

    @property
    def period(self) -> float:
        """One flap cycle 1/f, s."""
        return 1.0 / self.frequency

    @property
    def crank_rate(self) -> float:
        """θ̇1, rad/s."""
        return 2 * math.pi * self.frequency

    def crank_angle(self, time: float) -> float:
        """θ1(t), rad (not wrapped)."""
        return self.initial_crank_angle + self.crank_rate * time


class Generator(LeafSystem):
    """Desired crank state for both cranks.

    Output port ``crank_desired_state``: [θ1 left, θ1 right, θ̇1 left, θ̇1 right] (rad, rad/s), a function of
    time only.
    """

    def __init__(self, config: GeneratorConfig = GeneratorConfig()):
        super().__init__()
        config.validate("generator")
        self._config = config
        self.set_name("generator")
        self._output = self.DeclareVectorOutputPort("crank_desired_state", 4, self._calc_desired_state,
                                                    prerequisites_of_calc={self.time_ticket()})

    @property
    def config(self) -> GeneratorConfig:
        return self._config

    def get_crank_desired_state_output_port(self):
        return self._output

    def _calc_desired_state(self, context: Context, output: BasicVector) -> None:
        angle = self._config.crank_angle(context.get_time())
        rate = self._config.crank_rate
        output.SetFromVector([angle, angle, rate, rate])
