# Two short flights, one without and one with a lateral gust: the campaign machinery end to end
# (tests/test_campaign.py). Flies the paper's banking turn for 0.3 s, before the bank begins.
base_scenario: ../scenarios/banking_turn.yaml
duration: 0.3
variations:
  grid:
    disturbances.gust.amplitude: [0.0, 0.5]   # m/s, along +y_W
    disturbances.gust.start: [0.05]           # s
    disturbances.gust.duration: [0.2]         # s
