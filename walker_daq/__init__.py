"""Data acquisition for the passive dynamic walker testbed (sensors, recording)."""
