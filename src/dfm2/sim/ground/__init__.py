"""The wheeled-robot embodiment: corridor scenarios (specs, TOML files, seeded
generator), the unicycle robot and laser, the visual-odometry degradation model and
the GroundWorld.
"""
