namespace telehaptic { int placeholder() { return 0; } }
