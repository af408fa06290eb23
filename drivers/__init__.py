"""Device drivers, installed as `telehaptic.drivers`: one package per device.

Each device package holds its protocol codec, its client and its emulator side by side, and knows
nothing of the application. Byte-stream devices open a `transport.Transport` from a URL.
"""
