# Each of the six regulators stuck (held where it is) at 1.0 s, as the bank begins, whatever the controller
# commands; one driven to the end of its stroke instead; and the fault-free flight for reference.
# 8 flights of 4 s.
base_scenario: ../scenarios/banking_turn_10hz.yaml  # the flight docs/campaigns.md's results are of
fidelity: paper                  # as they were flown (campaigns fly "fast" unless told)
duration: 4.0
variations:
  cases:
    - {}
    - {regulator_faults.stuck_regulator: left_l3b, regulator_faults.stuck_time: 1.0}
    - {regulator_faults.stuck_regulator: left_l5a, regulator_faults.stuck_time: 1.0}
    - {regulator_faults.stuck_regulator: left_l5b, regulator_faults.stuck_time: 1.0}
    - {regulator_faults.stuck_regulator: right_l3b, regulator_faults.stuck_time: 1.0}
    - {regulator_faults.stuck_regulator: right_l5a, regulator_faults.stuck_time: 1.0}
    - {regulator_faults.stuck_regulator: right_l5b, regulator_faults.stuck_time: 1.0}
    - {regulator_faults.stuck_regulator: left_l3b, regulator_faults.stuck_time: 1.0, regulator_faults.stuck_mode: max}
