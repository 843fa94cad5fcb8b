"""Coordinator of the inflatables co-simulation: scenes, time loop, launcher, results (the wire
protocol is the package ``transport``)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("inflatables")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"
