"""Runs: the zarr run store, solver hooks, sweeps."""
