"""svBRDF map packing for viewing: per-frame sheets in the layout of the paper's figures (D, S, Ru, Rv, N)."""

from __future__ import annotations

import numpy as np
from jaxtyping import Float

SHEET_ORDER = ("diffuse", "specular", "roughness u", "roughness v", "normal")


def map_sheets(
    diffuse: Float[np.ndarray, "n s s 3"],
    specular: Float[np.ndarray, "n s s 3"],
    roughness: Float[np.ndarray, "n s s 2"],
    normal: Float[np.ndarray, "n s s 3"],
    gap: int = 2,
) -> Float[np.ndarray, "n s w 3"]:
    """Per frame, left to right: diffuse, specular, roughness u, roughness v (grey), normal (xyz * 0.5 + 0.5),
    separated by ``gap`` white columns; values in [0, 1]."""
    grey = lambda a: np.repeat(a[..., None], 3, axis=-1)
    panels = [diffuse, specular, grey(roughness[..., 0]), grey(roughness[..., 1]), normal * 0.5 + 0.5]
    n, s = diffuse.shape[:2]
    spacer = np.ones((n, s, gap, 3), np.float32)
    out = []
    for i, p in enumerate(panels):
        out += ([spacer] if i else []) + [np.clip(p, 0.0, 1.0).astype(np.float32)]
    return np.concatenate(out, axis=2)
