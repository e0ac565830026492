"""Identification: the effect catalog, fitting, diagnosis, synthetic data and reports.

Uses mechanics, runtime and io.
"""
