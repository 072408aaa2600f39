"""Sort-last rendering and frame-parallel movies on Dask distributed (docs/distributed.md)."""
