"""Pioneer 3-AT and Pioneer Arm over ARCOS (package being built)."""
