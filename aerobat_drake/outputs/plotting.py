"""Figures of a run, drawn with matplotlib's Agg canvas (no window, no pyplot state).

Each function draws one figure from a run's logs, returns the `matplotlib.figure.Figure`, and, given a
path, writes it atomically (a temporary file renamed into place). Units on the axes are SI, angles in
degrees.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import NullFormatter
from pydrake.math import RollPitchYaw

from aerobat_drake.aero import wake
from aerobat_drake.io import write_with
from aerobat_drake.robot.model_file import ModelConfig
from aerobat_drake.robot.planform import WingPlanform


def _new_figure(width: float, height: float) -> Figure:
    figure = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def save_figure(figure: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Writes `figure` to `path` (format from its suffix) atomically."""
    return write_with(path, lambda temporary: figure.savefig(temporary, dpi=dpi, format=Path(path).suffix[1:]))


def plot_vorticity_phase_maps(history: wake.WakeHistory, cycle_start: float, path: str | Path | None = None, *,
                              period: float = 0.1, panels: int = 8, columns: int = 4,
                              config: wake.WakeConfig | None = None, vmax: float | None = None,
                              title: str | None = None) -> Figure:
    """The paper's Fig. 7: |ω| (rad/s) of the wake on the frontal plane near the wing tips at `panels`
    phases of the flap cycle starting at `cycle_start` (s, of length `period`), viewed from behind, with
    each wing's bound-vortex line (root to tip) in black. One colour scale for all panels: `vmax` (rad/s),
    or the 99.5th percentile of all panels; pass the same `vmax` to compare two cycles (before and during
    the bank)."""
    config = config or wake.WakeConfig()
    frames = [wake.vorticity_frame(history, int(k), config)
              for k in wake.cycle_samples(history, cycle_start, period, panels)]
    if vmax is None:
        vmax = float(np.percentile(np.stack([f.magnitude for f in frames]), 99.5)) or 1.0
    rows = -(-panels // columns)
    figure = _new_figure(2.6 * columns + 1.0, 2.3 * rows + 0.6)
    axes = figure.subplots(rows, columns, sharex=True, sharey=True, squeeze=False)
    mesh = None
    for index, ax in enumerate(axes.flat):
        if index >= len(frames):
            ax.set_visible(False)
            continue
        frame = frames[index]
        mesh = ax.pcolormesh(frame.plane.right, frame.plane.up, frame.magnitude, shading="nearest",
                             cmap="viridis", vmin=0.0, vmax=vmax, rasterized=True)
        for wing_line in frame.outline:
            ax.plot(wing_line[:, 0], wing_line[:, 1], color="black", linewidth=2.0)
        stroke = "downstroke" if frame.tip_up_rate < 0 else "upstroke"
        ax.set_title(f"t = {frame.time:.3f} s ({(frame.time - cycle_start) / period:.2f} T), {stroke}",
                     fontsize=8)
        ax.set_aspect("equal")
        if index % columns == 0:
            ax.set_ylabel("up (m)")
        if index >= len(frames) - columns:
            ax.set_xlabel("right of body (m)")
    figure.colorbar(mesh, ax=axes, label="vorticity magnitude |ω| (rad/s)", shrink=0.9)
    dropped = sum(f.dropped_lines for f in frames)
    heading = title or f"Wake vorticity near the wing tips, cycle from t = {cycle_start:.2f} s (view from behind)"
    if dropped:
        heading += f" [{dropped} wake lines dropped by the segment cap]"
    figure.suptitle(heading, fontsize=10)
    if path is not None:
        save_figure(figure, path)
    return figure


def plot_wing_angles(times: np.ndarray, wing_angles: np.ndarray, regulator_lengths: np.ndarray | None = None,
                     path: str | Path | None = None) -> Figure:
    """Shoulder and elbow angles (and the regulator lengths, if given), left against right, vs time.

    Args:
        times: sample times, s.
        wing_angles: (T, 4) [left shoulder, left elbow, right shoulder, right elbow], rad.
        regulator_lengths: (T, 6) [left L3b, L5a, L5b, right L3b, L5a, L5b], m.
    """
    rows = 2 if regulator_lengths is None else 5
    figure = _new_figure(9.0, 2.0 * rows)
    axes = figure.subplots(rows, 1, sharex=True)
    for k, name in enumerate(("shoulder", "elbow (relative to humerus)")):
        axes[k].plot(times, np.degrees(wing_angles[:, k]), label="left")
        axes[k].plot(times, np.degrees(wing_angles[:, 2 + k]), "--", label="right")
        axes[k].set_ylabel(f"{name} [deg]")
        axes[k].legend(loc="upper right")
    if regulator_lengths is not None:
        for k, name in enumerate(("L3b", "L5a", "L5b")):
            axes[2 + k].plot(times, 1e3 * regulator_lengths[:, k], label="left")
            axes[2 + k].plot(times, 1e3 * regulator_lengths[:, 3 + k], "--", label="right")
            axes[2 + k].set_ylabel(f"{name} [mm]")
            axes[2 + k].legend(loc="upper right")
    axes[-1].set_xlabel("time [s]")
    if path is not None:
        save_figure(figure, path)
    return figure


PITCH_LABEL = "pitch [deg] (Drake RPY: positive = nose down)"
"""Axis label of every pitch plot: Drake's RollPitchYaw pitch is positive nose down."""


def _rows(name: str, values, samples: int, width: int | None = None) -> np.ndarray:
    """`values` as a (samples, width) float array; a clear error names the argument if it is not."""
    array = np.asarray(values, dtype=float)
    if array.ndim != 2 or array.shape[0] != samples or (width is not None and array.shape[1] != width):
        expected = f"({samples}, {width if width is not None else 'n'})"
        hint = " (VectorLog.data() has one column per sample: pass its transpose)" if (
            array.ndim == 2 and array.shape[1] == samples) else ""
        raise ValueError(f"{name} must have one row per sample, shape {expected}; got {array.shape}{hint}")
    return array


def _rotations_WB(roll_pitch_yaw: np.ndarray) -> np.ndarray:
    """(K, 3, 3) R_WB from (K, 3) Drake RollPitchYaw angles, rad."""
    return np.array([RollPitchYaw(rpy).ToRotationMatrix().matrix() for rpy in roll_pitch_yaw])


def planform_outline(planform: WingPlanform | None = None, wing_plane_x: float | None = None) -> np.ndarray:
    """(M, 3) closed top-view outline of both extended wings in the body frame B (z = 0), m: each segment's
    front and rear edges (planform.py) at body x = x_w + x_edge and spanwise from the centre line, the
    left wing's front edge root to tip and its rear edge back, then the right wing's mirror image, the two
    roots joined across the body.

    Args:
        planform: the wing planform (default: the model's).
        wing_plane_x: body x of the wing plane x_w, m (default: the model's).
    """
    planform = planform or ModelConfig().planform
    x_w = ModelConfig().wing_plane_x if wing_plane_x is None else wing_plane_x
    front, rear = [], []
    for segment, root in planform.segments().values():
        stations, x_front, x_rear = planform.edges(segment)
        front += [(x_w + x, root + y) for y, x in zip(stations, x_front)]
        rear += [(x_w + x, root + y) for y, x in zip(stations, x_rear)]
    left = np.array(front + rear[::-1])
    right = (left * [1.0, -1.0])[::-1]
    outline = np.vstack([left, right])
    outline = np.hstack([outline, np.zeros((len(outline), 1))])
    return np.vstack([outline, outline[:1]])


def plot_top_view(times: np.ndarray, p_WB: np.ndarray, roll_pitch_yaw: np.ndarray, path: str | Path | None = None,
                  every: float = 0.5, outline: np.ndarray | None = None, title: str | None = None,
                  path_W: np.ndarray | None = None) -> Figure:
    """The horizontal trajectory (x, y of the body origin in W) with the robot's planform drawn every
    `every` seconds, placed by its full attitude and projected on the ground plane (so rotated by yaw and
    foreshortened by roll and pitch). Equal axes, metres.

    Args:
        times: (K,) sample times, s.
        p_WB: (K, 3) body origin in W, m.
        roll_pitch_yaw: (K, 3) Drake RollPitchYaw of R_WB, rad.
        every: interval between drawn planforms, s.
        outline: (M, 3) body-frame outline, m (default: `planform_outline()`).
        path_W: (N, 2 or 3) points along the path the flight follows, in W, m: drawn dashed, if given.
    """
    times = np.asarray(times, dtype=float)
    p_WB = _rows("p_WB", p_WB, len(times), 3)
    roll_pitch_yaw = _rows("roll_pitch_yaw", roll_pitch_yaw, len(times), 3)
    if not every > 0:
        raise ValueError(f"every = {every!r} must be > 0 s")
    outline = planform_outline() if outline is None else _rows("outline", outline, len(outline), 3)
    figure = _new_figure(7.5, 6.5)
    ax = figure.subplots()
    if path_W is not None:
        path_W = _rows("path_W", path_W, len(path_W))
        ax.plot(path_W[:, 0], path_W[:, 1], "--", color="tab:red", linewidth=1.2, label="path to follow", gid="path")
    ax.plot(p_WB[:, 0], p_WB[:, 1], color="tab:blue", linewidth=1.2, label="body path", gid="body_path")
    drawn = np.arange(times[0], times[-1] + 1e-9, every)
    for k in np.unique([int(np.argmin(np.abs(times - t))) for t in drawn]):
        p_W = p_WB[k] + outline @ _rotations_WB(roll_pitch_yaw[k:k + 1])[0].T
        ax.fill(p_W[:, 0], p_W[:, 1], facecolor="0.6", edgecolor="black", linewidth=0.8, alpha=0.8,
                gid=f"planform_{k}")
        ax.annotate(f"{times[k]:.2f} s", p_WB[k, :2], textcoords="offset points", xytext=(6, 6), fontsize=7)
    ax.plot(*p_WB[0, :2], "o", color="tab:green", label="start")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, linewidth=0.3)
    ax.legend(loc="best")
    ax.set_title(title or f"Top view, the robot drawn every {every:g} s")
    if path is not None:
        save_figure(figure, path)
    return figure


