"""The drone embodiment: warehouse scenarios (specs, TOML files, seeded generator), fan
/ vent / window wind fields, the PyFlyt QuadX vehicle and the DroneWorld.
"""
