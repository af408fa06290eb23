"""Seed 000: vision-based divided force guidance (tracker, law, controller, calibration)."""
