"""The in-house analytic flash renderer (pure, differentiable JAX). Arrives with the svBRDF variant."""
