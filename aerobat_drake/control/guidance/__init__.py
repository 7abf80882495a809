"""Path following: paths as scenario data and the guidance law that turns one into the controllers' roll and
altitude references.

- ``paths.py``: a circle, a figure-eight and waypoints joined by turns (closest point, course, curvature,
  altitude), and ``PathChoice``.
- ``law.py``: the ``Guidance`` LeafSystem (Nelson's vector field with a coordinated-turn feed-forward).
"""
