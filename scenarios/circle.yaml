# A full circle of radius 3 m at constant altitude, entered from straight flight: from the trimmed start
# (the code's defaults) the robot flies a 2 m lead-in along x_W, then once round a circle tangent to it,
# turning right (clockwise seen from above: a positive bank), at the start's altitude. The guidance
# (aerobat_drake/control/guidance/law.py) sets the cycle MPC's roll and altitude references; the pitch reference stays
# the trimmed flight's mean pitch. Run it with aerobat-banking-turn --scenario scenarios/circle.yaml.
duration: 10.5
path: !Circle
  radius: 3.0                     # m
  turn: right
  lead_in: 2.0                    # m, straight along x_W from the start
  altitude: 0.0                   # m, z of W
