"""The ``ndae`` Mitsuba 3 BSDF: exactly renderer/'s BRDF, evaluated from bitmap textures (the exported maps).

Lambert(diffuse) + Cook-Torrance with anisotropic GGX D, separable Smith-GGX G and Schlick Fresnel (F0 = specular),
roughness used directly as alpha (clamped to [ALPHA_MIN, 1]). The normal texture is in tangent space (+X = texture
+u, +Z = surface normal); the shading frame is built as renderer.normals.shading_frame builds it: tangent = the
surface's +u direction orthogonalised against the mapped normal, bitangent = n x tangent.

Importance sampling: with probability p_spec a GGX visible-normal sample reflected about the microfacet normal,
otherwise a cosine-weighted direction, both in the mapped frame; ``pdf`` is that mixture's density, so the plugin
works under path tracing with any emitter, not only with point lights. p_spec = mean(F0) / (mean(F0) + mean(diffuse)),
clamped to [0.1, 0.9].

Parameters (textures or constants): ``diffuse``, ``specular`` (RGB), ``alpha_u``, ``alpha_v`` (float), ``normal``
(RGB, unbounded, tangent space; default (0, 0, 1)); or ``maps``: the file name of one exported frame
(``frame_NNNN.exr``), with optional ``uv_scale`` and ``filter_type`` (default bilinear). A Python plugin is defined
per Mitsuba variant: call :func:`register` after ``mi.set_variant``.
"""

from __future__ import annotations

import math

from ndae.renderer.brdf import ALPHA_MIN  # the same clamp as the JAX renderer
from ndae.scenes.variants import exr_worker

P_SPEC_RANGE = (0.1, 0.9)
_REGISTERED: set[str] = set()


def register(variant: str | None = None) -> str:
    """Register the ``ndae`` BSDF for the current (or given) variant; returns the variant name."""
    import mitsuba as mi

    if variant is not None:
        mi.set_variant(variant)
    variant = mi.variant()
    exr_worker()  # the scenes it goes into may read EXR textures and envmaps
    if variant not in _REGISTERED:
        cls = _bsdf_class()  # a subclass of this variant's mi.BSDF, built once per variant
        mi.register_bsdf("ndae", lambda props: cls(props))
        _REGISTERED.add(variant)
    return variant


def _frame_textures(maps: str, filter_type: str, props) -> dict:
    """The five textures of one exported frame (``maps``: a frame_NNNN.exr of ``ndae export``, resolved like any
    Mitsuba file name), with an optional ``uv_scale``."""
    import mitsuba as mi

    from ndae.export.exr import read_frame

    from .flash import ndae_bsdf

    path = str(mi.file_resolver().resolve(str(maps)))
    bsdf = ndae_bsdf(read_frame(path), filter_type=filter_type, uv_scale=float(props.get("uv_scale", 1.0)))
    return {k: mi.load_dict(bsdf[k]) for k in ("diffuse", "specular", "alpha_u", "alpha_v", "normal")}


# -- the model, in Dr.Jit arrays of the current variant (directions in the mapped shading frame)


def p_spec(kd, ks):
    """The probability of sampling the specular lobe: mean(F0) / (mean(F0) + mean(diffuse)), clamped."""
    import drjit as dr

    ms, md = dr.mean(ks), dr.mean(kd)
    return dr.clip(ms / dr.maximum(ms + md, 1e-8), *P_SPEC_RANGE)


def cook_torrance(wi, wo, kd, ks, au, av):
    """renderer.brdf.cook_torrance, term by term."""
    import drjit as dr

    h = dr.normalize(wi + wo)
    x, y, z = h.x / au, h.y / av, h.z
    d = dr.select(z > 0, 1.0 / (math.pi * au * av * dr.square(x * x + y * y + z * z)), 0.0)

    def g1(v):
        a2t2 = (dr.square(au * v.x) + dr.square(av * v.y)) / dr.maximum(dr.square(v.z), 1e-12)
        return 2.0 / (1.0 + dr.sqrt(1.0 + a2t2))

    f = ks + (1.0 - ks) * dr.power(1.0 - dr.clip(dr.dot(wi, h), 0.0, 1.0), 5.0)
    spec = f * (d * g1(wi) * g1(wo) / (4.0 * dr.maximum(wi.z, 1e-6) * dr.maximum(wo.z, 1e-6)))
    return kd / math.pi + spec


def mixture_pdf(wi, wo, kd, ks, au, av):
    """The density of :meth:`sample`'s directions: cosine-weighted diffuse mixed with GGX visible normals."""
    import drjit as dr
    import mitsuba as mi

    p = p_spec(kd, ks)
    h = dr.normalize(wi + wo)
    distr = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, au, av, True)
    spec = distr.pdf(wi, h) / dr.maximum(4.0 * dr.dot(wo, h), 1e-12)
    spec = dr.select(dr.dot(wo, h) > 0, spec, 0.0)
    return (1.0 - p) * dr.maximum(wo.z, 0.0) / math.pi + p * spec


