"""Σ_Aero's per-step strip arithmetic, compiled with Numba: the airflow at the strips, the Wagner equations'
matrices, one RK4 step of the lag states, and the strip loads summed into body wrenches.

`IndicialAero` (indicial_aero.py) calls these once per plant step; the formulas are those of indicial_aero.py's module
docstring. On the robot's 16 strips each is a few hundred floating-point operations, so written as NumPy
expressions they cost far more in per-call overhead (tens of small temporaries) than in arithmetic; as
compiled loops they take a few microseconds. Arrays are float64 and C-contiguous; N strips on K bodies.
The first call in a process compiles them (a few seconds; Numba caches the machine code beside this file
when it can write there).
"""

import math

import numba
import numpy as np

LIFT_LAW_CODES = {"normal_velocity": 0, "linear": 1, "limited": 2, "flat_plate": 3, "fitted": 4}
"""`AeroConfig.high_alpha_model` → the integer `strip_airflow` takes."""


@numba.njit(cache=True)
def _body_velocity_in_body(X, V, wind, k):
    """ω_WL and v_WLo − v_wind of body k (of `X`, `V` as `strip_airflow` takes them), expressed in L (Rᵀ·)."""
    w = np.zeros(3)
    v = np.zeros(3)
    for a in range(3):
        for b in range(3):
            w[a] += X[k, b, a] * V[k, b]
            v[a] += X[k, b, a] * (V[k, 3 + b] - wind[b])
    return w, v


@numba.njit(cache=True)
def strip_airflow(X, V, wind, slot, p_LQ, e_c, e_n, law, lift_slope, law_parameters, drag_parameters):
    """The airflow at each strip's quarter-chord point Q.

    Args:
        X: (K, 3, 4) [R_WL | p_WL] of the strip-carrying bodies.
        V: (K, 6) their spatial velocities [ω_WL; v_WLo] in W, rad/s and m/s.
        wind: (3,) wind velocity in W, m/s.
        slot: (N,) each strip's body, a row of X and V.
        p_LQ: (N, 3) the strips' quarter-chord points Q in their bodies' frames L, m.
        e_c: (N, 3) the strips' chordwise unit vectors (to the leading edge) in L.
        e_n: (N, 3) the strips' normal unit vectors in L.
        law: LIFT_LAW_CODES of the high-α model; lift_slope a0, 1/rad.
        law_parameters: (5,) cl_max, then the fitted law's k0, k1, k2, k3 (k3 in rad).
        drag_parameters: (N, 4) per strip ½ρcΔy·d0, ½ρcΔy·d1, d2, d3 (rad) of C_D = d0 − d1 cos(d2|α_w| + d3).

    Returns:
        u_c, u_n (N,) the air-relative velocity's chordwise and normal components, m/s; U (N,) m/s;
        α (N,) in (−π, π] and α̂ = c_qs/a0 (N,), rad; drag_factor ½ρcΔy·C_D·U (N,), kg/s; and whether
        every input was finite.
    """
    n = slot.shape[0]
    u_c, u_n = np.empty(n), np.empty(n)
    speed, alpha, alpha_hat, drag_factor = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    finite = True
    for j in range(X.shape[0]):
        for r in range(3):
            finite = finite and math.isfinite(X[j, r, 0] + X[j, r, 1] + X[j, r, 2] + X[j, r, 3])
        for r in range(6):
            finite = finite and math.isfinite(V[j, r])
    finite = finite and math.isfinite(wind[0] + wind[1] + wind[2])
    cl_max = law_parameters[0]
    for i in range(n):
        w, v = _body_velocity_in_body(X, V, wind, slot[i])
        p = p_LQ[i]
        vq0 = v[0] + w[1] * p[2] - w[2] * p[1]
        vq1 = v[1] + w[2] * p[0] - w[0] * p[2]
        vq2 = v[2] + w[0] * p[1] - w[1] * p[0]
        uc = vq0 * e_c[i, 0] + vq1 * e_c[i, 1] + vq2 * e_c[i, 2]
        un = vq0 * e_n[i, 0] + vq1 * e_n[i, 1] + vq2 * e_n[i, 2]
        u_c[i], u_n[i] = uc, un
        U = math.hypot(uc, un)
        a_i = math.atan2(-un, uc)
        a_w = a_i - math.pi * np.rint(a_i / math.pi)
        if law == 0:
            c_qs = lift_slope * math.sin(a_i)
        elif law == 1:
            c_qs = lift_slope * a_w
        elif law == 2:
            c_qs = min(max(lift_slope * a_w, -cl_max), cl_max)
        elif law == 3:
            c_qs = cl_max * math.sin(2.0 * a_w)
        else:
            c_qs = math.copysign(1.0, a_w) * (law_parameters[1] + law_parameters[2]
                                              * math.sin(law_parameters[3] * abs(a_w) + law_parameters[4]))
            if a_w == 0.0:
                c_qs = 0.0  # np.sign(0) = 0, as the law's odd extension
        speed[i], alpha[i], alpha_hat[i] = U, a_i, c_qs / lift_slope
        d = drag_parameters[i]
        drag_factor[i] = (d[0] - d[1] * math.cos(d[2] * abs(a_w) + d[3])) * U
    return u_c, u_n, speed, alpha, alpha_hat, drag_factor, finite


