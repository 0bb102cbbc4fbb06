"""Server scripts run by path with another environment's python; they import nothing from simpact."""
