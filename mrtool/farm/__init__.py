"""Farm scale: recipe builds and huge AO bakes on a Dask distributed cluster (issue 8).

- `scheduler`: what ``--scheduler ADDRESS`` / ``MRTOOL_SCHEDULER`` may say, and connecting to it
  with bounded waits.
- `executor`: `DaskExecutor`, the pipeline's `Executor` interface on a Dask cluster (products run
  as Dask tasks; the cache folder is shared by every machine).
- `ao`: the azimuth-split AO bake (each task sweeps a subset of directions over the whole torus
  and returns its share of the polygon sums; the sums add exactly, so the result is bit-identical
  to a local bake).

Dask is an optional dependency (``pip install 'mrtool[farm]'``): nothing here imports it at module
level, and the local executor never imports this package. docs/farm.md explains a deployment.
"""
