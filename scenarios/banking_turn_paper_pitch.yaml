# The paper's constant-10 Hz banking turn with the paper's pitch reference, -10 deg (10 deg nose up)
# throughout, instead of the free flight's own mean pitch (-5.4 deg): everything else is that flight's
# (scenarios/banking_turn_10hz.yaml).
# The cycle MPC pitches the robot up towards -10 deg; the free robot's regulators cannot hold it there and it
# departs nose-up (docs/does_it_fly.md).
base_scenario: banking_turn_10hz.yaml
reference:
  pitch_steps: [[0.0, -0.17453292519943295]]