@numba.njit(cache=True)
def wagner_equations(speed, alpha_hat, phi0, downwash_matrix, wagner_gain, wagner_rate):
    """ξ̇ = M ξ + c at this airflow, ξ = [x1; x2]: with K = downwash matrix · diag(U),
    ẋ_k = (2b_k/c)·(A_k (U α̂ − φ0 K α̂ − K (x1 + x2)) − U x_k).

    Args:
        speed: (N,) U, m/s.
        alpha_hat: (N,) α̂, rad.
        phi0: φ0 = 1 − A1 − A2.
        downwash_matrix: (N, N) the lifting line's map r ↦ w.
        wagner_gain: (2, N) 2 b_k A_k / c_i, 1/m.
        wagner_rate: (2, N) 2 b_k / c_i, 1/m.
    Returns M (2N, 2N), 1/s, and c (2N,), rad/s.
    """
    n = speed.shape[0]
    M = np.zeros((2 * n, 2 * n))
    c = np.empty(2 * n)
    for i in range(n):
        k_alpha = 0.0
        for l in range(n):
            k_il = downwash_matrix[i, l] * speed[l]
            k_alpha += k_il * phi0 * alpha_hat[l]
            for k in range(2):
                g = -wagner_gain[k, i] * k_il
                M[k * n + i, l] += g
                M[k * n + i, n + l] += g
        for k in range(2):
            M[k * n + i, k * n + i] -= wagner_rate[k, i] * speed[i]
            c[k * n + i] = wagner_gain[k, i] * (speed[i] * alpha_hat[i] - k_alpha)
    return M, c


@numba.njit(cache=True)
def strip_airflow_and_wagner_equations(X, V, wind, slot, p_LQ, e_c, e_n, law, lift_slope, law_parameters,
                                       drag_parameters, phi0, downwash_matrix, wagner_gain, wagner_rate):
    """`strip_airflow` and then `wagner_equations` at that airflow, in one call: the airflow's seven results
    followed by M and c."""
    u_c, u_n, speed, alpha, alpha_hat, drag_factor, finite = strip_airflow(
        X, V, wind, slot, p_LQ, e_c, e_n, law, lift_slope, law_parameters, drag_parameters)
    M, c = wagner_equations(speed, alpha_hat, phi0, downwash_matrix, wagner_gain, wagner_rate)
    return u_c, u_n, speed, alpha, alpha_hat, drag_factor, finite, M, c


@numba.njit(cache=True)
def rk4_linear_step(M, c, x, h):
    """x + h (I + hM/2 + (hM)²/6 + (hM)³/24)(M x + c): one classical RK4 step of ẋ = M x + c with M and c
    constant over the step (h in s)."""
    m = x.shape[0]
    term = M @ x + c
    increment = term.copy()
    for order in (2.0, 3.0, 4.0):
        term = (h / order) * (M @ term)
        increment += term
    out = np.empty(m)
    for a in range(m):
        out[a] = x[a] + h * increment[a]
    return out


