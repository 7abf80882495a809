"""Measurement routines behind scripts/benchmark.py; each returns a dict of numbers."""

import statistics
import time
import tracemalloc


def wake_frame_cost(grid_points: int = 100, repeats: int = 5, frequency: float = 10.0,
                    sample_rate: float = 1000.0) -> dict:
    """One wake vorticity frame on a grid_points² frontal grid with a one-cycle wake (16 strips, the
    synthetic flapping history sampled at sample_rate): wall time (median of `repeats`, ms) and peak
    traced memory (MB), with the default ring cutoff and without it."""
    from aerobat_drake.wake import WakeConfig, synthetic_flapping_history, vorticity_frame

    history = synthetic_flapping_history(frequency=frequency, sample_rate=sample_rate, cycles=1.0)
    k = len(history.t) - 1
    result = {"wake_samples": len(history.t), "wake_grid_points": grid_points**2}
    for label, config in (("", WakeConfig(grid_points=grid_points)),
                          ("_no_cutoff", WakeConfig(grid_points=grid_points, cutoff_core_radii=1e9))):
        frame = vorticity_frame(history, k, config)  # warm-up
        times = []
        for _ in range(repeats):
            start = time.perf_counter()
            vorticity_frame(history, k, config)
            times.append(time.perf_counter() - start)
        tracemalloc.start()
        vorticity_frame(history, k, config)
        peak = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        result[f"wake_frame_ms{label}"] = 1e3 * statistics.median(times)
        result[f"wake_frame_peak_mb{label}"] = peak / 2**20
        result[f"wake_segments{label}"] = frame.segments
    return result
