"""Shared by every study: the suite skeleton and worker pool, the calibration run,
run folders and their config.json, CLI options and progress, metric figures.
Imports no study package.
"""
