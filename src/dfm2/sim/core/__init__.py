"""The simulator's shared core: box geometry, the pybullet box-world builder and RGB-D
+ label camera, scenario-file schema machinery (TOML), episode results and world
step guards. Imports nothing of sim.drone or sim.ground.
"""
