"""Embedded simulator: warehouse worlds with wind hazards, a PX4-style quadrotor
(PyFlyt QuadX on pybullet) and an RGB-D + semantic camera.

Nothing PyFlyt- or pybullet-specific leaves this package: agents see only
:mod:`dfm2.types` observations and commands.
"""
