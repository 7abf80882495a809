# The paper's banking turn (Gupta et al., Section V) on the Aerobat group's 10-Hz model. These are the code's
# defaults (aerobat_drake.scenario.Scenario()); tests/test_config.py checks that the two agree. Units SI,
# angles in radians; attitude is Drake's RollPitchYaw of R_WB, so positive pitch is nose DOWN.
duration: 5.0
fidelity: paper                   # the paper's 1e-4 s throughout (aerobat_drake.scenario; "fast" for sweeps)
generator:
  frequency: 12.5                 # Hz at the start: the level trim's (aerobat-trim); the cycle MPC commands it
  initial_crank_angle: -1.5707963267948966
plant:
  time_step: 1.0e-4               # s, the paper's integration step
  mount: free
  model:
    planform: {layout: reversed}  # the group's 10-Hz planform: force points ahead of the bones at the root
simulator:                        # the continuous states (regulators, Wagner lags): fixed-step RK3
  integration_scheme: runge_kutta3
  max_step_size: 1.0e-4
  use_error_control: false
aero:
  high_alpha_model: normal_velocity   # the group's lift law, C_L = a0 sin(alpha)
  air_density: 1.225
controller: !CycleMPC {}          # once per wing beat on the full model's flap-cycle map: the six lengths and
                                  # the flapping frequency (the throttle), holding the start's altitude
reference:
  roll_steps:                     # [t (s), roll (rad)]: 0 before 1 s, 15 deg until 3.8 s, 0 after
    - [0.0, 0.0]
    - [1.0, 0.2617993877991494]
    - [3.8, 0.0]
  # pitch_steps: not given, so the free flight's own mean pitch from aerobat_drake/models/trim.json
  # (-4.2 deg, 4.2 deg nose up at the level trim): the paper's -10 deg is beyond the free robot's pitch authority
  # (scenarios/banking_turn_paper_pitch.yaml flies it; docs/does_it_fly.md).
# initial: not given, so the free robot's periodic flight in aerobat_drake/models/trim.json (aerobat-trim),
# at the start of a wing beat, with its Wagner lag states: a trimmed start.
