"""Outputs: trajectory files (`trajectory`) and plots (`plot`)."""
