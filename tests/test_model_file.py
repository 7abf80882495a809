"""The committed model file is the generator's output, and it carries the reference's masses and loops."""

import numpy as np
import pytest
from pydrake.systems.framework import DiagramBuilder

from aerobat_drake.robot.model_file import MODELS_DIR, ModelConfig, aerobat_sdf, membrane_meshes
from aerobat_drake.robot.plant import PlantConfig, add_aerobat


def test_committed_model_matches_the_generator():
    assert (MODELS_DIR / "aerobat.sdf").read_text() == aerobat_sdf(), "run scripts/generate_model.py"
    for name, text in membrane_meshes().items():
        assert (MODELS_DIR / "meshes" / name).read_text() == text, "run scripts/generate_model.py"


def test_plant_mass_structure_and_loops():
    aerobat = add_aerobat(DiagramBuilder(), PlantConfig())
    plant = aerobat.plant
    context = plant.CreateDefaultContext()
    # The 24 g flight article: the reference's body 12.84 g and per wing humerus 1.705 g and radius 3.711 g.
    assert plant.CalcTotalMass(context) == pytest.approx(12.84e-3 + 2 * (1.705e-3 + 3.711e-3), rel=1e-9)
    assert plant.num_constraints() == 6                # J4, J8, J10 on each wing
    assert plant.num_actuators() == 8                  # two cranks, six regulators
    assert plant.num_velocities() == 6 + 2 * 10        # free body; ten joints a wing
    assert plant.get_discrete_contact_solver().name == "kSap"
    for side in ("left", "right"):
        for name in ("l3b", "l5a", "l5b"):
            assert type(aerobat.joint(f"{side}_{name}")).__name__ == "PrismaticJoint"


def test_changed_mass_goes_into_the_plant():
    aerobat = add_aerobat(DiagramBuilder(), PlantConfig(model=ModelConfig(body_mass=20e-3)))
    total = aerobat.plant.CalcTotalMass(aerobat.plant.CreateDefaultContext())
    assert total == pytest.approx(23.672e-3 + 20e-3 - 12.84e-3)


def test_wings_are_mirror_images():
    aerobat = add_aerobat(DiagramBuilder(), PlantConfig(mount="welded"))
    plant = aerobat.plant
    context = plant.CreateDefaultContext()
    aerobat.set_posture(context, 0.4, np.tile([8e-3, 12e-3, 10.5e-3], 2), 62.8)
    for part in ("humerus", "radius", "link5"):
        left = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(f"left_{part}")).translation()
        right = plant.EvalBodyPoseInWorld(context, plant.GetBodyByName(f"right_{part}")).translation()
        np.testing.assert_allclose(right, left * [1, -1, 1], atol=1e-12)
