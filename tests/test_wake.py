"""The horseshoe-vortex wake against closed forms, Kelvin's and Helmholtz's theorems, and its bounds."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from aerobat_drake.aero.wake import (
    BOUND,
    CORE_MODELS,
    SHED,
    STARTING,
    TRAILING,
    WakeConfig,
    WakeHistory,
    build_lattice,
    frontal_plane,
    induced_velocity,
    synthetic_flapping_history,
    vorticity,
    vorticity_frame,
)
from aerobat_drake.config import ConfigError, load_typed
from aerobat_drake.outputs.plotting import plot_vorticity_phase_maps

ALPHA_LAMB_OSEEN = 1.25643  # Lamb–Oseen: radius of peak swirl r_c = sqrt(4 ν t · 1.25643)


def line_vortex_profile(model: str, gamma: float, rc: float, r: np.ndarray):
    """Swirl velocity and vorticity of an infinite straight vortex with the named core (literature forms)."""
    if model == "vatistas2":
        return gamma * r / (2 * np.pi * np.sqrt(rc**4 + r**4)), gamma * rc**4 / (np.pi * (rc**4 + r**4) ** 1.5)
    if model == "scully":
        return gamma * r / (2 * np.pi * (rc**2 + r**2)), gamma * rc**2 / (np.pi * (rc**2 + r**2) ** 2)
    e = np.exp(-ALPHA_LAMB_OSEEN * r**2 / rc**2)
    return gamma / (2 * np.pi * r) * (1 - e), gamma * ALPHA_LAMB_OSEEN / (np.pi * rc**2) * e


def tunnel_history(y_nodes: np.ndarray, gamma: np.ndarray, duration: float, samples: int, speed: float):
    """A straight lifting line along y at x = 0 (one wing, strips between y_nodes), fixed in a tunnel whose
    air moves at `speed` along +x, with steady circulation about +y."""
    t = np.linspace(0.0, duration, samples)
    n = len(gamma)
    bound = np.zeros((samples, n, 2, 3))
    bound[:, :, 0, 1], bound[:, :, 1, 1] = y_nodes[:-1], y_nodes[1:]
    return WakeHistory(t=t, gamma=np.tile(gamma, (samples, 1)), bound_W=bound, air_velocity_W=(speed, 0.0, 0.0),
                       strips_per_wing=n)


@pytest.mark.parametrize("model", CORE_MODELS)
def test_long_straight_segment_is_a_line_vortex(model):
    """Far out Γ/(2πr) (the finite segment's exact Γ/(4πr)·2L/√(L² + r²)); inside, the core's profile."""
    gamma, rc, half = 0.3, 0.01, 10.0
    config = WakeConfig(core_radius=rc, core_model=model)
    start, end = np.array([[0.0, 0.0, -half]]), np.array([[0.0, 0.0, half]])
    r = np.array([0.2, 0.7, 1.0, 2.0, 5.0, 50.0]) * rc
    phi = np.linspace(0.3, 5.0, len(r))
    points = np.stack([r * np.cos(phi), r * np.sin(phi), 0 * r], axis=1)
    u = induced_velocity(points, start, end, [gamma], config)
    swirl, omega_z = line_vortex_profile(model, gamma, rc, r)
    finite = half / np.sqrt(half**2 + r**2)
    e_theta = np.stack([-np.sin(phi), np.cos(phi), 0 * r], axis=1)  # right-handed about +z
    np.testing.assert_allclose(u, (swirl * finite)[:, None] * e_theta, rtol=1e-9, atol=1e-12)
    far = np.array([[200 * rc, 0.0, 0.0]])  # r ≫ r_c and r ≪ L: the ideal line vortex Γ/(2πr)
    u_far = induced_velocity(far, 2e3 * start, 2e3 * end, [gamma], config)
    assert u_far[0, 1] == pytest.approx(gamma / (2 * np.pi * far[0, 0]), rel=5e-5)
    w = vorticity(points[:4], start, end, [gamma], config)
    ends = gamma / (2 * np.pi * half**2)  # bound on the axial field of the segment's two open ends
    np.testing.assert_allclose(w[:, 2], omega_z[:4] * finite[:4], rtol=1e-6, atol=ends)
    np.testing.assert_allclose(w[:, :2], 0.0, atol=1e-9 * omega_z[0])


def semi_infinite_line(points, p0, direction, gamma):
    """Velocity of a straight vortex from p0 to infinity along `direction`: Γ/(4πh)(1 + cos θ), θ the angle
    between the direction and p0 → point."""
    r = points - p0
    along = r @ direction
    perp = r - along[:, None] * direction
    h = np.linalg.norm(perp, axis=1)
    e = np.cross(direction, perp) / h[:, None]
    return (gamma / (4 * np.pi * h) * (1 + along / np.linalg.norm(r, axis=1)))[:, None] * e


def test_horseshoe_from_a_steady_history_matches_closed_form():
    gamma, s, speed = 0.2, 0.1, 10.0
    history = tunnel_history(np.array([-s, s]), np.array([gamma]), duration=5.0, samples=11, speed=speed)
    config = WakeConfig(core_radius=1e-4, max_wake_age=10.0, line_interval=0.5)
    lattice = build_lattice(history, 10, config)
    rng = np.random.default_rng(3)
    points = rng.uniform([-0.3, -0.3, -0.2], [0.5, 0.3, 0.2], size=(40, 3))
    points[:, 2] += np.sign(points[:, 2]) * 0.01  # stay clear of the lines' cores
    a, b, x = np.array([0.0, -s, 0.0]), np.array([0.0, s, 0.0]), np.array([1.0, 0.0, 0.0])
    # Bound segment a → b: Γ/(4πh)(cos θa − cos θb); legs: ∞ → a and b → ∞ downstream (+x).
    ra, rb = points - a, points - b
    e_ab = (b - a) / (2 * s)
    perp = ra - (ra @ e_ab)[:, None] * e_ab
    h = np.linalg.norm(perp, axis=1)
    bound = (gamma / (4 * np.pi * h) * (ra @ e_ab / np.linalg.norm(ra, axis=1) - rb @ e_ab
                                         / np.linalg.norm(rb, axis=1)))[:, None] * np.cross(e_ab, perp) / h[:, None]
    expected = bound + semi_infinite_line(points, b, x, gamma) - semi_infinite_line(points, a, x, gamma)
    u = induced_velocity(points, lattice.start, lattice.end, lattice.strength, config)
    np.testing.assert_allclose(u, expected, rtol=1e-4, atol=1e-6 * np.abs(expected).max())
    assert lattice.line_samples[-1] == 0 and np.isclose(lattice.end[lattice.kind == TRAILING][:, 0].max(), 50.0)


def test_elliptic_loading_gives_uniform_downwash():
    """Prandtl: Γ = Γ0√(1 − (2y/b)²) with its trailing wake induces w = Γ0/(2b) down along the whole line."""
    b, gamma0, n = 0.414, 0.15, 24
    theta = np.linspace(np.pi, 0.0, n + 1)  # cosine-spaced strip edges, y = (b/2)cos θ
    mid = 0.5 * (theta[1:] + theta[:-1])
    history = tunnel_history(0.5 * b * np.cos(theta), gamma0 * np.sin(mid), duration=2.0, samples=21, speed=10.0)
    config = WakeConfig(core_radius=1e-5, max_wake_age=10.0, line_interval=0.1)
    lattice = build_lattice(history, 20, config)
    points = np.stack([0 * mid, 0.5 * b * np.cos(mid), 0 * mid], axis=1)
    u = induced_velocity(points, lattice.start, lattice.end, lattice.strength, config)
    np.testing.assert_allclose(u[:, 2] / (-gamma0 / (2 * b)), 1.0, atol=0.01)
    np.testing.assert_allclose(u[:, :2], 0.0, atol=1e-9)


def flapping_with_random_circulation(seed: int = 7) -> WakeHistory:
    base = synthetic_flapping_history(cycles=1.0, sample_rate=400.0)
    rng = np.random.default_rng(seed)
    gamma = base.gamma * rng.uniform(0.2, 1.8, size=base.gamma.shape) - 0.02 * rng.random(base.gamma.shape)
    return dataclasses.replace(base, gamma=gamma)


@pytest.mark.parametrize("line_interval, max_age", [(2.5e-3, 10.0), (7.5e-3, 0.05)])
def test_kelvin_shed_circulation_cancels_bound_change(line_interval, max_age):
    history = flapping_with_random_circulation()
    config = WakeConfig(line_interval=line_interval, max_wake_age=max_age)
    n = history.gamma.shape[1]
    for k in range(len(history.t)):
        lattice = build_lattice(history, k, config)
        oldest = lattice.line_samples[-1]
        direction = history.bound_W[k, :, 1] - history.bound_W[k, :, 0]  # the logged end 0 → end 1
        sense = np.sign(np.einsum("ij,ij->i", lattice.end - lattice.start, direction[lattice.strip % n]))
        signed = lattice.strength * sense
        for kind, expected in ((BOUND, history.gamma[k]), (SHED, -(history.gamma[k] - history.gamma[oldest])),
                               (STARTING, -history.gamma[oldest])):
            mask = lattice.kind == kind
            total = np.bincount(lattice.strip[mask], weights=signed[mask], minlength=n)
            np.testing.assert_allclose(total, expected, atol=1e-12, err_msg=f"sample {k}, kind {kind}")


def test_helmholtz_no_vortex_line_ends_inside_the_lattice():
    history = flapping_with_random_circulation(seed=11)
    lattice = build_lattice(history, len(history.t) - 1, WakeConfig(line_interval=5e-3))
    vertices, index = np.unique(np.concatenate([lattice.start, lattice.end]), axis=0, return_inverse=True)
    count = len(lattice.strength)
    net = np.bincount(index[:count], weights=lattice.strength, minlength=len(vertices))
    net -= np.bincount(index[count:], weights=lattice.strength, minlength=len(vertices))
    np.testing.assert_allclose(net, 0.0, atol=1e-12)
    assert len(vertices) == len(lattice.line_samples) * 2 * 9


@pytest.mark.parametrize("model", CORE_MODELS)
def test_vorticity_is_the_curl_of_the_velocity(model):
    config = WakeConfig(core_radius=0.02, core_model=model)
    rng = np.random.default_rng(5)
    start = rng.normal(size=(6, 3)) * 0.1
    end = start + rng.normal(size=(6, 3)) * 0.1
    strength = rng.normal(size=6)
    points = rng.normal(size=(30, 3)) * 0.12
    step = 1e-6
    curl = np.zeros_like(points)
    for j in range(3):
        offset = np.zeros(3)
        offset[j] = step
        du = (induced_velocity(points + offset, start, end, strength, config)
              - induced_velocity(points - offset, start, end, strength, config)) / (2 * step)
        i, k = (j + 1) % 3, (j + 2) % 3  # ω = ∇ × u: ∂u_i/∂x_j enters ω_k with +1, ∂u_k/∂x_j ω_i with −1
        curl[:, k] += du[:, i]
        curl[:, i] -= du[:, k]
    omega = vorticity(points, start, end, strength, config)
    np.testing.assert_allclose(omega, curl, atol=1e-6 * np.abs(omega).max())


def test_frontal_plane_flux_equals_the_trailing_circulation():
    """Stokes: the vorticity crossing a plane behind the wing on one side of mid-span is the circulation at
    mid-span; over the whole plane it is zero."""
    b, gamma0, n, speed = 0.4, 0.1, 16, 5.0
    theta = np.linspace(np.pi, 0.0, n + 1)
    gamma = gamma0 * np.sin(0.5 * (theta[1:] + theta[:-1]))
    history = tunnel_history(0.5 * b * np.cos(theta), gamma, duration=0.4, samples=81, speed=speed)
    history = dataclasses.replace(history, p_WB=np.zeros((81, 3)))
    config = WakeConfig(core_radius=0.015, max_wake_age=1.0, line_interval=5e-3, grid_points=161,
                        grid_right=[-0.3, 0.3], grid_up=[-0.2, 0.2], plane_offset=-0.5)
    frame = vorticity_frame(history, 80, config)
    plane = frame.plane
    np.testing.assert_allclose(plane.e_forward_W, [-1.0, 0.0, 0.0])  # the wing moves upstream through the air
    np.testing.assert_allclose(plane.origin_W, [0.5, 0.0, 0.0], atol=1e-12)
    area = (plane.right[1] - plane.right[0]) * (plane.up[1] - plane.up[0])
    omega_x = frame.vorticity_W[..., 0]
    y = plane.points_W()[..., 1]
    left_side = (omega_x * (y > 0)).sum() * area  # trailing vortices point downstream (+x) on y > 0
    assert left_side == pytest.approx(gamma[n // 2], rel=0.01)
    assert abs(omega_x.sum() * area) < 0.01 * gamma0
    assert frame.rings_left_out > 0


def test_cutoff_leaves_out_only_negligible_vorticity():
    history = synthetic_flapping_history(cycles=1.0)
    k = len(history.t) - 1
    coarse = dict(grid_points=60)
    near = vorticity_frame(history, k, WakeConfig(**coarse))
    full = vorticity_frame(history, k, WakeConfig(cutoff_core_radii=1e9, **coarse))
    assert near.rings_left_out > 0 and full.rings_left_out == 0 and near.segments < full.segments
    assert np.abs(near.magnitude - full.magnitude).max() < 1e-3 * full.magnitude.max()


def test_caps_on_wake_age_line_interval_and_segments():
    history = synthetic_flapping_history(cycles=2.0)  # 1 kHz samples
    k = len(history.t) - 1
    lattice = build_lattice(history, k, WakeConfig(max_wake_age=0.05, line_interval=2e-3))
    ages = history.t[k] - history.t[lattice.line_samples]
    assert ages.max() <= 0.05 + 1e-12 and ages.max() > 0.05 - 2e-3
    np.testing.assert_allclose(np.diff(ages[1:]), 2e-3, atol=1e-12)
    assert lattice.dropped_lines == 0
    per_line = 16 + 2 * 9  # spanwise segments of a line and trailing segments of an interval
    cap = 2 * 16 + 10 * per_line + 5
    capped = build_lattice(history, k, WakeConfig(max_segments=cap))
    assert len(capped.strength) <= cap and len(capped.line_samples) == 11
    assert capped.dropped_lines == 100 - 10  # one 10 Hz cycle of 1 kHz lines is 100 intervals
    frame = vorticity_frame(history, k, WakeConfig(max_segments=cap, grid_points=10))
    assert frame.dropped_lines == 90
    with pytest.raises(ConfigError, match="max_segments"):
        build_lattice(history, k, WakeConfig(max_segments=50))


@pytest.mark.parametrize("field, value", [("core_radius", -0.01), ("core_model", "rankine"),
                                          ("grid_right", [0.3, -0.3]), ("grid_up", [0.1]),
                                          ("grid_points", 2.5), ("max_wake_age", 0.0)])
def test_bad_config_names_the_field(field, value):
    config = dataclasses.replace(WakeConfig(), **{field: value})
    with pytest.raises(ConfigError, match=rf"wake\.{field}"):
        config.validate("wake")


def test_yaml_config_loads_and_rejects_unknown_keys():
    config = load_typed(WakeConfig, data="core_radius: 0.005\ngrid_right: [-0.2, 0.25]\n", path="wake")
    assert config.core_radius == 0.005 and config.grid_right == [-0.2, 0.25]
    with pytest.raises(ConfigError, match=r"wake\.core_radii"):
        load_typed(WakeConfig, data="core_radii: 0.005\n", path="wake")


def test_history_from_vector_logs_and_shape_errors():
    history = synthetic_flapping_history(cycles=0.2)
    k, n = history.gamma.shape
    sense = np.where(np.arange(n) < 8, -1.0, 1.0)
    bound_data = np.empty((6 * n, k))
    for strip in range(n):
        for end in range(2):
            bound_data[6 * strip + 3 * end:6 * strip + 3 * end + 3] = history.bound_W[:, strip, end].T
    logged = WakeHistory.from_log(history.t, history.gamma.T * sense[:, None], bound_data,
                                  p_WB_data=history.p_WB.T, bound_vortex_sense=sense)
    for name in ("gamma", "bound_W", "p_WB", "air_velocity_W"):
        np.testing.assert_array_equal(getattr(logged, name), getattr(history, name))
    with pytest.raises(ValueError, match="bound_W"):
        WakeHistory(t=history.t, gamma=history.gamma, bound_W=history.bound_W[:, :15])
    with pytest.raises(ValueError, match="strips_per_wing"):
        WakeHistory(t=history.t, gamma=history.gamma, bound_W=history.bound_W, strips_per_wing=5)
    with pytest.raises(ValueError, match="increasing"):
        WakeHistory(t=history.t[::-1], gamma=history.gamma, bound_W=history.bound_W)


def test_frontal_plane_follows_the_body_behind_the_tips():
    history = synthetic_flapping_history(cycles=1.0, flight_speed=2.0, chord_offset=-0.08)
    k = 60
    plane = frontal_plane(history, k, WakeConfig(plane_offset=-0.02))
    np.testing.assert_allclose(plane.e_forward_W, [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(plane.e_right_W, [0, -1, 0], atol=1e-12)
    np.testing.assert_allclose(plane.origin_W, [2.0 * history.t[k] - 0.10, 0.0, 0.0], atol=1e-9)
    outline = vorticity_frame(history, k, WakeConfig(grid_points=5)).outline
    left, right = outline  # the left wing (+y of W) is on the viewer's left, seen from behind
    assert np.all(left[:, 0] < 0) and np.all(right[:, 0] > 0)
    np.testing.assert_allclose(outline[..., 1], 0.05 * math.cos(2 * math.pi * 10 * history.t[k]), atol=1e-12)


def test_phase_maps_render_to_png(tmp_path):
    history = synthetic_flapping_history(cycles=2.0, sample_rate=500.0)
    path = tmp_path / "vorticity_phase_maps.png"
    figure = plot_vorticity_phase_maps(history, 0.1, path, panels=4, columns=2,
                                       config=WakeConfig(grid_points=24, line_interval=4e-3))
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    panels = [ax for ax in figure.axes if ax.collections]
    assert len(panels) == 4 + 1  # four maps and the colour bar
    assert all(len(ax.lines) == 2 for ax in panels[:4])  # both wings outlined
    assert not list(tmp_path.glob(".*"))  # no temporary file left behind
