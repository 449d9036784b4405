"""MJCF models shipped as package data.

``comet_sim.models.path("comet3/scene.xml")`` returns the absolute path of a model file,
wherever the package is installed.
"""
from pathlib import Path

ROOT = Path(__file__).resolve().parent


def path(rel: str) -> Path:
    """Absolute path of a file under ``models/``; raises FileNotFoundError if missing."""
    p = ROOT / rel
    if not p.exists():
        raise FileNotFoundError(f"model file not found: {p}")
    return p