def plot_states(times: np.ndarray, p_WB: np.ndarray, roll_pitch_yaw: np.ndarray, references=None,
                path: str | Path | None = None) -> Figure:
    """Position x, y, z (m) and roll, pitch, yaw (deg) of the body vs time, with the references dashed.

    Args:
        times: (K,) s; p_WB: (K, 3) m; roll_pitch_yaw: (K, 3) Drake RollPitchYaw of R_WB, rad.
        references: optional (times_ref, roll_ref, pitch_ref[, altitude_ref]): sample times (s), the roll
            and pitch references (rad) and, if given, the altitude reference (m), drawn dashed on the
            roll, pitch and z axes.
    """
    times = np.asarray(times, dtype=float)
    p_WB = _rows("p_WB", p_WB, len(times), 3)
    roll_pitch_yaw = _rows("roll_pitch_yaw", roll_pitch_yaw, len(times), 3)
    figure = _new_figure(10.0, 6.5)
    axes = figure.subplots(3, 2, sharex=True)
    for k, name in enumerate("xyz"):
        axes[k, 0].plot(times, p_WB[:, k], color="tab:blue")
        axes[k, 0].set_ylabel(f"{name} [m]")
    labels = ("roll [deg]", PITCH_LABEL, "yaw [deg]")
    for k, label in enumerate(labels):
        axes[k, 1].plot(times, np.degrees(roll_pitch_yaw[:, k]), color="tab:blue", label="robot")
        axes[k, 1].set_ylabel(label, fontsize=8 if k == 1 else None)
    if references is not None:
        times_ref, roll_ref, pitch_ref, *altitude_ref = (np.asarray(v, dtype=float) for v in references)
        if not (len(altitude_ref) <= 1 and all(r.shape == times_ref.shape for r in (roll_ref, pitch_ref, *altitude_ref))
                and times_ref.ndim == 1):
            raise ValueError("references must be (times_ref, roll_ref, pitch_ref[, altitude_ref]), 1-D arrays of "
                             "equal length")
        for k, reference in ((0, roll_ref), (1, pitch_ref)):
            axes[k, 1].plot(times_ref, np.degrees(reference), "--", color="tab:red", label="reference")
            axes[k, 1].legend(loc="best", fontsize=8)
        if altitude_ref:
            axes[2, 0].plot(times_ref, altitude_ref[0], "--", color="tab:red", label="reference")
            axes[2, 0].legend(loc="best", fontsize=8)
    for ax in axes.flat:
        ax.grid(True, linewidth=0.3)
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    figure.suptitle("Body position and orientation", fontsize=10)
    if path is not None:
        save_figure(figure, path)
    return figure