@numba.njit(cache=True)
def strip_loads(gamma_matrix, downwash_matrix, phi0, alpha_hat, xi, speed, u_c, u_n, drag_factor, lift_factor,
                X, slot, p_LQ, e_c, e_n):
    """The lifting line's Γ and downwash, the strip lifts and forces, and one wrench per body.

    Args:
        gamma_matrix: (N, N) the lifting line's map r ↦ Γ, r_i = U_i (φ0 α̂_i + x1_i + x2_i).
        downwash_matrix: (N, N) the lifting line's map r ↦ w.
        xi: (2N,) the lag states [x1; x2]; lift_factor (N,) ρΔy, kg/m²; the airflow as `strip_airflow` returns it.
        X: the bodies' poses, as in `strip_airflow`.
        slot: the strips' bodies, as in `strip_airflow`.
        p_LQ: the strips' quarter-chord points, as in `strip_airflow`.
        e_c: the strips' chordwise unit vectors, as in `strip_airflow`.
        e_n: the strips' normal unit vectors, as in `strip_airflow`.

    Returns:
        Γ (N,) m²/s; w (N,) m/s; lift ρUΓΔy (N,) N; a_c, a_n (N,) the force components along e_c and e_n, N
        (a_c = −ρΔyΓ u_n − ½ρcΔy C_D U u_c, a_n = ρΔyΓ u_c − ½ρcΔy C_D U u_n); wrench_W (K, 2, 3):
        per body the torque about its origin and the force, both in W (N·m, N); and whether ξ was finite.
    """
    n = speed.shape[0]
    finite = True
    for a in range(2 * n):
        finite = finite and math.isfinite(xi[a])
    r = np.empty(n)
    for l in range(n):
        r[l] = speed[l] * (phi0 * alpha_hat[l] + xi[l] + xi[n + l])
    gamma, downwash = gamma_matrix @ r, downwash_matrix @ r
    return (gamma, downwash) + circulation_loads(gamma, speed, u_c, u_n, drag_factor, lift_factor, X, slot, p_LQ,
                                                 e_c, e_n) + (finite,)


@numba.njit(cache=True)
def circulation_loads(gamma, speed, u_c, u_n, drag_factor, lift_factor, X, slot, p_LQ, e_c, e_n):
    """The strip lifts and forces of the circulation Γ (N,) with the drag, and one wrench per body: lift, a_c,
    a_n and wrench_W as `strip_loads` returns them."""
    n = speed.shape[0]
    lift, a_c, a_n = np.empty(n), np.empty(n), np.empty(n)
    wrench_L = np.zeros((X.shape[0], 2, 3))
    for i in range(n):
        rho_gamma = lift_factor[i] * gamma[i]
        lift[i] = rho_gamma * speed[i]
        a_c[i] = -rho_gamma * u_n[i] - drag_factor[i] * u_c[i]
        a_n[i] = rho_gamma * u_c[i] - drag_factor[i] * u_n[i]
        f = a_c[i] * e_c[i] + a_n[i] * e_n[i]
        p = p_LQ[i]
        k = slot[i]
        wrench_L[k, 0, 0] += p[1] * f[2] - p[2] * f[1]
        wrench_L[k, 0, 1] += p[2] * f[0] - p[0] * f[2]
        wrench_L[k, 0, 2] += p[0] * f[1] - p[1] * f[0]
        for a in range(3):
            wrench_L[k, 1, a] += f[a]
    return lift, a_c, a_n, _wrenches_in_world(wrench_L, X)


@numba.njit(cache=True)
def _wrenches_in_world(wrench_L, X):
    """(K, 2, 3) torques and forces expressed in each body's frame L → expressed in W (R_WL ·)."""
    wrench_W = np.zeros_like(wrench_L)
    for k in range(X.shape[0]):
        for row in range(2):
            for a in range(3):
                wrench_W[k, row, a] = (X[k, a, 0] * wrench_L[k, row, 0] + X[k, a, 1] * wrench_L[k, row, 1]
                                       + X[k, a, 2] * wrench_L[k, row, 2])
    return wrench_W


@numba.njit(cache=True)
def rk4_step_and_loads(M, c, xi, h, gamma_matrix, downwash_matrix, phi0, alpha_hat, speed, u_c, u_n, drag_factor,
                       lift_factor, X, slot, p_LQ, e_c, e_n):
    """`rk4_linear_step` of the lag states over h (s), then `strip_loads` with the stepped states, in one call:
    the stepped ξ followed by the loads' results."""
    stepped = rk4_linear_step(M, c, xi, h)
    return (stepped,) + strip_loads(gamma_matrix, downwash_matrix, phi0, alpha_hat, stepped, speed, u_c, u_n,
                                    drag_factor, lift_factor, X, slot, p_LQ, e_c, e_n)


