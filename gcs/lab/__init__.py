"""The laboratory: the bundled simulated fleet and the virtual-clock run of the whole stack
(``harness``), the paper's experiments (``experiments``) and their plots and reports
(``report``), the UDP fuzzing scenarios (``fuzzrun``), and sweeps of many runs on Dask
(``sweep_spec``, ``sweep``, ``aggregate``, ``sweep_report``). The only ``gcs`` package that imports
``vehicle_sim``; imports ``gcs.edge`` and below."""
