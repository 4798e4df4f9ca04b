"""celld, the cell controller daemon: station state machines, plan cache, Zenoh, Rerun."""

__version__ = "0.1.0"
