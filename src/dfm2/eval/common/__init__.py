"""Shared by every study: the spawn worker pool and result collection, summary
statistics, CLI progress and tables. Imports no study package.
"""
