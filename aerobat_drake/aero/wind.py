"""Wind disturbances: a discrete 1-cosine gust and Dryden turbulence, added to the scenario's constant wind
by one wind source system that feeds Σ_Aero (and the body sensor's air velocity).

The 1-cosine gust (amplitude A, m/s; unit direction d̂ in W; start t0 and length T, s):

    v_gust(t) = (A/2)·(1 − cos(2π(t − t0)/T))·d̂   for t0 ≤ t ≤ t0 + T, zero outside,

continuous, zero at both ends and A at mid-gust.

Dryden turbulence, the MIL-HDBK-1797 (MIL-F-8785C) forms at the flight's mean airspeed V (Taylor's frozen
turbulence), per component (intensity σ, m/s; scale length L, m), as shaping filters of unit white noise:

    u:     H_u(s) = σ_u·√(2L_u/(πV)) / (1 + (L_u/V)s),
    v, w:  H_i(s) = σ_i·√(L_i/(πV))·(1 + √3(L_i/V)s) / (1 + (L_i/V)s)²,

whose one-sided power spectral densities (per rad/s, ∫₀^∞ Φ dω = σ²) are

    Φ_u(ω) = σ_u²·(2L_u/(πV)) / (1 + (L_uω/V)²),
    Φ_i(ω) = σ_i²·(L_i/(πV))·(1 + 3(L_iω/V)²) / (1 + (L_iω/V)²)².

Here the components lie along x_W (u: the trimmed flight's heading at the start), y_W (v) and z_W (w),
fixed in W: the robot's turn does not turn them. Each filter is discretised exactly for a zero-order-held
input (`scipy.signal.cont2discrete`, "zoh") at the sample period h and driven by seeded Gaussian white
noise of variance π/h (the discrete equivalent of white noise of one-sided PSD 1 per rad/s), starting in
its stationary distribution; so the turbulence is stationary from t = 0 and is a function of the seed alone
(a repeated or resumed flight sees the same air).

`WindSource` outputs the sum from its discrete state, sampled at the plant's step: it changes only when the
plant steps, never with time alone, so Σ_Aero's airflow (cached on its wind input) is recomputed no more
often than with a constant wind.
"""

import dataclasses
import math
import typing

import numpy as np
import scipy.linalg
import scipy.signal
from pydrake.systems.framework import Context, DiscreteValues, LeafSystem

from aerobat_drake.config import ConfigError, check_length, check_nonnegative, check_positive, check_seed

TURBULENCE_STREAM = 1
"""Mixed into the turbulence's seed so that its noise is independent of other seeded noise of a flight."""


@dataclasses.dataclass
class GustConfig:
    """A discrete 1-cosine gust (module docstring); off while its amplitude is zero."""

    amplitude: float = 0.0
    """A, the peak wind speed of the gust, m/s (0: no gust)."""
    direction: list[float] = dataclasses.field(default_factory=lambda: [0.0, 1.0, 0.0])
    """The direction the gust blows towards, in W (normalised; default +y_W, the robot's left at the
    start: a lateral gust)."""
    start: float = 2.0
    """t0, s (default: mid-bank)."""
    duration: float = 0.3
    """T, the gust's length, s."""

    def validate(self, path: str) -> None:
        check_nonnegative(f"{path}.amplitude", self.amplitude)
        check_length(f"{path}.direction", self.direction, 3)
        if not np.linalg.norm(self.direction) > 0:
            raise ConfigError(f"{path}.direction = {self.direction!r} is invalid: must be a non-zero vector")
        check_nonnegative(f"{path}.start", self.start)
        check_positive(f"{path}.duration", self.duration)

    def velocity(self, t: float) -> np.ndarray:
        """v_gust(t) in W, m/s (module docstring)."""
        phase = (t - self.start) / self.duration
        if self.amplitude == 0.0 or not 0.0 <= phase <= 1.0:
            return np.zeros(3)
        direction = np.asarray(self.direction, dtype=float)
        return 0.5 * self.amplitude * (1.0 - math.cos(2.0 * math.pi * phase)) * direction / np.linalg.norm(direction)


