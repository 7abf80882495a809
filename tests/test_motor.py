"""The crank motor's torque and power: over whole wing beats of the welded robot flapping in a stream, the
motor's mean mechanical power is the power its wings give the air plus what the linkage itself takes (its
motor's mean power in vacuum): an energy balance, the kinetic and potential energy being periodic."""

import numpy as np
from pydrake.multibody.tree import BodyIndex

from aerobat_drake.diagram import build_diagram, simulate
from aerobat_drake.outputs.metrics import motor_power
from aerobat_drake.scenario import load_scenario


def flap(aerodynamics: bool):
    """(handles, logs) of 0.3 s of the welded robot flapping at 10 Hz in a 2.5 m/s stream."""
    scenario = load_scenario(data=f"duration: 0.3\naerodynamics: {str(aerodynamics).lower()}\ncontrol: false\n"
                                  "plant: {mount: welded}\ngenerator: {frequency: 10.0}\nwind: [-2.5, 0.0, 0.0]\n")
    handles = build_diagram(scenario)
    context = simulate(handles).simulator.get_context()
    return handles, {name: logger.FindLog(context) for name, logger in handles.loggers.items()}


def power_to_the_air(handles, logs, samples) -> np.ndarray:
    """−Σ f_i · v_Qi over the strips at the plant-state log's `samples` (W): the strips' forces (in W, at
    their quarter-chord points Q) against the points' velocities."""
    plant, strips = handles.aerobat.plant, handles.aero.strips
    context = plant.CreateDefaultContext()
    state, forces = logs["plant_state"].data(), logs["strip_force_W"].data()
    bodies = [plant.get_body(BodyIndex(strips.body_indices[slot])) for slot in strips.slot]
    power = []
    for k in samples:
        plant.SetPositionsAndVelocities(context, state[:, k])
        total = 0.0
        for i, body in enumerate(bodies):
            X_WL = plant.EvalBodyPoseInWorld(context, body)
            v_WQ = plant.EvalBodySpatialVelocityInWorld(context, body).Shift(X_WL.rotation() @ strips.p_LQ[i]).translational()
            total += forces[3 * i:3 * i + 3, k] @ v_WQ
        power.append(-total)
    return np.array(power)


def test_the_motors_power_is_what_the_wings_give_the_air_and_the_linkage_takes():
    """Over the last two wing beats (0.1–0.3 s, after the start's transient): the motor's mean power in the
    stream (its work over them, generator.MotorWork, integrated step by step) = the mean power to the air
    (the mean of 200 samples of a periodic signal: spectrally accurate) + the motor's mean power in vacuum.
    What is left is the work's first-order rule (the step's torque times the rate at its start) and the
    forces' half-step timing against the velocities: 1 % of the air's."""
    handles, logs = flap(True)
    work, times = logs["motor_work"].data()[0], logs["motor_work"].sample_times()
    window = times >= 0.1 - 1e-9
    state_times = logs["plant_state"].sample_times()
    air = power_to_the_air(handles, logs, np.flatnonzero(state_times >= 0.1 - 1e-9)).mean()
    vacuum_handles, vacuum_logs = flap(False)
    vacuum_times, vacuum_power = motor_power(vacuum_logs)
    linkage = vacuum_power[vacuum_times >= 0.1 + 1e-3 - 1e-9].mean()
    assert air > 1.0  # W: the flapping works the air hard (the balance below is not a comparison of zeros)
    assert abs(linkage) < 0.02 * air  # the linkage alone takes little
    motor = (work[-1] - work[window][0]) / (times[-1] - times[window][0])
    assert abs(motor - (air + linkage)) <= 0.01 * air
