"""The air, Σ_Aero: the strips' indicial aerodynamics and their kernels, the wind, the wake, and Σ_Aero driven
without a plant.

- ``indicial_aero.py``: ``IndicialAero``, the LeafSystem of 16 strips with Wagner lag states and Prandtl's
  lifting line, and its config ``AeroConfig``.
- ``kernels.py``: the per-step strip arithmetic, compiled with Numba.
- ``wind.py``: the wind source (constant wind, 1-cosine gust, Dryden turbulence).
- ``wake.py``: the prescribed horseshoe-vortex wake and its vorticity maps.
- ``prescribed_motion.py``: bodies' poses and velocities as functions of time, for Σ_Aero without a plant.
- ``plain_wing.py``: Σ_Aero alone on a plain flapping, plunging or pitching wing (the validation's harness).

Imports only ``robot`` below it.
"""
