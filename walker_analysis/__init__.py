"""Gait analysis of walker trials (step detection, statistics, monitoring)."""
