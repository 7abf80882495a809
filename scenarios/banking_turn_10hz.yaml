# The paper's banking turn at the paper's constant 10 Hz, without the throttle: the flight that was the
# default before the frequency became a control input (docs/throttle.md). The free robot's periodic flight
# at 10 Hz with the regulators held at L3b 7.384, L5a 10.40, L5b 11.526 mm (trim.free_flight_lengths): 5.4 deg
# nose up, 2.13 m/s, sinking 0.27 m/s; the cycle MPC on that flight's flap-cycle map (no frequency input, no
# altitude), holding its mean pitch. Its start, as numbers: that flight's state at a cycle's start and its
# Wagner lag states (aerobat-trim at 10 Hz).
duration: 5.0
fidelity: paper
generator: {frequency: 10.0}
controller: !CycleMPC
  model_file: aerobat_drake/models/flap_cycle_model_10hz.json
reference:
  pitch_steps: [[0.0, -0.09423645716705586]]
initial:
  roll_pitch_yaw: [0.0, -0.1315101180912576, 0.0]
  velocity: [2.100067465456896, 0.0, -0.4024244592480689]
  angular_velocity: [0.0, -1.329021613112855, 0.0]
  regulator_lengths: [0.007384, 0.0104, 0.011526, 0.007384, 0.0104, 0.011526]
  wagner_states: [0.01899546982240249, 0.015250617680379483, 0.012426272270689402, 0.011729617931451893,
                  0.009751432678168722, 0.006763702627585314, 0.001641394038215056, -0.028482511494653896,
                  0.018995469822402505, 0.015250617680379844, 0.012426272270689515, 0.011729617931451693,
                  0.009751432678168805, 0.006763702627585432, 0.0016413940382152483, -0.02848251149465585,
                  0.038883946689762125, 0.026961040518567066, 0.018218808001763235, 0.008900509122498332,
                  -0.007960046596773433, -0.032843494343354776, -0.07990672783395432, -0.18978901660638328,
                  0.038883946689761986, 0.026961040518566893, 0.018218808001763155, 0.008900509122498578,
                  -0.007960046596773185, -0.03284349434335455, -0.07990672783395251, -0.18978901660638864]
