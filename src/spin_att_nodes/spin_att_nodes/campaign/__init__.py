"""Monte Carlo campaigns on Dask (issue 15): many simulated flights, scored and compared.

``spec.py`` parses a campaign SPEC (base scenario, seeds, grid or random sampling over dotted
fields); ``task.py`` runs one flight (simulate, process, score) as a pure function of (spec,
run id); ``runner.py`` runs the tasks on a Dask cluster and keeps ``DIR/runs.parquet``;
``report.py`` turns that table into per-variant statistics and figures.
"""
