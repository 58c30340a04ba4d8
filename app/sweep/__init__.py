"""Population sweeps: the method run headless on many scenarios (docs/sweeps.md).

``spec`` (the spec, dotted keys, the cases), ``case`` (``run_case``: one case's rows),
``engine`` (where cases run: this process, loky or Dask), ``output`` (the folder: runs.csv,
Parquet, summary, plots), ``run`` (a whole sweep, the progress line, the CLI command).
"""
