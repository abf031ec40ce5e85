"""ram_drake: retrieval-based affordance transfer (RAM) for robot manipulation, as a Drake diagram."""

__version__ = "0.1.0"
