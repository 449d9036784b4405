"""Layer 1, base: errors, configuration validation, constants, signal guard, progress bars.

Imports nothing else of comet_sim, and neither MuJoCo nor matplotlib.
"""
