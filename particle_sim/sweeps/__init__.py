"""Parametric sweeps and critical diameters on Dask distributed (`particle-sim sweep|threshold`).

`spec` reads and validates a sweep file (SPEC §6) into grid points; `tasks` holds what a worker
runs (one batch of a point's particles, one bisection step); `outputs` the Parquet fates, the
summary and thresholds CSVs; `cluster` the Dask client (a LocalCluster or a scheduler's address);
`runner` and `threshold` drive a sweep and a bisection from the client.
"""
