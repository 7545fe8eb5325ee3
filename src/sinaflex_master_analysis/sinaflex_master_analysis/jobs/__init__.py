"""The Dask layer: many-task jobs (study, optimize, fleet replay) on a distributed cluster."""
