"""wirescan sim: synthetic power-line world, emulated autopilot, simulated camera, replay."""
