"""ndae: Neural Differential Appearance Equations (Liu and Ritschel, ACM TOG 2024): time-varying textures and
svBRDFs learnt as neural ODEs, exported as EXR sequences, rendered in Mitsuba 3 and viewed in the browser.

The repository's top-level folders install as this package's subpackages: ``ndae.renderer`` (the flash renderer),
``ndae.ode`` (learning and sampling), ``ndae.export`` (files out), ``ndae.scenes`` (Mitsuba), ``ndae.metrics``,
``ndae.viewer`` and ``ndae.pipeline`` (the command line); docs/architecture.md says who owns what.
"""

from .ode import __version__

__all__ = ["__version__"]
