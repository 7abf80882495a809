# The paper's constant-10 Hz banking turn (scenarios/banking_turn_10hz.yaml) with the bounded flat-plate lift
# law, C_L = pi sin(2 alpha) (zero lift broadside), instead of the group's normal-velocity law: everything else
# is that flight's, including the cycle MPC's flap-cycle model, which is the normal-velocity robot's
# (docs/does_it_fly.md: with this law the wings make no net thrust at the paper's pitch, so there is no flight to
# trim and linearise).
base_scenario: banking_turn_10hz.yaml
aero:
  high_alpha_model: flat_plate