def plot_path_tracking(times: np.ndarray, cross_track: np.ndarray, altitude: np.ndarray, path_altitude: np.ndarray,
                       roll: np.ndarray, reference_times: np.ndarray, reference: np.ndarray, bank_limit: float,
                       capture_time: float | None = None, path: str | Path | None = None) -> Figure:
    """How a flight followed its path, against time: the cross-track error (m, positive left of the path);
    the altitude with the path's at the closest point and the guidance's altitude reference (m); the roll
    with the guidance's roll command and the bank limit (deg). A vertical line marks the capture.

    Args:
        times: (K,) s; cross_track, altitude, path_altitude, roll: (K,) m, m, m, rad.
        reference_times: (J,) s; reference: (J, 3) the guidance's [roll (rad), pitch (rad), altitude (m)].
        bank_limit: the guidance's, rad.
        capture_time: s, or None (not captured).
    """
    times = np.asarray(times, dtype=float)
    for name, values in (("cross_track", cross_track), ("altitude", altitude), ("path_altitude", path_altitude),
                         ("roll", roll)):
        if np.shape(values) != times.shape:
            raise ValueError(f"{name} must have one entry per sample, shape {times.shape}; got {np.shape(values)}")
    reference_times = np.asarray(reference_times, dtype=float)
    reference = _rows("reference", reference, len(reference_times), 3)
    figure = _new_figure(9.0, 7.0)
    axes = figure.subplots(3, 1, sharex=True)
    axes[0].plot(times, cross_track, color="tab:blue")
    axes[0].axhline(0.0, color="0.5", linewidth=0.8)
    axes[0].set_ylabel("cross-track error [m]\n(+: left of the path)")
    axes[1].plot(times, altitude, color="tab:blue", label="robot")
    axes[1].plot(times, path_altitude, "--", color="tab:red", label="path (closest point)")
    axes[1].plot(reference_times, reference[:, 2], ":", color="tab:purple", label="guidance's reference")
    axes[1].set_ylabel("altitude z [m]")
    axes[2].plot(times, np.degrees(roll), color="tab:blue", label="robot")
    axes[2].plot(reference_times, np.degrees(reference[:, 0]), "--", color="tab:red", label="guidance's command")
    for sign in (1, -1):
        axes[2].axhline(sign * np.degrees(bank_limit), color="0.5", linewidth=0.8, linestyle=":",
                        label="bank limit" if sign > 0 else None)
    axes[2].set_ylabel("roll [deg]\n(+: right wing down)")
    for ax in axes:
        if capture_time is not None:
            ax.axvline(capture_time, color="tab:green", linewidth=0.8, label="capture" if ax is axes[0] else None)
        ax.grid(True, linewidth=0.3)
    for ax in axes:
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)
    axes[-1].set_xlabel("time [s]")
    figure.suptitle("Following the path", fontsize=10)
    if path is not None:
        save_figure(figure, path)
    return figure


