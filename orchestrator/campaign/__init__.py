"""The application: many runs: campaign files, Dask execution, the scoring, the campaign report."""
