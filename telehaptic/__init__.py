"""telehaptic: haptic teleoperation on real hardware and on faithful device emulators."""

__version__ = "0.1.0"
