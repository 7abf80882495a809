# The two-axis stand (scenarios/two_axis_gimbal.yaml: the same stand, start and reference) flown by the
# two-rate cascade (aerobat_drake/control/cascade.py, docs/cascade.md): the cycle MPC on the stand's
# flap-cycle map, as it flies the stand alone, once per wing beat; the paper's collocation controller inside
# it at 200 Hz, on the prediction model identified at the stand's speed and pitch (the roll stand's,
# aerobat_drake/models/prediction_model.json), tracking the stand's own within-cycle roll.
base_scenario: two_axis_gimbal.yaml
controller: !Cascade
  cycle_mpc:
    model_file: aerobat_drake/models/two_axis_stand_flap_cycle_model.json
    state_weights: [91.18906527810399, 3282.806350011744, 0.25, 16.0, 0.0, 0.0, 0.0, 0.0]
  collocation: {model_file: aerobat_drake/models/prediction_model.json}