def mapped_frame(si, normal, active):
    """Tangent space = (+u direction, normal x it, normal) of the surface, in local coordinates; the mapped normal
    (the ``normal`` texture, or none) lives in it, and the shading tangent is +u orthogonalised against it."""
    import drjit as dr
    import mitsuba as mi

    z = mi.Vector3f(0, 0, 1)
    u = si.sh_frame.to_local(si.dp_du)
    u = dr.select(dr.squared_norm(u - z * u.z) > 1e-12, u - z * u.z, mi.Vector3f(1, 0, 0))  # no UVs: local x
    t0 = dr.normalize(u)
    if normal is None:
        return mi.Frame3f(t0, dr.cross(z, t0), z)
    c = normal.eval(si, active)
    n = dr.normalize(c[0] * t0 + c[1] * dr.cross(z, t0) + c[2] * z)
    t = dr.normalize(t0 - n * dr.dot(n, t0))
    return mi.Frame3f(t, dr.cross(n, t), n)


def _valid(si, wo_local, wi_m, wo_m):
    import mitsuba as mi

    return (mi.Frame3f.cos_theta(si.wi) > 0) & (mi.Frame3f.cos_theta(wo_local) > 0) & (wi_m.z > 0) & (wo_m.z > 0)


def _bsdf_class():
    """The plugin class for the current variant (mi.BSDF is a different class in each variant)."""
    import drjit as dr
    import mitsuba as mi

    class NdaeBSDF(mi.BSDF):
        def __init__(self, props):
            mi.BSDF.__init__(self, props)
            if "maps" in props:  # one frame of an export folder: the textures come from its EXR
                textures = _frame_textures(props["maps"], props.get("filter_type", "bilinear"), props)
                self.diffuse, self.specular = textures["diffuse"], textures["specular"]
                self.alpha_u, self.alpha_v, self.normal = textures["alpha_u"], textures["alpha_v"], textures["normal"]
            else:
                self.diffuse = props.get_texture("diffuse", 0.5)
                self.specular = props.get_texture("specular", 0.04)
                self.alpha_u = props.get_texture("alpha_u", 0.3)
                self.alpha_v = props.get_texture("alpha_v", 0.3)
                self.normal = props.get_unbounded_texture("normal") if "normal" in props else None
            f = mi.BSDFFlags
            diffuse, glossy, front = f.DiffuseReflection, f.GlossyReflection, f.FrontSide
            self.m_components = [diffuse | front, glossy | front | f.Anisotropic]
            self.m_flags = diffuse | glossy | front | f.Anisotropic | f.SpatiallyVarying

        def _local(self, si, wo, active):
            """The shading frame, both directions in it and the material at the hit."""
            frame = mapped_frame(si, self.normal, active)
            kd = self.diffuse.eval(si, active)
            ks = self.specular.eval(si, active)
            au = dr.clip(self.alpha_u.eval_1(si, active), ALPHA_MIN, 1.0)
            av = dr.clip(self.alpha_v.eval_1(si, active), ALPHA_MIN, 1.0)
            return frame, frame.to_local(si.wi), None if wo is None else frame.to_local(wo), (kd, ks, au, av)

        def eval(self, ctx, si, wo, active=True):
            _, wi_m, wo_m, params = self._local(si, wo, active)
            value = cook_torrance(wo_m, wi_m, *params) * dr.maximum(wo_m.z, 0.0)  # wo = towards the light
            return dr.select(active & _valid(si, wo, wi_m, wo_m), value, 0.0)

        def pdf(self, ctx, si, wo, active=True):
            _, wi_m, wo_m, params = self._local(si, wo, active)
            return dr.select(active & _valid(si, wo, wi_m, wo_m), mixture_pdf(wi_m, wo_m, *params), 0.0)

        def eval_pdf(self, ctx, si, wo, active=True):
            return self.eval(ctx, si, wo, active), self.pdf(ctx, si, wo, active)

        def sample(self, ctx, si, sample1, sample2, active=True):
            frame, wi_m, _, params = self._local(si, None, active)
            kd, ks, au, av = params
            distr = mi.MicrofacetDistribution(mi.MicrofacetType.GGX, au, av, True)
            m, _ = distr.sample(wi_m, sample2)
            choose_spec = sample1 < p_spec(kd, ks)
            wo_spec = 2.0 * dr.dot(wi_m, m) * m - wi_m  # the view direction reflected about the microfacet normal
            wo_m = dr.select(choose_spec, wo_spec, mi.warp.square_to_cosine_hemisphere(sample2))
            bs = dr.zeros(mi.BSDFSample3f)
            bs.wo = frame.to_world(wo_m)
            bs.pdf = mixture_pdf(wi_m, wo_m, *params)
            bs.eta = 1.0
            bs.sampled_type = mi.UInt32(
                dr.select(choose_spec, +mi.BSDFFlags.GlossyReflection, +mi.BSDFFlags.DiffuseReflection)
            )
            bs.sampled_component = dr.select(choose_spec, mi.UInt32(1), mi.UInt32(0))
            ok = active & _valid(si, bs.wo, wi_m, wo_m) & (bs.pdf > 0)
            value = cook_torrance(wo_m, wi_m, *params) * dr.maximum(wo_m.z, 0.0)
            weight = dr.select(ok, value / dr.maximum(bs.pdf, 1e-20), 0.0)
            bs.pdf = dr.select(ok, bs.pdf, 0.0)
            return bs, weight

        def traverse(self, callback):
            for name in ("diffuse", "specular", "alpha_u", "alpha_v", "normal"):
                if getattr(self, name) is not None:
                    callback.put(name, getattr(self, name), mi.ParamFlags.Differentiable)

        def to_string(self):
            return "NdaeBSDF[lambert + anisotropic GGX Cook-Torrance, Schlick F0 = specular]"

    return NdaeBSDF
