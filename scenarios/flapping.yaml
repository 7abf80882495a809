# One second of 10 Hz flapping with the regulators held at their nominal lengths, body welded to the world,
# in vacuum (a bench test of the linkage). Every value not given here takes the code's default.
duration: 1.0
aerodynamics: false
control: false
plant:
  mount: welded
  time_step: 1.0e-4
generator:
  frequency: 10.0
