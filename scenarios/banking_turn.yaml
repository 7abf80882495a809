# The paper's banking turn (Gupta et al., Section V). These are the code's defaults (aerobat_drake.scenario.
# Scenario()); tests/test_config.py checks that the two agree. Units SI, angles in radians; attitude is
# Drake's RollPitchYaw of R_WB, so positive pitch is nose DOWN and the paper's -10 deg is -0.17453 rad.
duration: 5.0
generator:
  frequency: 10.0                 # Hz, constant flapping
  initial_crank_angle: -1.5707963267948966
plant:
  time_step: 1.0e-4               # s, the paper's integration step
  mount: free
simulator:                        # the continuous states (regulators, Wagner lags): fixed-step RK3
  integration_scheme: runge_kutta3
  max_step_size: 1.0e-4
  use_error_control: false
controller:
  period: 0.005                   # s, 200 Hz
  knots: 5                        # the paper's 5-step horizon
reference:
  pitch: -0.17453292519943295     # -10 deg (10 deg nose up), throughout
  roll_steps:                     # [t (s), roll (rad)]: 0 before 1 s, 15 deg until 3.8 s, 0 after
    - [0.0, 0.0]
    - [1.0, 0.2617993877991494]
    - [3.8, 0.0]
aero:
  high_alpha_model: flat_plate
  air_density: 1.225
# The initial condition is the trim that scripts/trim.py found (aerobat_drake/models/trim.json): the
# point closest to level flight. It is NOT a trim (residuals thrust/W -0.03, lift/W - 1 = -0.25, pitch
# moment/(W c) = +0.42): the model cannot fly level (README, "Does it fly?").
initial:
  position: [0.0, 0.0, 0.0]
  roll_pitch_yaw: [0.0, 0.20677899377869707, 0.0]
  velocity: [0.6629990484107372, 0.0, 0.0]
  angular_velocity: [0.0, 0.0, 0.0]
  regulator_lengths: [0.005877000681311635, 0.010968438281817944, 0.009578724391423625,
                      0.005877000681311635, 0.010968438281817944, 0.009578724391423625]
