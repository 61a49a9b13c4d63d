"""The application: one run end to end: the profile of a system, the runner, its files, other tools."""
