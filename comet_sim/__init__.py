"""comet-sim runtime: model access, hydraulics, closed loop, logging, reports, CLI."""
__version__ = "0.1.0"
