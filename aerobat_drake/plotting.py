"""Figures of a run, drawn with matplotlib's Agg canvas (no window, no pyplot state).

Each function draws one figure from a run's logs, returns the `matplotlib.figure.Figure`, and, given a
path, writes it atomically (a temporary file renamed into place). Units on the axes are SI, angles in
degrees.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from aerobat_drake import wake


def _new_figure(width: float, height: float) -> Figure:
    figure = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(figure)
    return figure


def save_figure(figure: Figure, path: str | Path, dpi: int = 120) -> Path:
    """Writes `figure` to `path` (format from its suffix) through a temporary file in the same folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix)
    os.close(handle)
    try:
        figure.savefig(temporary, dpi=dpi)
        os.replace(temporary, path)
    finally:
        if os.path.exists(temporary):
            os.remove(temporary)
    return path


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
