"""Studies over many flights: robustness campaigns on Dask, the performance benchmark, the fidelity study and
the aerodynamic validation against a panel method.

- ``campaign_file.py``: a campaign's file, expanded into validated flights.
- ``campaign.py``: the campaign on a Dask cluster, resumable, with its summary and plots.
- ``benchmark.py``: the performance report (``aerobat-benchmark``).
- ``fidelity_study.py``: the fidelity profiles against the paper's on shipped flights.
- ``aero_validation.py``: Σ_Aero on a plain wing against PteraSoftware (``aerobat-validate-aero``).
"""