@dataclasses.dataclass
class TurbulenceConfig:
    """Dryden turbulence (module docstring); off while every intensity is zero."""

    intensities: list[float] = dataclasses.field(default_factory=lambda: [0.0, 0.0, 0.0])
    """σ_u, σ_v, σ_w: the standard deviations of the components along x_W, y_W, z_W, m/s (0: off)."""
    scale_lengths: list[float] = dataclasses.field(default_factory=lambda: [23.0, 23.0, 3.05])
    """L_u, L_v, L_w, m. Default: MIL-HDBK-1797's low-altitude lengths at 10 ft (3.05 m) above ground,
    L_w = h and L_u = L_v = h/(0.177 + 0.000823 h)^1.2 with h in feet."""
    airspeed: typing.Optional[float] = None
    """V, the flight's mean airspeed, m/s. The Scenario's default is its trimmed free flight's
    (scenario.disturbances_at_trim, models/trim.json); it must be given with any intensity."""
    seed: int = 0
    """Seed of the white noise that drives the filters."""

    def validate(self, path: str) -> None:
        check_length(f"{path}.intensities", self.intensities, 3)
        for k, sigma in enumerate(self.intensities):
            check_nonnegative(f"{path}.intensities[{k}]", sigma)
        check_length(f"{path}.scale_lengths", self.scale_lengths, 3)
        for k, length in enumerate(self.scale_lengths):
            check_positive(f"{path}.scale_lengths[{k}]", length)
        if self.airspeed is None and self.enabled:
            raise ConfigError(f"{path}.airspeed is missing: turbulence needs the flight's mean airspeed, m/s")
        if self.airspeed is not None:
            check_positive(f"{path}.airspeed", self.airspeed)
        check_seed(f"{path}.seed", self.seed)

    @property
    def enabled(self) -> bool:
        return any(sigma > 0 for sigma in self.intensities)

    def transfer_functions(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """(numerator, denominator) in s of H_u, H_v, H_w (module docstring)."""
        V = self.airspeed
        (sigma_u, sigma_v, sigma_w), (L_u, L_v, L_w) = self.intensities, self.scale_lengths
        filters = [(np.array([sigma_u * math.sqrt(2 * L_u / (math.pi * V))]), np.array([L_u / V, 1.0]))]
        for sigma, L in ((sigma_v, L_v), (sigma_w, L_w)):
            tau = L / V
            filters.append((sigma * math.sqrt(L / (math.pi * V)) * np.array([math.sqrt(3) * tau, 1.0]),
                            np.array([tau**2, 2 * tau, 1.0])))
        return filters


@dataclasses.dataclass
class DisturbanceConfig:
    """Wind disturbances added to the scenario's constant wind; all off by default."""

    gust: GustConfig = dataclasses.field(default_factory=GustConfig)
    turbulence: TurbulenceConfig = dataclasses.field(default_factory=TurbulenceConfig)

    @property
    def enabled(self) -> bool:
        return self.gust.amplitude > 0 or self.turbulence.enabled


def _stationary_lfilter_state(b: np.ndarray, a: np.ndarray, variance: float, rng: np.random.Generator) -> np.ndarray:
    """A draw of `scipy.signal.lfilter`'s state (transposed direct form II, a[0] = 1) from its stationary
    distribution under white input of `variance`: z[n] = A z[n−1] + B x[n] with A[i, 0] = −a[i+1],
    A[i, i+1] = 1, B = b[1:] − a[1:]·b[0], whose covariance P solves P = A P Aᵀ + variance·B Bᵀ."""
    m = len(a) - 1
    A = np.zeros((m, m))
    A[:, 0] = -a[1:]
    A[:-1, 1:] = np.eye(m - 1)
    B = b[1:] - a[1:] * b[0]
    # (The bilinear method stays accurate for the poles near 1 of a filter sampled far faster than its
    # bandwidth, where the direct one is ill-conditioned.)
    P = scipy.linalg.solve_discrete_lyapunov(A, variance * np.outer(B, B), method="bilinear")
    eigenvalues, eigenvectors = np.linalg.eigh(0.5 * (P + P.T))
    return eigenvectors @ (np.sqrt(np.clip(eigenvalues, 0.0, None)) * rng.standard_normal(m))


def dryden_turbulence(config: TurbulenceConfig, sample_period: float, samples: int) -> np.ndarray:
    """(samples, 3) Dryden turbulence [u, v, w] along x_W, y_W, z_W (m/s) at t = 0, h, 2h, … for the sample
    period h (s): each filter's zero-order-hold discretisation driven by white noise of variance π/h from
    the config's seed, started in its stationary distribution (module docstring). Each component has its
    own random stream, so a longer run begins with the same turbulence as a shorter one."""
    variance = math.pi / sample_period
    turbulence = np.zeros((samples, 3))
    for k, (numerator, denominator) in enumerate(config.transfer_functions()):
        rng = np.random.default_rng([config.seed, TURBULENCE_STREAM, k])
        b, a, _ = scipy.signal.cont2discrete((numerator, denominator), sample_period, method="zoh")
        b = np.ravel(b)  # as long as a (a leading zero: the filters are strictly proper)
        state = _stationary_lfilter_state(b, a, variance, rng)
        noise = rng.normal(0.0, math.sqrt(variance), samples)
        turbulence[:, k], _ = scipy.signal.lfilter(b, a, noise, zi=state)
    return turbulence


class WindSource(LeafSystem):
    """The wind in W: the scenario's constant wind plus the 1-cosine gust and the Dryden turbulence of a
    DisturbanceConfig, sampled every `sample_period` (s; the plant's step).

    Output port ``wind_velocity_W`` (3, m/s), from discrete state: w[n] = w(n·h), held from t_n = n·h until
    the next sample (Drake's discrete-time convention: the update at t_n sets w[n+1]). The turbulence is
    generated at construction for `duration` (s); the source refuses to run past it.
    """

    def __init__(self, wind_W, config: DisturbanceConfig, sample_period: float, duration: float):
        super().__init__()
        self.set_name("wind")
        check_positive("sample_period", sample_period)
        self._wind = np.asarray(wind_W, dtype=float)
        self._gust, self._h = config.gust, sample_period
        self._samples = int(math.ceil(duration / sample_period)) + 2
        self._turbulence = (dryden_turbulence(config.turbulence, sample_period, self._samples)
                            if config.turbulence.enabled else np.zeros((self._samples, 3)))
        self._state = self.DeclareDiscreteState(self.sample(0))
        self.DeclareStateOutputPort("wind_velocity_W", self._state)
        self.DeclarePeriodicDiscreteUpdateEvent(sample_period, 0.0, self._update)

    def sample(self, n: int) -> np.ndarray:
        """w[n] = the wind at t = n·h, m/s."""
        if n >= self._samples:
            raise RuntimeError(f"{self.get_name()}: the turbulence was generated for {self._samples} samples of "
                               f"{self._h} s; the simulation ran past it (t = {n * self._h:.4f} s)")
        return self._wind + self._gust.velocity(n * self._h) + self._turbulence[n]

    def _update(self, context: Context, discrete_state: DiscreteValues) -> None:
        n = round(context.get_time() / self._h)
        discrete_state.get_mutable_vector(self._state).SetFromVector(self.sample(n + 1))
