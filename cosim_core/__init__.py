"""The generic co-simulation core: components (the one seam), systems and SSP, the master with
its orderings and step observers, checks, results on disk. It knows nothing of robots, of the
formation application or of any transport."""
