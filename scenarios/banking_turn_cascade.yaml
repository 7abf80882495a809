# The default banking turn (scenarios/banking_turn.yaml: the same robot, start and reference) flown by the
# two-rate cascade (aerobat_drake/control/cascade.py, docs/cascade.md): the cycle MPC sets the gait and
# the flapping frequency once per wing beat, as it flies alone; the paper's collocation controller adds
# offsets of at most ±1 mm per regulator at 200 Hz, tracking the periodic flight's own within-cycle roll and
# roll and yaw rates (plus the reference's roll beyond the flight's own mean) on the prediction model
# identified about that flight (aerobat_drake/models/free_flight_prediction_model.json).
base_scenario: banking_turn.yaml
controller: !Cascade {}
