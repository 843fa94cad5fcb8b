"""Coordinator of the inflatables co-simulation: scenes, time loop, transport, results."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("inflatables")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
