"""The attitude reference of a scenario: roll and pitch set points as steps in time (the paper's banking
turn: pitch −10° throughout; roll 0° before 1 s, 15° from 1 s to 3.8 s, 0° after)."""

import dataclasses
import math

import numpy as np
from pydrake.trajectories import PiecewisePolynomial
from pydrake.systems.primitives import TrajectorySource

from aerobat_drake.config import ConfigError, check_range


@dataclasses.dataclass
class ReferenceConfig:
    """Roll and pitch references, rad (Drake RollPitchYaw of R_WB: positive pitch = nose down, so the
    paper's −10° is 10° nose up)."""

    pitch: float = math.radians(-10.0)
    """Pitch set point, held throughout, rad."""
    roll_steps: list[list[float]] = dataclasses.field(default_factory=lambda: [
        [0.0, 0.0], [1.0, math.radians(15.0)], [3.8, 0.0]])
    """[[t_k, roll_k], ...]: the roll set point is roll_k from t_k (s) until the next step, rad."""

    def validate(self, path: str) -> None:
        check_range(f"{path}.pitch", self.pitch, -math.pi / 2, math.pi / 2)
        if not self.roll_steps or any(len(step) != 2 for step in self.roll_steps):
            raise ConfigError(f"{path}.roll_steps = {self.roll_steps!r} is invalid: must be a list of [time, roll]")
        times = [step[0] for step in self.roll_steps]
        if times[0] != 0.0 or any(b <= a for a, b in zip(times, times[1:])):
            raise ConfigError(f"{path}.roll_steps = {self.roll_steps!r} is invalid: the times must start at 0 "
                              "and increase")
        for k, (_, roll) in enumerate(self.roll_steps):
            check_range(f"{path}.roll_steps[{k}][1]", roll, -math.pi / 2, math.pi / 2)

    def at(self, time: float) -> np.ndarray:
        """[roll, pitch] set point at `time` (s), rad."""
        roll = [r for t, r in self.roll_steps if t <= time][-1] if time >= 0 else self.roll_steps[0][1]
        return np.array([roll, self.pitch])


def make_reference_source(config: ReferenceConfig, duration: float) -> TrajectorySource:
    """A TrajectorySource whose output ``y0`` is [roll_ref, pitch_ref] (rad), a zero-order hold of the steps
    (held after the last step until at least `duration`, s)."""
    config.validate("reference")
    times = [step[0] for step in config.roll_steps]
    end = max(duration, times[-1]) + 1.0
    breaks = np.array(times + [end])
    values = np.array([[r for _, r in config.roll_steps] + [config.roll_steps[-1][1]],
                       [config.pitch] * (len(times) + 1)])
    source = TrajectorySource(PiecewisePolynomial.ZeroOrderHold(breaks, values))
    source.set_name("reference")
    return source
