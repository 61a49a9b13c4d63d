"""FMU source scripts (thin adapters over :mod:`formation_law`)."""
