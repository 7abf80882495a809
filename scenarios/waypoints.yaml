# A box of four 10 m legs flown clockwise (right turns) from the trimmed start (the code's defaults), its
# corners rounded by 4 m turns (the throttled flight holds no turn tighter than about 3.6 m within its bank
# limit: docs/paths.md), with a 1 m climb on the third leg: the altitude rises linearly from
# the middle of the second turn to the middle of the third (8.3 m of path). The guidance
# (aerobat_drake/control/guidance/law.py) sets the cycle MPC's roll and altitude references. Run it with
# aerobat-banking-turn --scenario scenarios/waypoints.yaml.
duration: 13.5
path: !Waypoints
  waypoints:                      # [x, y, z] in W, m
    - [0.0, 0.0, 0.0]
    - [10.0, 0.0, 0.0]
    - [10.0, -10.0, 0.0]
    - [0.0, -10.0, 1.0]
    - [0.0, 0.0, 1.0]
  turn_radius: 4.0                # m
