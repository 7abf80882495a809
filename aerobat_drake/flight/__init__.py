"""The flights the controllers are built around, and the model files that hold them.

- ``trim.py``: the cycle-averaged aerodynamics of a gait on a steadily moving body and its trim.
- ``flap_cycle.py``: one wing beat of the whole robot as a map, its periodic flights and their Jacobians.
- ``flap_cycle_model.py``: ``FlapCycleModel``, that map linearised at a periodic flight (the cycle MPC's).
- ``trim_file.py``: ``models/trim.json``, read once per process.

The makers here take a built diagram's handles from their caller (``aerobat-trim``), so that nothing here
builds or flies a diagram of its own.
"""
