"""Behavioral cloning and DAgger: policies fitted to expert actions, deciding from observations
alone."""
