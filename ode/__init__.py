"""The learned part of ndae: exemplars, the UNet vector field, the ODE solve, features and losses, training,
sampling."""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("ndae")
except _metadata.PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0+unknown"
