"""The tutorial (docs/tutorial.md): the banking turn's diagram built from its scenario, one system swapped (the
constant wind for a wind source with a lateral gust), both flown, and their roll and wind plotted.

    python docs/tutorial.py [--duration T] [--out D]

writes D/tutorial_gust.png (default docs/figures/, the figure on the tutorial's page). tests/test_tutorial.py
runs it on a short flight.
"""

import argparse
from pathlib import Path

import numpy as np
from matplotlib.figure import Figure

# --8<-- [start:load]
from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.scenario import SCENARIO_DIRECTORY, load_scenario

GUST = "disturbances: {gust: {amplitude: 0.5, direction: [0.0, 1.0, 0.0], start: 0.2, duration: 0.3}}"
"""A 1-cosine gust of 0.5 m/s towards +y_W (the robot's left at the start), from 0.2 s for 0.3 s."""


def scenarios(duration: float):
    """The default banking turn (scenarios/banking_turn.yaml) shortened to `duration` s, and the same with the
    gust: each YAML string is a layer over the file, as a scenario file is a layer over the code's defaults."""
    calm = load_scenario(SCENARIO_DIRECTORY / "banking_turn.yaml", data=f"duration: {duration}")
    gusty = load_scenario(SCENARIO_DIRECTORY / "banking_turn.yaml", data=f"duration: {duration}\n{GUST}")
    return calm, gusty
# --8<-- [end:load]


# --8<-- [start:fly]
def fly(scenario) -> dict:
    """Builds the scenario's diagram, simulates it and reads its logs: time (s), roll (rad), the wind in W (m/s)."""
    handles = build_diagram(scenario)
    systems = [system.get_name() for system in handles.diagram.GetSystems()]
    result = simulate(handles, progress=True)
    context = result.simulator.get_context()
    plant_log = handles.loggers["plant_state"].FindLog(context)
    body = handles.aerobat.body_history(plant_log.data())
    if "wind_velocity_W" in handles.loggers:  # the wind source's output, logged
        wind = handles.loggers["wind_velocity_W"].FindLog(context).data().T
    else:  # the diagram's exported input, fixed to the scenario's constant wind
        wind = np.tile(scenario.wind, (plant_log.num_samples(), 1))
    return {"systems": systems, "time": plant_log.sample_times(), "roll": body.roll_pitch_yaw[:, 0], "wind": wind,
            "wall_time": result.wall_time}
# --8<-- [end:fly]


# --8<-- [start:plot]
def plot(flights: dict, path: Path) -> Path:
    """Roll (deg) and lateral wind (m/s) against time for each flight, written to `path`."""
    figure = Figure(figsize=(7.0, 5.0), layout="constrained")
    roll_axes, wind_axes = figure.subplots(2, 1, sharex=True)
    for name, flight in flights.items():
        roll_axes.plot(flight["time"], np.degrees(flight["roll"]), label=name)
        wind_axes.plot(flight["time"], flight["wind"][:, 1], label=name)
    figure.suptitle("The banking turn in calm air and in a lateral gust (positive roll: right wing down)")
    roll_axes.set_ylabel("roll [deg]")
    roll_axes.legend()
    wind_axes.set_ylabel("wind along y_W [m/s]")
    wind_axes.set_xlabel("t [s]")
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=100)
    return path
# --8<-- [end:plot]


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2.0, help="seconds of flight (default 2.0)")
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "figures",
                        help="folder of the figure (default docs/figures/)")
    args = parser.parse_args(argv)
    # --8<-- [start:main]
    calm, gusty = scenarios(args.duration)
    flights = {"calm": fly(calm), "lateral gust": fly(gusty)}
    print("systems only in the gust's diagram:",
          sorted(set(flights["lateral gust"]["systems"]) - set(flights["calm"]["systems"])))
    for name, flight in flights.items():
        before_bank = flight["time"] < 1.0  # the reference banks at 1 s
        largest_before = np.degrees(np.abs(flight["roll"][before_bank]).max())
        print(f"{name}: largest |roll| before the bank {largest_before:.2f} deg, "
              f"over the flight {np.degrees(np.abs(flight['roll']).max()):.2f} deg; "
              f"{flight['wall_time']:.1f} s of wall time")
    figure = plot(flights, args.out / "tutorial_gust.png")
    print(f"wrote {figure}")
    # --8<-- [end:main]
    flights["figure"] = figure
    return flights


if __name__ == "__main__":
    main()
