"""Many inputs, one command, on a dask cluster.

Each input is the single-input ``tissue-sim`` command, run as a task on a
``dask.distributed`` cluster (an embedded ``LocalCluster`` by default).

inputs.py expands files, folders and globs into inputs; tasks.py runs one input (the
command line's own code path, in the worker's process); runner.py schedules them, shows
progress and skips inputs whose result is current; summary.py turns the results into one
table (CSV, Parquet) and report.py into one page. Dask is an optional dependency (the
``batch`` extra): nothing outside this package imports it.
"""
