"""Periodic orbits as model files: the within-cycle history x*(φ) of one wing beat of a periodic flight.

The cascade's inner loop tracks the periodic flight's own within-cycle attitude, and the cycle-start
estimator compares the inertial filter's estimates with it. Both read it from a model file written by
`aerobat-trim --orbits` (`ORBITS_FILE`), not from a flight flown while their diagram is being built:

    x*(φ) (samples + 1, 8) = [roll, pitch, ω_B, v_H] at φ = j·T/samples, j = 0 … samples

(rad; rad/s in B; m/s in the heading frame: W turned by the body's yaw), over one cycle T = 1/f of the
scenario's nominal robot from the scenario's start (a trimmed start: a periodic flight), no controller,
the regulators held at given lengths (by default the scenario's flap-cycle model's L*).

Each orbit is stamped with the key of the scenario it was flown from (`orbit_key`: a SHA-256 of that
nominal scenario's YAML, with the settings that do not change the flight reset), so that a scenario whose
robot, start, air or step differs from every orbit on file is refused with a ConfigError rather than given
another robot's orbit. Studies that change the robot programmatically fly their orbits first
(`diagram.fly_periodic_orbit`) and `register` them for the process.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
from pathlib import Path

import numpy as np
from pydrake.common.yaml import yaml_dump_typed
from pydrake.math import RollPitchYaw

from aerobat_drake.config import ConfigError
from aerobat_drake.io import write_json_atomically

ORBITS_FILE = Path(__file__).parents[1] / "models" / "periodic_orbits.json"
"""The shipped periodic orbits (`aerobat-trim --orbits` writes them)."""
ORBITS_FORMAT = 1


@dataclasses.dataclass(frozen=True)
class PeriodicOrbit:
    """One wing beat of a periodic flight, sampled in the crank's phase (module docstring)."""

    key: str
    """`orbit_key` of the scenario it was flown from."""
    samples: int
    """Samples per cycle (the history has samples + 1 rows: its last is the cycle's end)."""
    lengths: tuple[float, ...]
    """The regulators' held lengths, m (6)."""
    period: float
    """The cycle's length T = 1/f, s."""
    history: np.ndarray
    """x*(φ), (samples + 1, 8)."""

    def to_json(self) -> dict:
        return {"key": self.key, "samples": self.samples, "lengths": list(self.lengths), "period": self.period,
                "history": self.history.tolist()}

    @classmethod
    def from_json(cls, data: dict) -> PeriodicOrbit:
        return cls(key=data["key"], samples=int(data["samples"]), lengths=tuple(float(v) for v in data["lengths"]),
                   period=float(data["period"]), history=np.asarray(data["history"], dtype=float))


def orbit_scenario(scenario, samples: int, lengths=None):
    """The nominal scenario whose flight is the orbit: `scenario` for one cycle, logged `samples` times, with
    no controller, model error, sensing, sensor noise, disturbance or reference, the regulators held at
    `lengths` (6, m; default the lengths L* of the scenario's flap-cycle model)."""
    period = 1.0 / scenario.generator.frequency
    if lengths is None:
        lengths = scenario.controller.load_model().lengths
    return dataclasses.replace(
        scenario, control=False, duration=period, log_period=period / samples,
        model_error=type(scenario.model_error)(), regulator_commands=[float(x) for x in lengths],
        sensing=type(scenario.sensing)(), sensor_noise=type(scenario.sensor_noise)(),
        disturbances=type(scenario.disturbances)(), reference=type(scenario.reference)())


UNKEYED_FIELDS = ("controller", "path", "visualization", "fidelity", "trim")
"""The Scenario's fields that the flight without a controller does not read: the controller's and the path's
settings, the replay's, the fidelity profile's name (its settings are the plant's and Σ_Aero's, which are
keyed) and aerobat-trim's own settings."""


def orbit_key(nominal) -> str:
    """The key of the nominal scenario `nominal` (`orbit_scenario`): SHA-256 of its YAML with the
    UNKEYED_FIELDS reset to their defaults."""
    fields = {field.name: field for field in dataclasses.fields(nominal)}
    defaults = {name: fields[name].default if fields[name].default_factory is dataclasses.MISSING
                else fields[name].default_factory() for name in UNKEYED_FIELDS}
    return hashlib.sha256(yaml_dump_typed(dataclasses.replace(nominal, **defaults)).encode()).hexdigest()


_registered: dict[str, PeriodicOrbit] = {}


def register(orbit: PeriodicOrbit) -> None:
    """Makes `orbit` available to this process's `periodic_history` (a study's own robot)."""
    _registered[orbit.key] = orbit


@functools.lru_cache(maxsize=4)
def _orbits_on_file(path: Path, modified_ns: int) -> dict[str, PeriodicOrbit]:
    del modified_ns  # the cache's key: a rewritten file is read again
    if not path.exists():
        return {}
    data = json.loads(path.read_text())
    return {entry["key"]: PeriodicOrbit.from_json(entry) for entry in data["orbits"]}


def orbits_on_file(path: Path = ORBITS_FILE) -> dict[str, PeriodicOrbit]:
    """The orbits of the model file `path` by key (read once per process and version of the file)."""
    path = Path(path)
    return _orbits_on_file(path.resolve(), path.stat().st_mtime_ns if path.exists() else 0)


def find_orbit(scenario, samples: int, lengths=None, path: Path = ORBITS_FILE) -> PeriodicOrbit | None:
    """The orbit of `scenario` (`orbit_scenario`'s arguments) registered in this process or on file, or None."""
    key = orbit_key(orbit_scenario(scenario, samples, lengths))
    return _registered.get(key) or orbits_on_file(path).get(key)


def periodic_history(scenario, samples: int, lengths=None, field: str = "scenario",
                     path: Path = ORBITS_FILE) -> np.ndarray:
    """x*(φ) (samples + 1, 8) of `scenario`'s periodic flight (module docstring), from the model file.

    Raises:
        ConfigError: naming `field` if no orbit on file or registered was flown from this scenario's robot,
            start and settings (run `aerobat-trim --orbits` on the scenario's file).
    """
    orbit = find_orbit(scenario, samples, lengths, path)
    if orbit is None:
        raise ConfigError(f"{field} needs the periodic orbit of its robot and start ({samples} samples per cycle), "
                          f"and {path} has none flown from this scenario's robot, start and settings: write it "
                          f"with `aerobat-trim --orbits <scenario file>`")
    return orbit.history.copy()


def history_from_plant_log(aerobat, plant_state: np.ndarray, samples: int) -> np.ndarray:
    """x*(φ) (samples + 1, 8) from the plant's logged state over the cycle (columns; robot.plant.AerobatPlant
    `aerobat`): [roll, pitch, ω_B, v in the heading frame]."""
    body = aerobat.body_history(plant_state)
    return np.array([np.concatenate([rpy[:2], w_B, RollPitchYaw(0.0, 0.0, rpy[2]).ToRotationMatrix().inverse() @ v_W])
                     for rpy, w_B, v_W in zip(body.roll_pitch_yaw, body.w_WB_B, body.v_WB)][:samples + 1])


def write_orbits(orbits, path: Path = ORBITS_FILE) -> Path:
    """Writes `orbits` into the model file `path` (atomically), beside those already there (an orbit of the
    same key is replaced)."""
    merged = {**orbits_on_file(path), **{orbit.key: orbit for orbit in orbits}}
    return write_json_atomically(path, {"format": ORBITS_FORMAT,
                                        "generated_by": "aerobat-trim --orbits (aerobat_drake.flight.periodic_orbit)",
                                        "orbits": [merged[key].to_json() for key in sorted(merged)]})
