"""The cycle-scale prediction model: the full model's flap-cycle map, linearised at a periodic flight.

Sampled once per flap cycle at the same crank phase, the flight is a map x_{k+1} = P(x_k, ℓ_k, Ω_k)
(aerobat_drake.flap_cycle): x the body's state at the cycle's start [roll, pitch, ω_B (3), v (3, heading
frame)], ℓ the regulator lengths at the cycle's start and Ω the command given then. About a periodic
flight (x*, L*) it is, to first order,

    x_{k+1} − x* = A (x_k − x*) + B_held (ℓ_k − L*) + B_step (Ω_k − ℓ_k),      ℓ_{k+1} = Ω_k,

with B_held the response to lengths held through the cycle and B_step the response to a command that the
servos follow from the cycle's start (the servos settle within a cycle, so the next cycle starts at Ω_k).
The matrices are central differences of the whole cascade (plant, aerodynamics, servos), so they carry
what a model of the aerodynamic moment alone does not: the coupling of pitch with speed and climb, the
body's bobbing with every wing beat, the servos' lag.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from aerobat_drake.io import write_json_atomically

FORMAT_VERSION = 1
DEFAULT_FLAP_CYCLE_MODEL_FILE = Path(__file__).parents[1] / "models" / "flap_cycle_model.json"
NUM_CYCLE_STATES = 8
"""x = [roll, pitch, ωx, ωy, ωz, vx, vy, vz] (flap_cycle.STATE_NAMES)."""


@dataclasses.dataclass
class FlapCycleModel:
    """The linearised flap-cycle map (module docstring); SI units, radians."""

    A: np.ndarray
    """(8, 8) ∂x_{k+1}/∂x_k."""
    B_held: np.ndarray
    """(8, 6) ∂x_{k+1}/∂ℓ_k with the lengths held through the cycle, per m."""
    B_step: np.ndarray
    """(8, 6) ∂x_{k+1}/∂Ω_k for a command followed from ℓ_k by the servos, per m."""
    state: np.ndarray
    """x* (8): the periodic flight's state at the cycle's start."""
    lengths: np.ndarray
    """L* (6): its regulator lengths [left L3b, L5a, L5b, right L3b, L5a, L5b], m."""
    mean_pitch: float
    """Its cycle-mean pitch, rad (Drake RollPitchYaw; positive nose down)."""
    mean_velocity: np.ndarray
    """Its cycle-mean velocity in the heading frame, m/s."""
    period: float
    """The flap cycle T, s."""
    lengths_min: np.ndarray
    lengths_max: np.ndarray
    metadata: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        for name, shape in (("A", (8, 8)), ("B_held", (8, 6)), ("B_step", (8, 6)), ("state", (8,)), ("lengths", (6,)),
                            ("mean_velocity", (3,)), ("lengths_min", (6,)), ("lengths_max", (6,))):
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape:
                raise ValueError(f"FlapCycleModel.{name} must have shape {shape}, got {value.shape}")
            setattr(self, name, value)

    @property
    def augmented(self) -> tuple[np.ndarray, np.ndarray]:
        """(F (14, 14), G (14, 6)) of z_{k+1} = F z_k + G u_k with z = [x − x*, ℓ − L*], u = Ω − L*."""
        F = np.zeros((14, 14))
        F[:8, :8] = self.A
        F[:8, 8:] = self.B_held - self.B_step
        G = np.vstack([self.B_step, np.eye(6)])
        return F, G

    def to_json(self, path: str | Path) -> None:
        """Writes the model as versioned JSON (atomically)."""
        data = {"format_version": FORMAT_VERSION, "state_names": ["roll", "pitch", "wx_B", "wy_B", "wz_B", "vx", "vy", "vz"]}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            data[field.name] = value.tolist() if isinstance(value, np.ndarray) else value
        write_json_atomically(Path(path), data)

    @classmethod
    def load(cls, path: str | Path = DEFAULT_FLAP_CYCLE_MODEL_FILE) -> "FlapCycleModel":
        """Reads a model written by `to_json`.

        Raises:
            ValueError: naming the file if its format version or an entry is wrong.
        """
        data = json.loads(Path(path).read_text())
        if data.get("format_version") != FORMAT_VERSION:
            raise ValueError(f"{path}: flap-cycle model format {data.get('format_version')!r}, expected {FORMAT_VERSION}")
        try:
            return cls(**{f.name: data[f.name] for f in dataclasses.fields(cls) if f.name in data})
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: {e}") from None
