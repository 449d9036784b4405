"""Layer 6, experiments: walk (save a run), compare, stand, identify, gyro, sweep, bench."""
