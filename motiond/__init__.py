"""motiond: real-time controller for hydraulic Stewart-platform motion simulators."""

__version__ = "0.1.0"
