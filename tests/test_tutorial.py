"""The tutorial (docs/tutorial.md) runs: its script, docs/tutorial.py, flies its two flights on a short flight and
writes its figure, and the system it swaps is swapped."""

import runpy
from pathlib import Path

import numpy as np
import pytest
import yaml
from matplotlib.image import imread

TUTORIAL = Path(__file__).resolve().parents[1] / "docs" / "tutorial.py"


def test_the_tutorial_flies_both_flights_and_plots_them(tmp_path):
    tutorial = runpy.run_path(str(TUTORIAL))  # as `python docs/tutorial.py` would, without its __main__ call
    flights = tutorial["main"](["--duration", "0.4", "--out", str(tmp_path)])
    figure = imread(flights["figure"])
    assert flights["figure"] == tmp_path / "tutorial_gust.png" and figure.shape == (500, 700, 4)  # 7 × 5 in at 100 dpi

    calm, gusty = flights["calm"], flights["lateral gust"]
    # The swapped system: the gust's diagram has a wind source (and its output's logger) where the calm one
    # exports its wind as an input.
    assert set(gusty["systems"]) - set(calm["systems"]) == {"wind", "wind_velocity_W_logger"}
    assert set(calm["systems"]) <= set(gusty["systems"])
    # Its wind is the 1-cosine gust's closed form, v = (A/2)(1 − cos 2π(t − t0)/T) along y_W: the source samples it
    # at each plant step's time and the logger's 1 ms ticks are plant steps, so the two agree to round-off.
    gust = yaml.safe_load(tutorial["GUST"])["disturbances"]["gust"]
    amplitude, start, duration = gust["amplitude"], gust["start"], gust["duration"]
    assert gust["direction"] == [0.0, 1.0, 0.0]
    t = gusty["time"]
    phase = np.clip((t - start) / duration, 0.0, 1.0)
    assert gusty["wind"][:, 1] == pytest.approx(0.5 * amplitude * (1 - np.cos(2 * np.pi * phase)), abs=1e-12)
    assert np.all(calm["wind"] == 0.0)
    # Both flights start from the same state, the trimmed level flight: the gust changes nothing before it starts
    # (to round-off: the two diagrams are different systems but the same arithmetic before t0).
    before = t < start
    assert np.array_equal(gusty["roll"][before], calm["roll"][before])
