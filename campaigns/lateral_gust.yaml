# A lateral 1-cosine gust during the bank: its amplitude on a grid, its start drawn at random inside the
# roll criteria's window 1.3-3.8 s (the same ten starts for every amplitude; the calm flight is flown once).
# 9 amplitudes x 10 starts + 1 calm flight = 91 flights of 4 s (about 22 s of one core each here); the
# amplitudes are finer between 0.25 and 0.5 m/s, where the share that meets the roll criteria falls.
base_scenario: ../scenarios/banking_turn_10hz.yaml  # the flight docs/campaigns.md's results are of
fidelity: paper                  # as they were flown (campaigns fly "fast" unless told)
duration: 4.0                                   # s: the roll criteria's window ends at 3.8 s
variations:
  grid:
    disturbances.gust.amplitude: [0.0, 0.25, 0.3, 0.35, 0.4, 0.45, 0.5, 0.75, 1.0, 1.5]   # m/s (airspeed 2.1 m/s)
    disturbances.gust.direction: [[0.0, 1.0, 0.0]]                  # +y_W: from the robot's right at the start
    disturbances.gust.duration: [0.3]                               # s, three wing beats
  random:
    samples: 10
    seed: 0
    fields:
      disturbances.gust.start: {uniform: [1.3, 3.5]}                # s: the gust is over by 3.8 s
