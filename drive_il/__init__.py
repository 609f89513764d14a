"""drive-il: an autonomous-driving imitation benchmark on highway-env."""

__version__ = "0.1.0"
