"""Seed 001 grasp teleoperation: master and slave sides, the UDP link, the grasp session."""