def plot_frontal_snapshots(times: np.ndarray, strip_bound_vortex_W: np.ndarray, strip_force_W: np.ndarray,
                           p_WB: np.ndarray, roll_pitch_yaw: np.ndarray, instants, path: str | Path | None = None,
                           scale: float = 0.5, columns: int = 4, title: str | None = None) -> Figure:
    """Frontal view of both wings, seen from behind along the body's x axis (the body y–z plane: right of
    body = −y_B across, up = z_B), one panel per requested instant: each wing's bound-vortex segments joined
    root to tip, and each strip's aerodynamic force as an arrow from its quarter-chord point (the segment's
    midpoint), projected on that plane and `scale` m long per newton.

    Args:
        times: (K,) sample times, s.
        strip_bound_vortex_W: (K, 6N) per strip its two bound-vortex end points in W, m (strips: left wing
            root → tip, then right wing root → tip).
        strip_force_W: (K, 3N) each strip's force in W, N.
        p_WB: (K, 3) body origin in W, m.
        roll_pitch_yaw: (K, 3) Drake RollPitchYaw of R_WB, rad.
        instants: times to draw, s; each is shown at its nearest sample, which must lie within one sample
            interval.
        scale: arrow length per unit force, m/N.
    """
    times = np.asarray(times, dtype=float)
    vortex = _rows("strip_bound_vortex_W", strip_bound_vortex_W, len(times))
    n = vortex.shape[1] // 6
    if n == 0 or vortex.shape[1] != 6 * n or n % 2:
        raise ValueError(f"strip_bound_vortex_W must have 6N columns for N strips on two wings; got {vortex.shape[1]}")
    forces = _rows("strip_force_W", strip_force_W, len(times), 3 * n)
    p_WB = _rows("p_WB", p_WB, len(times), 3)
    roll_pitch_yaw = _rows("roll_pitch_yaw", roll_pitch_yaw, len(times), 3)
    if not scale > 0:
        raise ValueError(f"scale = {scale!r} must be > 0 m/N")
    instants = np.atleast_1d(np.asarray(instants, dtype=float))
    spacing = float(np.max(np.diff(times))) if len(times) > 1 else 0.0
    samples = []
    for t in instants:
        k = int(np.argmin(np.abs(times - t)))
        if abs(times[k] - t) > spacing + 1e-12:
            raise ValueError(f"instant t = {t} s lies outside the logged samples [{times[0]}, {times[-1]}] s")
        samples.append(k)
    views = []
    for k in samples:
        R_WB = _rotations_WB(roll_pitch_yaw[k:k + 1])[0]
        ends_B = (vortex[k].reshape(n, 2, 3) - p_WB[k]) @ R_WB  # rows: R_BW (p_W − p_WB)
        views.append((k, ends_B, ends_B.mean(axis=1), forces[k].reshape(n, 3) @ R_WB))
    # One set of limits for every panel, fitted to the wings and the arrow tips; panels sized to it.
    extent = np.concatenate([np.vstack([ends_B.reshape(-1, 3), q_B + scale * f_B]) for _, ends_B, q_B, f_B in views])
    right, up = -extent[:, 1], extent[:, 2]
    pad = 0.08 * max(np.ptp(right), np.ptp(up), 1e-3)
    x_limits, y_limits = (right.min() - pad, right.max() + pad), (up.min() - pad, up.max() + pad)
    columns = min(columns, len(views))
    rows = -(-len(views) // columns)
    panel = 2.7
    figure = _new_figure(panel * columns + 0.4,
                         rows * (panel * np.ptp(y_limits) / np.ptp(x_limits) + 0.55) + 0.6)
    axes = figure.subplots(rows, columns, sharex=True, sharey=True, squeeze=False)
    quiver = None
    for index, ax in enumerate(axes.flat):
        if index >= len(views):
            ax.set_visible(False)
            continue
        k, ends_B, q_B, f_B = views[index]
        for wing in (slice(0, n // 2), slice(n // 2, n)):
            line = ends_B[wing].reshape(-1, 3)
            ax.plot(-line[:, 1], line[:, 2], color="black", linewidth=1.5)
        quiver = ax.quiver(-q_B[:, 1], q_B[:, 2], -f_B[:, 1], f_B[:, 2], angles="xy", scale_units="xy",
                           scale=1.0 / scale, color="tab:red", width=0.006)
        ax.plot(0.0, 0.0, "+", color="0.4")
        ax.set_title(f"t = {times[k]:.3f} s", fontsize=8)
        ax.set_xlim(*x_limits)
        ax.set_ylim(*y_limits)
        ax.set_aspect("equal")
        ax.grid(True, linewidth=0.3)
        if index % columns == 0:
            ax.set_ylabel("up [m]")
        if index >= len(views) - columns:
            ax.set_xlabel("right of body [m]")
    key = 0.1
    axes.flat[0].quiverkey(quiver, 0.03, 0.985, key, f"{key:g} N", labelpos="E", coordinates="figure",
                           fontproperties={"size": 7})
    figure.suptitle(title or "Wings and strip forces, frontal view from behind", fontsize=10)
    if path is not None:
        save_figure(figure, path)
    return figure


def plot_roll_error_against_gust(amplitudes, roll_rms_errors_deg, limit_deg: float,
                                 path: str | Path | None = None) -> Figure:
    """A campaign's roll RMS error over 1.3–3.8 s (deg) of each flight against its gust's amplitude (m/s),
    with the mean per amplitude and the criterion's limit (`limit_deg`)."""
    amplitudes, errors = np.asarray(amplitudes, dtype=float), np.asarray(roll_rms_errors_deg, dtype=float)
    figure = _new_figure(6, 4)
    ax = figure.add_subplot()
    ax.plot(amplitudes, errors, "o", alpha=0.5, label="flights")
    levels = np.unique(amplitudes)
    ax.plot(levels, [errors[amplitudes == a].mean() for a in levels], "-", color="k", label="mean")
    ax.axhline(limit_deg, color="r", linestyle="--", label=f"criterion: RMS ≤ {limit_deg:g}°")
    ax.set_xlabel("gust amplitude, m/s")
    ax.set_ylabel("roll RMS error, 1.3–3.8 s, deg")
    ax.legend()
    if path is not None:
        save_figure(figure, path)
    return figure


def plot_success_per_variation(labels, shares, counts, path: str | Path | None = None) -> Figure:
    """Per variation of a campaign (e.g. per fault), the share of its finished flights (`counts`) that meet
    the paper's roll criteria (a share of None: no flight finished, or none reached the criteria's window)."""
    labels = [f"{label}: {'—' if share is None else f'{100 * share:.0f} %'} of {count}"
              for label, share, count in zip(labels, shares, counts)]
    width = 4.0 + 0.075 * max((len(label) for label in labels), default=0)  # room for the labels, inches
    figure = _new_figure(width, 1.2 + 0.35 * len(labels))
    ax = figure.add_subplot()
    positions = np.arange(len(labels))
    ax.barh(positions, [100 * (s or 0.0) for s in shares], color="tab:green")
    ax.set_yticks(positions, labels)
    ax.invert_yaxis()
    ax.set_xlim(0, 100)
    ax.spines[["right", "top"]].set_visible(False)
    ax.set_xlabel("flights that meet the roll criteria, %")
    if path is not None:
        save_figure(figure, path)
    return figure


def plot_error_against_speed(sweep: dict, tolerances: dict, path: str | Path | None = None) -> Figure:
    """The fidelity sweep (fidelity_study.fidelity_sweep): each point's largest metric difference in units of
    its tolerance (`tolerances` by metric name, fidelity_study.TOLERANCES; log scale; within every tolerance below the dashed line at 1), against Σ_Aero's update
    period (plant 1e-4 s) on the left and the plant's step (Σ_Aero every 1 ms) on the right, each point
    labelled with its speed-up over the paper's flight measured in the same process."""
    figure = _new_figure(9.0, 4.0)
    axes = figure.subplots(1, 2, sharey=True)
    families = ([], [])
    for point in sweep["points"]:
        differences_ = point["metric_differences"]
        worst = max(abs(differences_[name]) / tolerance for name, tolerance in tolerances.items()
                    if differences_[name] is not None)
        settings = point["settings"]
        if "plant" in settings:
            families[1].append((settings["plant"]["time_step"] * 1e6, worst, point["speedup_vs_paper"]))
        else:
            families[0].append((settings["aero"]["update_period"] * 1e3, worst, point["speedup_vs_paper"]))
    labels = ("Σ_Aero's update period [ms] (plant 1e-4 s)", "plant step [µs] (Σ_Aero every 1 ms)")
    for ax, points, label, marker in zip(axes, families, labels, ("o", "s")):
        points.sort()
        ax.plot([p[0] for p in points], [max(p[1], 1e-3) for p in points], marker=marker)
        for x, worst, speedup in points:
            ax.annotate(f"×{speedup:.2f}", (x, max(worst, 1e-3)), textcoords="offset points", xytext=(4, 4),
                        fontsize=8)
        ax.axhline(1.0, color="grey", lw=0.8, ls="--")
        ax.set_xlabel(label)
        ax.set_yscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].set_xscale("log")
    for ax, points in zip(axes, families):  # a tick at each setting, in plain numbers
        ax.set_xticks([p[0] for p in points], [f"{p[0]:g}" for p in points])
        ax.xaxis.set_minor_formatter(NullFormatter())
    axes[0].set_ylabel("largest metric difference / its tolerance")
    figure.suptitle("The default free flight against the paper's fidelity (labels: speed-up, one process)")
    if path is not None:
        save_figure(figure, path)
    return figure