# ----- The options of AeroConfig beyond the paper's model: the unsteady lifting line's wake states, the induced
# drag and the strips' added mass. The paper's model keeps the kernels above; these call the same building blocks.
# Their arrays that do not change come last, in one order, so that IndicialAero passes them as one tuple.

@numba.njit(cache=True)
def strip_rotation_rates(X, V, slot, e_c, e_a):
    """Each strip's body's angular velocity ω_WL about the strip's pitch axis e_a = e_c × e_n (q, nose up
    positive) and about its chord e_c (ω_c: a flapping strip's), rad/s: (2, N) [q; ω_c]."""
    w_L = np.zeros((X.shape[0], 3))
    for k in range(X.shape[0]):
        for a in range(3):
            for b in range(3):
                w_L[k, a] += X[k, b, a] * V[k, b]
    n = slot.shape[0]
    rates = np.empty((2, n))
    for i in range(n):
        w = w_L[slot[i]]
        rates[0, i] = w[0] * e_a[i, 0] + w[1] * e_a[i, 1] + w[2] * e_a[i, 2]
        rates[1, i] = w[0] * e_c[i, 0] + w[1] * e_c[i, 1] + w[2] * e_c[i, 2]
    return rates


@numba.njit(cache=True)
def wake_lag_equations(speed, alpha_hat, phi0, wagner_gain, wagner_rate, wake_downwash, wake_fit, wake_fit_downwash,
                       wake_rate):
    """ξ̇ = M ξ + c of the unsteady lifting line, ξ = [x1; x2; ζ] (N, N, m): the Wagner states driven by the
    downwash w = W ζ of the lagged wake coefficients ζ, and ζ̇_n = λ_n (G_n − ζ_n), G the Fourier coefficients
    of the strips' circulation Γ = ½a0c (r − φ0 w), r = U (φ0 α̂ + x1 + x2), λ_n = wake_rate_n · mean(U).

    Args:
        speed: as in `wagner_equations`.
        alpha_hat: as in `wagner_equations`.
        phi0: as in `wagner_equations`.
        wagner_gain: as in `wagner_equations`.
        wagner_rate: as in `wagner_equations`.
        wake_downwash: (N, m) W, the downwash of the Fourier coefficients, 1/m.
        wake_fit: (m, N) P, the Fourier coefficients of ½a0c·(r − φ0 w), so that G = P (r − φ0 W ζ), m.
        wake_fit_downwash: (m, m) φ0 P W.
        wake_rate: (m,) λ_n / mean(U), 1/m.
    Returns M (2N + m, 2N + m), 1/s, and c (2N + m,), rad/s and m/s².
    """
    n, m = speed.shape[0], wake_rate.shape[0]
    M = np.zeros((2 * n + m, 2 * n + m))
    c = np.zeros(2 * n + m)
    for i in range(n):
        for k in range(2):
            M[k * n + i, k * n + i] = -wagner_rate[k, i] * speed[i]
            for l in range(m):
                M[k * n + i, 2 * n + l] = -wagner_gain[k, i] * wake_downwash[i, l]
            c[k * n + i] = wagner_gain[k, i] * speed[i] * alpha_hat[i]
    mean_speed = np.mean(speed)
    for a in range(m):
        rate = wake_rate[a] * mean_speed
        row = 2 * n + a
        for i in range(n):
            g = rate * wake_fit[a, i] * speed[i]
            M[row, i] = g
            M[row, n + i] = g
            c[row] += g * phi0 * alpha_hat[i]
        for b in range(m):
            M[row, 2 * n + b] = -rate * wake_fit_downwash[a, b]
        M[row, row] -= rate
    return M, c


