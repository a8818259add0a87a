"""The package version (one place; `swarm_mj.__version__` and the metrics read it)."""

__version__ = "0.1.0"
