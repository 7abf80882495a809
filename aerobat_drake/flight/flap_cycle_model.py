"""The cycle-scale prediction model: the full model's flap-cycle map, linearised at a periodic flight.

Sampled once per flap cycle at the same crank phase, the flight is a map x_{k+1} = P(x_k, p_k, u_k)
(aerobat_drake.flight.flap_cycle): x the body's state at the cycle's start [roll, pitch, ω_B (3), v (3, heading
frame)], p the actuators at the cycle's start — the regulator lengths ℓ (6) and, with the throttle, the
flapping frequency f — and u the commands given then (Ω, and f_cmd). About a periodic flight (x*, p*) it
is, to first order,

    x_{k+1} − x* = A (x_k − x*) + B_held (p_k − p*) + B_step (u_k − p_k),      p_{k+1} = u_k,

with B_held the response to actuators held through the cycle and B_step the response to commands that the
servos and the generator's ramp follow from the cycle's start (they settle within a cycle, so the next
cycle starts at u_k). With the throttle the model also carries the cycle's altitude gain,

    Δz_k = Δz* + a_z·(x_k − x*) + b_z,held·(p_k − p*) + b_z,step·(u_k − p_k),

so that a controller can hold an altitude. The matrices are central differences of the whole cascade
(plant, aerodynamics, servos, generator), so they carry what a model of the aerodynamic moment alone does
not: the coupling of pitch with speed and climb, the body's bobbing with every wing beat, the servos' lag.
Format 1 (no throttle, no altitude) is read as it was written.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from aerobat_drake.io import write_json_atomically

FORMAT_VERSION = 2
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
    frequency: float | None = None
    """f*, the periodic flight's flapping frequency, Hz, if the frequency is an input (the seventh column
    of B_held and B_step, per Hz); None: the frequency is held at 1/period."""
    altitude_A: np.ndarray | None = None
    """(8,) a_z, ∂Δz/∂x_k, m per unit of x (with the altitude; None without)."""
    altitude_B_held: np.ndarray | None = None
    """(m,) b_z,held, m per unit of the actuators."""
    altitude_B_step: np.ndarray | None = None
    """(m,) b_z,step, m per unit of the commands."""
    altitude_change: float = 0.0
    """Δz*, the periodic flight's rise per cycle, m (0: level)."""

    def __post_init__(self):
        inputs = 6 if self.frequency is None else 7
        shapes = [("A", (8, 8)), ("B_held", (8, inputs)), ("B_step", (8, inputs)), ("state", (8,)), ("lengths", (6,)),
                  ("mean_velocity", (3,)), ("lengths_min", (6,)), ("lengths_max", (6,))]
        if self.altitude_A is not None:
            shapes += [("altitude_A", (8,)), ("altitude_B_held", (inputs,)), ("altitude_B_step", (inputs,))]
        for name, shape in shapes:
            value = np.asarray(getattr(self, name), dtype=float)
            if value.shape != shape:
                raise ValueError(f"FlapCycleModel.{name} must have shape {shape}, got {value.shape}")
            setattr(self, name, value)

    @property
    def inputs(self) -> int:
        """m: the six lengths, and the frequency with the throttle."""
        return self.B_held.shape[1]

    @property
    def has_altitude(self) -> bool:
        return self.altitude_A is not None

    @property
    def actuators(self) -> np.ndarray:
        """p* (m): the lengths L* (m) and, with the throttle, f* (Hz)."""
        return self.lengths if self.frequency is None else np.append(self.lengths, self.frequency)

    @property
    def augmented(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(F, G, e) of z_{k+1} = F z_k + G u_k + e with z = [x − x* (8), the altitude above its reference
        (m; with the altitude), p − p* (m)] and u = the commands − p*; e = Δz* on the altitude (else 0).
        Without the altitude and the throttle: F (14, 14), G (14, 6), e = 0."""
        m, h = self.inputs, int(self.has_altitude)
        n = 8 + h + m
        F, G, e = np.zeros((n, n)), np.zeros((n, m)), np.zeros(n)
        F[:8, :8] = self.A
        F[:8, 8 + h:] = self.B_held - self.B_step
        G[:8] = self.B_step
        if h:
            F[8, :8], F[8, 8], F[8, 9:] = self.altitude_A, 1.0, self.altitude_B_held - self.altitude_B_step
            G[8], e[8] = self.altitude_B_step, self.altitude_change
        G[8 + h:] = np.eye(m)
        return F, G, e

    def to_json(self, path: str | Path) -> None:
        """Writes the model as versioned JSON (atomically)."""
        data = {"format_version": FORMAT_VERSION, "state_names": ["roll", "pitch", "wx_B", "wy_B", "wz_B", "vx", "vy", "vz"]}
        for field in dataclasses.fields(self):
            value = getattr(self, field.name)
            if value is not None:
                data[field.name] = value.tolist() if isinstance(value, np.ndarray) else value
        write_json_atomically(Path(path), data)

    @classmethod
    def load(cls, path: str | Path = DEFAULT_FLAP_CYCLE_MODEL_FILE) -> "FlapCycleModel":
        """Reads a model written by `to_json`.

        Raises:
            ValueError: naming the file if its format version or an entry is wrong.
        """
        data = json.loads(Path(path).read_text())
        if data.get("format_version") not in (1, FORMAT_VERSION):
            raise ValueError(f"{path}: flap-cycle model format {data.get('format_version')!r}, expected 1 or "
                             f"{FORMAT_VERSION}")
        try:
            return cls(**{f.name: data[f.name] for f in dataclasses.fields(cls) if f.name in data})
        except (TypeError, ValueError) as e:
            raise ValueError(f"{path}: {e}") from None
