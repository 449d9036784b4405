"""Gait generators, leg kinematics and static stability (pure math, no MuJoCo)."""
