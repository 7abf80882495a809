# One second of 10 Hz flapping with the regulators held at their nominal lengths, body welded to the world.
# Every value not given here takes the code's default (the paper's and the reference's values).
duration: 1.0
plant:
  free_floating: false
  time_step: 1.0e-4
generator:
  frequency: 10.0
