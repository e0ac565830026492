"""Teleoperation: model-mediated predictors, the passivity layer and the closed-loop bench.

Uses every core layer before it.
"""
