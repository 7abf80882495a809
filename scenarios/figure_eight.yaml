# A figure-eight at constant altitude: from the trimmed start (the code's defaults) a 2 m lead-in along x_W
# to the crossing, then a loop of radius 4 m turning right, a straight leg back through the crossing, a loop
# of 4 m turning left, and a leg back to the crossing. The loops' centres lie 12 m apart, so the legs cross
# at 2·asin(8/12) = 84°. The loops are 4 m, not 3 m: the throttled flight holds no turn tighter than about
# 3.6 m within its bank limit (docs/paths.md). The guidance (aerobat_drake/control/guidance/law.py) sets
# the cycle MPC's roll and altitude references; the bank reverses at each loop's end. Run it with
# aerobat-banking-turn --scenario scenarios/figure_eight.yaml.
duration: 21.5
path: !FigureEight
  radius: 4.0                     # m
  separation: 12.0                # m, between the loops' centres
  first_turn: right
  lead_in: 2.0                    # m
  altitude: 0.0                   # m, z of W
