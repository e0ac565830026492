"""Mechanics: elements, parameters, models, presets, the stepper and its references.

The bottom layer: it imports nothing else of the package.
"""
