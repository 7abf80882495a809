"""The robot, Σ_Full: the SDFormat model and its generator, the multibody plant, the linkage's kinematics, the
wing planform, the crank motor (the generator) and the six regulator servos.

- ``kinematics.py``: the six loop-closure equations of one armwing (``solve_armwing``), the regulators'
  nominal lengths and strokes.
- ``planform.py``: the group's segment planforms, the strips' chords and force points.
- ``model_file.py``: writes and locates ``models/aerobat.sdf`` and the membrane meshes.
- ``plant.py``: the discrete (SAP) MultibodyPlant with its PD-driven cranks and regulator joints.
- ``generator.py``: the motor: the cranks' set point from the frequency command, and the motor's work.
- ``regulators.py``: the regulator servos, their strokes, rate limit and faults.

Nothing here imports from the rest of the package but ``config`` and ``io``.
"""