@numba.njit(cache=True)
def strip_airflow_and_lag_equations(X, V, wind, slot, p_air, e_c, e_n, law, lift_slope, law_parameters,
                                    drag_parameters, phi0, downwash_matrix, wagner_gain, wagner_rate, wake_downwash,
                                    wake_fit, wake_fit_downwash, wake_rate, e_a, mid_offset):
    """`strip_airflow` at the points `p_air`, then the lag equations (`wake_lag_equations` if `wake_rate` is
    not empty, else `wagner_equations`) and, if `mid_offset` is not empty (added mass), the mid-chord normal
    velocities u_n + d q (d = `mid_offset`, the mid-chord's place along e_c from p_air, m) and the rotation
    rates [q; ω_c] (`strip_rotation_rates`): the airflow's seven results, M and c, and those two (empty
    without added mass)."""
    u_c, u_n, speed, alpha, alpha_hat, drag_factor, finite = strip_airflow(
        X, V, wind, slot, p_air, e_c, e_n, law, lift_slope, law_parameters, drag_parameters)
    if wake_rate.shape[0] > 0:
        M, c = wake_lag_equations(speed, alpha_hat, phi0, wagner_gain, wagner_rate, wake_downwash, wake_fit,
                                  wake_fit_downwash, wake_rate)
    else:
        M, c = wagner_equations(speed, alpha_hat, phi0, downwash_matrix, wagner_gain, wagner_rate)
    if mid_offset.shape[0] > 0:
        rates = strip_rotation_rates(X, V, slot, e_c, e_a)
        normal_velocity = u_n + mid_offset * rates[0]
    else:
        normal_velocity, rates = np.empty(0), np.empty((2, 0))
    return u_c, u_n, speed, alpha, alpha_hat, drag_factor, finite, M, c, normal_velocity, rates


@numba.njit(cache=True)
def option_loads(gamma, speed, alpha_hat, u_c, rates, memory, X, slot, p_LQ, e_c, e_n, lift_factor, circulation_slope,
                 added_inertia, chord, e_a, a_c, a_n, a_a, wrench_W):
    """Adds the options' loads of each strip to its components `a_c`, `a_n`, `a_a` (along e_c, e_n, e_a) and its
    body's wrench `wrench_W` (in place):

    * the induced drag, if `circulation_slope` ½a0c (N,, m) is not empty: the lift turned from the strip's
      own velocity to its effective one, whose normal component is −Uα_e = −Γ/(½a0c), by a force
      −ρΔyΓ (Uα̂ − Γ/(½a0c)) along e_c (at a steady state −ρΔyΓw, Prandtl's);
    * the added mass, if `added_inertia` m = ρπc²Δy/4 (N,, kg) is not empty: at the mid-chord, a quarter chord
      behind Q, the force −d(m u_n e_n)/dt = −m du_n/dt e_n − m u_n (ω_c e_a − q e_c) (ω × e_n, with the rotation
      rates `rates` [q; ω_c]), and about the mid-chord the moment −m (c/4) u_c q − m (c²/32) dq/dt along e_a;
      `memory` (4N) holds u_n at the mid-chord, q, du_n/dt and dq/dt (m/s, rad/s, m/s², rad/s²).
    """
    n = slot.shape[0]
    induced, added = circulation_slope.shape[0] > 0, added_inertia.shape[0] > 0
    wrench_L = np.zeros_like(wrench_W)
    for i in range(n):
        chordwise = normal = spanwise = couple_a = couple_n = 0.0
        if induced:
            chordwise = -lift_factor[i] * gamma[i] * (speed[i] * alpha_hat[i] - gamma[i] / circulation_slope[i])
        if added:
            quarter, m, u_n, q = 0.25 * chord[i], added_inertia[i], memory[i], rates[0, i]
            normal = -m * memory[2 * n + i]
            chordwise += m * u_n * q
            spanwise = -m * u_n * rates[1, i]
            # About Q: the moment about the mid-chord, and those of its normal and spanwise forces a quarter
            # chord behind Q ((−¼c e_c) × e_n = ¼c e_a, (−¼c e_c) × e_a = ¼c e_n).
            couple_a = -m * (quarter * u_c[i] * q + 0.5 * quarter * quarter * memory[3 * n + i]) - quarter * normal
            couple_n = quarter * spanwise
        a_c[i] += chordwise
        a_n[i] += normal
        a_a[i] += spanwise
        f = chordwise * e_c[i] + normal * e_n[i] + spanwise * e_a[i]
        couple = couple_a * e_a[i] + couple_n * e_n[i]
        p = p_LQ[i]
        k = slot[i]
        wrench_L[k, 0, 0] += p[1] * f[2] - p[2] * f[1] + couple[0]
        wrench_L[k, 0, 1] += p[2] * f[0] - p[0] * f[2] + couple[1]
        wrench_L[k, 0, 2] += p[0] * f[1] - p[1] * f[0] + couple[2]
        for a in range(3):
            wrench_L[k, 1, a] += f[a]
    wrench_W += _wrenches_in_world(wrench_L, X)


