"""Evaluation: synthetic characterisation, benchmarks, metrics and reports."""
