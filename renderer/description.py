"""The flash model in words and numbers, for the manifests of exported maps (export/ and scenes/ write it;
renderer/ owns what it says)."""

from __future__ import annotations

from .brdf import ALPHA_MIN
from .geometry import CAMERA, FOV_DEG, HALF_EXTENT, LIGHT_Z


def describe(anisotropy: str = "anisotropic") -> dict:
    """``brdf``, ``camera`` and ``flash`` entries of a manifest: the BRDF and its conventions, the capture camera,
    the flash and the tone map."""
    return {
        "brdf": {
            "model": "lambert + cook-torrance",
            "distribution": "ggx",
            "anisotropy": anisotropy,
            "masking": "separable smith-ggx",
            "fresnel": "schlick, F0 = specular",
            "alpha": f"roughness used directly as GGX alpha, clamped to [{ALPHA_MIN}, 1]",
            "tangent": "texture +u (image right) orthogonalised against the normal; bitangent = n x t",
            "normal": "from height: per-pixel central differences, edge padding, n = normalize(-dh/dx, -dh/dy, 1)",
        },
        "camera": {
            "type": "pinhole",
            "fov_deg": FOV_DEG,
            "position": list(CAMERA),
            "look_at": [0.0, 0.0, 0.0],
            "up": [0.0, 1.0, 0.0],
            "plane": f"z = 0, x and y in [-{HALF_EXTENT:.6f}, {HALF_EXTENT:.6f}]",
        },
        "flash": {
            "type": "point",
            "z": LIGHT_Z,
            "capture_position": [0.0, 0.0],
            "falloff": "inverse square",
            "tonemap": "clip(x, 1e-6, 1) ** (1 / 2.2)",
        },
    }