@numba.njit(cache=True)
def lag_state_loads(state, alpha_hat, speed, u_c, u_n, drag_factor, X, rates, gamma_matrix, downwash_matrix,
                    wake_gamma, wake_downwash, phi0, lift_factor, slot, p_LQ, e_c, e_n, circulation_slope,
                    added_inertia, chord, e_a):
    """`strip_loads` for the options. `state` = [x1; x2; ζ; memory]: the lag states (ζ the m = wake_gamma's
    columns wake states of the unsteady lifting line, none without it) and, with added mass, its memory (4N:
    the mid-chord normal velocities and pitch rates at the last step, then du_n/dt and dq/dt). Γ = Γ_r r + Γ_ζ ζ
    and w = W_r r + W_ζ ζ (`wake_gamma` Γ_ζ, `wake_downwash` W_ζ, (N, m)), then `circulation_loads` and
    `option_loads`. Returns what `strip_loads` returns (finite: of the lag states), with the force components
    along e_a after a_n."""
    n, m = speed.shape[0], wake_gamma.shape[1]
    finite = True
    for a in range(2 * n + m):
        finite = finite and math.isfinite(state[a])
    r = np.empty(n)
    for l in range(n):
        r[l] = speed[l] * (phi0 * alpha_hat[l] + state[l] + state[n + l])
    gamma, downwash = gamma_matrix @ r, downwash_matrix @ r
    if m > 0:
        zeta = np.ascontiguousarray(state[2 * n:2 * n + m])
        gamma += wake_gamma @ zeta
        downwash += wake_downwash @ zeta
    lift, a_c, a_n, wrench_W = circulation_loads(gamma, speed, u_c, u_n, drag_factor, lift_factor, X, slot, p_LQ,
                                                 e_c, e_n)
    a_a = np.zeros(n)
    option_loads(gamma, speed, alpha_hat, u_c, rates, state[2 * n + m:], X, slot, p_LQ, e_c, e_n, lift_factor,
                 circulation_slope, added_inertia, chord, e_a, a_c, a_n, a_a, wrench_W)
    return gamma, downwash, lift, a_c, a_n, a_a, wrench_W, finite


@numba.njit(cache=True)
def rk4_step_and_lag_state_loads(M, c, state, h, alpha_hat, speed, u_c, u_n, drag_factor, X, normal_velocity,
                                 rates, gamma_matrix, downwash_matrix, wake_gamma, wake_downwash, phi0,
                                 lift_factor, slot, p_LQ, e_c, e_n, circulation_slope, added_inertia, chord, e_a):
    """`rk4_linear_step` of the lag states (the first M.shape[0] entries of `state`) over h (s); with added
    mass the memory stepped (the accelerations are the backward differences over h of the mid-chord normal
    velocities and the pitch rates since the last step); then `lag_state_loads`. Returns the stepped state,
    the body wrenches and whether the lag states were finite."""
    nx, n = M.shape[0], speed.shape[0]
    stepped = state.copy()
    stepped[:nx] = rk4_linear_step(M, c, np.ascontiguousarray(state[:nx]), h)
    if added_inertia.shape[0] > 0:
        for i in range(n):
            stepped[nx + 2 * n + i] = (normal_velocity[i] - state[nx + i]) / h
            stepped[nx + 3 * n + i] = (rates[0, i] - state[nx + n + i]) / h
            stepped[nx + i] = normal_velocity[i]
            stepped[nx + n + i] = rates[0, i]
    loads = lag_state_loads(stepped, alpha_hat, speed, u_c, u_n, drag_factor, X, rates, gamma_matrix,
                            downwash_matrix, wake_gamma, wake_downwash, phi0, lift_factor, slot, p_LQ, e_c, e_n,
                            circulation_slope, added_inertia, chord, e_a)
    return stepped, loads[6], loads[7]
