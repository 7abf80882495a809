"""aerobat_drake: a Drake model of the Aerobat morphing-wing flapping robot and its controllers.

A reader starts at ``scenario.py`` (the Scenario: one YAML document that defines a run), ``config.py`` (typed,
layered loading and its validation) and ``diagram.py`` (the one builder that wires a Scenario into a Diagram,
and the runner). The parts of the cascade are subpackages, each importing only those below it:

    studies/   campaigns, the benchmark, the fidelity study, the aerodynamic validation
    outputs/   metrics, figures, the Meshcat replay, the diagrams' graphs
    control/   the cycle MPC, the collocation controller, the cascade; the reference; guidance/
    sensing/   the body sensor, the IMU, the estimators
    flight/    trims, the flap-cycle map and its linearisation: the models the controllers load
    aero/      Σ_Aero and its kernels, the wind, the wake, prescribed motions, the plain-wing harness
    robot/     the SDF model, the plant, kinematics, planform, generator and motor, regulators

``io.py`` writes files atomically for all of them. Shipped model files are in ``models/``.
"""
