"""The reference of a scenario: roll, pitch and altitude set points as steps in time (the paper's banking
turn: pitch −10° throughout; roll 0° before 1 s, 15° from 1 s to 3.8 s, 0° after; a test stand may step
the pitch too; a throttled flight holds or steps its altitude)."""

import dataclasses
import math

import numpy as np
from pydrake.systems.primitives import TrajectorySource
from pydrake.trajectories import PiecewisePolynomial

from aerobat_drake.config import ConfigError, check_range

REFERENCE_NAMES = ("roll", "pitch", "altitude")
"""The entries of the reference output, rad, rad and m."""


@dataclasses.dataclass
class ReferenceConfig:
    """Roll and pitch references, rad (Drake RollPitchYaw of R_WB: positive pitch = nose down, so the
    paper's −10° is 10° nose up), and the altitude reference, m (z of W)."""

    roll_steps: list[list[float]] = dataclasses.field(default_factory=lambda: [
        [0.0, 0.0], [1.0, math.radians(15.0)], [3.8, 0.0]])
    """[[t_k, roll_k], ...]: the roll set point is roll_k from t_k (s) until the next step, rad."""
    pitch_steps: list[list[float]] = dataclasses.field(default_factory=lambda: [[0.0, math.radians(-10.0)]])
    """[[t_k, pitch_k], ...] likewise for the pitch, rad; default −10° (10° nose up) throughout."""
    altitude_steps: list[list[float]] = dataclasses.field(default_factory=list)
    """[[t_k, z_k], ...] likewise for the altitude, m (z of the body's centre of mass in W); empty: the
    start's altitude throughout. Only a controller that commands the flapping frequency holds it."""

    def validate(self, path: str) -> None:
        for name in ("roll_steps", "pitch_steps", "altitude_steps"):
            steps = getattr(self, name)
            if name == "altitude_steps" and not steps:
                continue
            if not steps or any(len(step) != 2 for step in steps):
                raise ConfigError(f"{path}.{name} = {steps!r} is invalid: must be a list of [time, value]")
            times = [step[0] for step in steps]
            if times[0] != 0.0 or any(b <= a for a, b in zip(times, times[1:])):
                raise ConfigError(f"{path}.{name} = {steps!r} is invalid: the times must start at 0 and increase")
            for k, (_, value) in enumerate(steps):
                if name == "altitude_steps":
                    check_range(f"{path}.{name}[{k}][1]", value, -1e4, 1e4)
                else:
                    check_range(f"{path}.{name}[{k}][1]", value, -math.pi / 2, math.pi / 2)

    @property
    def initial_pitch(self) -> float:
        """The pitch set point at t = 0, rad (the trim's pitch)."""
        return self.pitch_steps[0][1]

    def at(self, time: float, initial_altitude: float = 0.0) -> np.ndarray:
        """[roll, pitch, altitude] set points at `time` (s), rad and m; `initial_altitude` (m) is the
        altitude set point without altitude steps."""
        altitude = self.altitude_steps or [[0.0, initial_altitude]]
        return np.array([[value for t, value in steps if t <= time][-1] if time >= 0 else steps[0][1]
                         for steps in (self.roll_steps, self.pitch_steps, altitude)])


def make_reference_source(config: ReferenceConfig, duration: float, initial_altitude: float = 0.0) -> TrajectorySource:
    """A TrajectorySource whose output ``y0`` is [roll_ref, pitch_ref (rad), altitude_ref (m)], a zero-order
    hold of the steps (held after the last step until at least `duration`, s); `initial_altitude` (m):
    the altitude set point without altitude steps."""
    config.validate("reference")
    times = sorted({step[0] for step in config.roll_steps + config.pitch_steps + config.altitude_steps})
    breaks = np.array(times + [max(duration, times[-1]) + 1.0])
    values = np.array([config.at(t, initial_altitude) for t in times] + [config.at(times[-1], initial_altitude)]).T
    source = TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, values))
    source.set_name("reference")
    return source
