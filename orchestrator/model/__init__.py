"""The application: what is simulated: scenario files, the formation generator."""
