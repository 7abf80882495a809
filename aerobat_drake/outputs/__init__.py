"""What a flight leaves behind: its metrics and the paper's criteria, its figures, its Meshcat replay, and the
diagrams' graphs.

- ``metrics.py``: a run's metrics (``run_metrics``) and the paper's flight criteria.
- ``plotting.py``: the paper's figures.
- ``replay.py``: the Meshcat visualizer with force arrows and the self-contained HTML replay.
- ``graphs.py``: the diagrams' Graphviz text, rendered and checked against the committed files.
"""
