"""The application: what a run is worth: the summary, the figures, the report."""
