"""The learned part of ndae: exemplars, the UNet vector field, the ODE solve, features and losses, training, sampling."""

__version__ = "0.1.0"
