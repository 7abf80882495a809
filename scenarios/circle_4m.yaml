# The circle of scenarios/circle.yaml at a radius of 4 m: the tightest circle the throttled flight holds
# with its bank inside the guidance's limit (docs/paths.md; the 3 m circle has the bank at its
# limit most of the way round). Run it with aerobat-banking-turn --scenario scenarios/circle_4m.yaml.
base_scenario: circle.yaml
duration: 12.5
path: !Circle
  radius: 4.0                     # m
  turn: right
  lead_in: 2.0                    # m, straight along x_W from the start
  altitude: 0.0                   # m, z of W
