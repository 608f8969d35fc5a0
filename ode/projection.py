"""Projections from the latent state z to appearance, and the losses each variant trains with.

The paper's own abstraction: one ODE, one trainer, one sampler; a variant is only a projection plus its losses
(:class:`Variant` is the contract). The trainer calls ``variant.loss(phase, model, z, target, key)``; the sampler
calls ``variant.appearance``; dynamics transfer calls ``picture`` / ``with_picture``.
"""

from __future__ import annotations

import dataclasses
from abc import abstractmethod
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.typing import ArrayLike
from jaxtyping import Array, Float, PRNGKeyArray

from ndae import renderer

from .config import LOSS_WEIGHTS, ConfigError
from .features import FeatureNet
from .losses import LOSSES, distil, highlight, mean_colour, palette, range_penalty_l1, range_penalty_l2
from .unet import UNet, UNetConfig

CENTRE_LIGHT = renderer.LIGHTS["centre"]  # the capture flash, next to the lens


class Model(eqx.Module):
    """Everything that is trained: the vector field, plus per-variant scalars (e.g. the flash's log-intensity).
    A frame-wise baseline optimises states directly and has no field."""

    field: UNet | None
    extra: dict

    def __call__(self, t, z):
        return self.field(t, z)


class Variant(eqx.Module):
    """What the trainer, the sampler and the commands ask of a variant: a fresh model and initial noise, the size
    the ODE runs at, the appearance of a state, and the loss of each phase it names in ``phases``.

    Every variant keeps a picture in latent channels 0-2, mapped from [-1, 1] to [0, 1] (RGB: the image; svBRDF: the
    diffuse albedo); dynamics transfer reads and replaces it."""

    phases: ClassVar[tuple[str, ...]]  # the losses a training phase may name
    has_maps: ClassVar[bool] = False  # whether ``maps(z)`` gives svBRDF maps (relight, export, render need them)
    picture_is: ClassVar[str]  # what the picture channels hold, in words (dynamics transfer reports it)
    label: ClassVar[str]  # the variant's name in tables and messages

    @classmethod
    @abstractmethod
    def from_config(cls, cfg, features: FeatureNet | None) -> Variant: ...

    @classmethod
    def check_config(cls, cfg) -> None:
        """ConfigErrors for the sizes this variant cannot train at (the rest of a config is checked by its own
        ``check``)."""
        if cfg.size % cfg.unet.multiple:
            raise ConfigError(f"size {cfg.size} must be a multiple of {cfg.unet.multiple} for this network")

    @abstractmethod
    def init_model(self, unet: UNetConfig, key: PRNGKeyArray) -> Model: ...

    @classmethod
    @abstractmethod
    def ode_size(cls, cfg) -> int:
        """The spatial size the ODE is trained at."""

    @classmethod
    def with_size(cls, cfg, size: int):
        """The config at another frame size (what ``--size`` means for this variant)."""
        return dataclasses.replace(cfg, size=size)

    @classmethod
    def renders_per_loss(cls, cfg) -> int:
        """How many ODE-sized renders (and their features) one loss evaluation holds (the memory guard's count)."""
        return 1

    @classmethod
    @abstractmethod
    def shown_channels(cls, cfg) -> int:
        """How many leading latent channels the appearance is made of; the rest are free (hidden)."""

    @abstractmethod
    def appearance(self, model: Model, z: Float[Array, "h w c"]) -> Float[Array, "h w 3"]: ...

    @abstractmethod
    def loss(self, phase: str, model: Model, z, target, key) -> Float[Array, ""]: ...

    def noise(self, key: PRNGKeyArray, size: int, channels: int) -> Float[Array, "s s c"]:
        """The initial state at t_I: Gaussian noise of standard deviation ``noise_std`` (the paper's is 1)."""
        return self.noise_std * jax.random.normal(key, (size, size, channels))

    def picture(self, z: Float[Array, "... c"]) -> Float[Array, "... 3"]:
        return z[..., :3] * 0.5 + 0.5

    def with_picture(self, z: Float[Array, "... c"], picture: Float[Array, "... 3"]) -> Float[Array, "... c"]:
        return jnp.concatenate([picture * 2.0 - 1.0, z[..., 3:]], axis=-1)

    def picture_of(self, image: Float[ArrayLike, "h w 3"]) -> Float[ArrayLike, "h w 3"]:
        """A displayed picture (sRGB-like, [0, 1]) in the space the picture channels hold."""
        return image


class RGBVariant(Variant):
    """C = 3 + 9 channels; image = first 3 channels mapped from [-1, 1] to [0, 1]; global texture loss (plus
    ``colour_weight`` times the mean-colour term against the frame: 0, the paper's)."""

    features: FeatureNet | None
    distance: str = eqx.field(static=True, default="swd")
    penalty_weight: float = eqx.field(static=True, default=100.0)
    colour_weight: float = eqx.field(static=True, default=0.0)
    gradient_weight: float = eqx.field(static=True, default=0.0)
    noise_std: float = eqx.field(static=True, default=1.0)
    kind: str = eqx.field(static=True, default="rgb")
    phases: ClassVar[tuple[str, ...]] = ("global", "distil")
    picture_is: ClassVar[str] = "the image (latent channels 0-2)"
    label: ClassVar[str] = "RGB"

    @classmethod
    def from_config(cls, cfg, features: FeatureNet | None) -> RGBVariant:
        return cls(
            features,
            distance=cfg.distance,
            penalty_weight=cfg.penalty_weight,
            colour_weight=cfg.colour_weight,
            gradient_weight=cfg.gradient_weight,
            noise_std=cfg.noise_std,
        )

    @classmethod
    def check_config(cls, cfg) -> None:
        """As every variant's, and no weight of an svBRDF loss term (``LOSS_WEIGHTS`` but the mean colour's) and no
        vignetting, flash intensity, supersampling or roughness floor (the flash render's)."""
        super().check_config(cfg)
        svbrdf_terms = [n for n in LOSS_WEIGHTS if n not in ("colour_weight", "gradient_weight")]
        for name in (*svbrdf_terms, "vignetting", "roughness_min"):
            if value := getattr(cfg, name):
                raise ConfigError(f"field '{name}' applies to --kind svbrdf only; it must be 0, got {value}")
        for name in ("intensity_init", "supersample"):
            if (value := getattr(cfg, name)) != 1:
                raise ConfigError(f"field '{name}' applies to --kind svbrdf only; it must be 1, got {value}")
        if any(p.crop or p.crops for p in cfg.phases):
            raise ConfigError("a phase's 'crop' and 'crops' apply to --kind svbrdf only; they must be 0")

    def init_model(self, unet: UNetConfig, key: PRNGKeyArray) -> Model:
        return Model(UNet(unet, key=key), {})

    @classmethod
    def ode_size(cls, cfg) -> int:
        """The exemplar's size."""
        return cfg.size

    @classmethod
    def shown_channels(cls, cfg) -> int:
        """The image's three."""
        return 3

    def appearance(self, model: Model, z: Float[Array, "h w c"]) -> Float[Array, "h w 3"]:
        return z[..., :3] * 0.5 + 0.5

    def loss(
        self, phase: str, model: Model, z: Float[Array, "h w c"], target: Float[Array, "th tw k"], key
    ) -> Float[Array, ""]:
        if phase == "distil":
            return distil(z, target, self.gradient_weight, key)
        if phase != "global":
            raise ValueError(f"RGB variant has no '{phase}' loss")
        image = self.appearance(model, z)
        loss = self.image_loss(image, self.features(target), key)
        if self.colour_weight:
            loss = loss + self.colour_weight * mean_colour(image, target)
        return loss

    def image_loss(self, image: Float[Array, "h w 3"], target_features: list, key) -> Float[Array, ""]:
        """Texture distance of an image to a target's features + the out-of-range penalty (also the frame-wise
        baseline's loss, which optimises images directly against fixed target features)."""
        d = LOSSES[self.distance](self.features(image), target_features, key)
        return d + self.penalty_weight * range_penalty_l1(image)


def map_channels(brdf: str) -> int:
    """Latent channels holding BRDF maps before the height channel: 8 anisotropic, 7 isotropic. It is also the
    height channel's index."""
    return {"anisotropic": 8, "isotropic": 7}[brdf]


def svbrdf_channels(brdf: str) -> int:
    """Latent channels with a meaning (the maps and the height); the rest are free."""
    return map_channels(brdf) + 1


class SVBRDFVariant(Variant):
    """C = 9 + 9 channels (8 + 9 isotropic): channels 0-7 in [-1, 1] -> [0, 1] are diffuse RGB, specular RGB,
    roughness u, v (one roughness isotropic); the next is a raw height map; the rest are free. Appearance = flash
    render of the maps with a learned light intensity (``model.extra['log_intensity']``, from ``intensity_init``),
    recorded through the capture camera's vignetting cos^``vignetting`` (0: none, the paper's), each pixel the mean
    of ``supersample``^2 samples over its footprint of the bilinearly interpolated maps (1: its centre, the paper's);
    roughness at least ``roughness_min`` (0: the renderer's clamp, the paper's).

    The ODE runs at ``crop`` size while exemplar frames are ``full`` size. Losses: ``init`` compares renders of the
    latent pixels placed at random (shuffled) positions of the full frame, with those positions' light and view
    directions, a flat normal and the height pulled to zero; ``local`` compares texture statistics of the latent
    rendered as a crop at a random true position with the same crop of the frame (plus ``colour_weight`` times the
    squared distance of their mean colours, ``palette_weight`` times the SWD of their colours,
    ``highlight_weight`` times the render's brightness above the crop's brightest pixel, ``relief_weight`` times
    the height's mean squared slope: the tilt of the normals, which makes glints, ``tint_weight`` times the
    specular albedo's mean squared distance from grey and ``specular_weight`` times its mean).
    Both average ``crops`` draws."""

    features: FeatureNet | None
    full: int = eqx.field(static=True)
    crop: int = eqx.field(static=True)
    crops: int = eqx.field(static=True, default=36)
    brdf: str = eqx.field(static=True, default="anisotropic")
    distance: str = eqx.field(static=True, default="swd")
    penalty_weight: float = eqx.field(static=True, default=100.0)
    height_weight: float = eqx.field(static=True, default=1.0)
    colour_weight: float = eqx.field(static=True, default=0.0)
    gradient_weight: float = eqx.field(static=True, default=0.0)
    palette_weight: float = eqx.field(static=True, default=0.0)
    relief_weight: float = eqx.field(static=True, default=0.0)
    highlight_weight: float = eqx.field(static=True, default=0.0)
    tint_weight: float = eqx.field(static=True, default=0.0)
    specular_weight: float = eqx.field(static=True, default=0.0)
    vignetting: float = eqx.field(static=True, default=0.0)
    intensity_init: float = eqx.field(static=True, default=1.0)
    supersample: int = eqx.field(static=True, default=1)
    roughness_min: float = eqx.field(static=True, default=0.0)
    noise_std: float = eqx.field(static=True, default=1.0)
    kind: str = eqx.field(static=True, default="svbrdf")
    phases: ClassVar[tuple[str, ...]] = ("init", "local", "distil")
    has_maps: ClassVar[bool] = True
    label: ClassVar[str] = "svBRDF"
    picture_is: ClassVar[str] = (
        "the diffuse albedo (channels 0-2; the picture linearised with gamma 2.2); specular, roughness and height "
        "are the sampled state's"
    )

    @classmethod
    def check_config(cls, cfg) -> None:
        """The ODE runs at crop size: the crop, not the frame, must suit the network."""
        m = cfg.unet.multiple
        if not 0 < cfg.crop <= cfg.size or cfg.crop % m:
            raise ConfigError(
                f"crop size {cfg.crop} must be a positive multiple of {m} and at most the frame size {cfg.size}"
            )
        if cfg.unet.channels < svbrdf_channels(cfg.brdf):
            raise ConfigError(f"{cfg.unet.channels} latent channels cannot hold the {cfg.brdf} maps and a height")

    @classmethod
    def from_config(cls, cfg, features: FeatureNet | None) -> SVBRDFVariant:
        return cls(
            features,
            full=cfg.size,
            crop=cfg.crop,
            crops=cfg.crops,
            brdf=cfg.brdf,
            distance=cfg.distance,
            penalty_weight=cfg.penalty_weight,
            height_weight=cfg.height_weight,
            colour_weight=cfg.colour_weight,
            gradient_weight=cfg.gradient_weight,
            palette_weight=cfg.palette_weight,
            relief_weight=cfg.relief_weight,
            highlight_weight=cfg.highlight_weight,
            tint_weight=cfg.tint_weight,
            specular_weight=cfg.specular_weight,
            vignetting=cfg.vignetting,
            intensity_init=cfg.intensity_init,
            supersample=cfg.supersample,
            roughness_min=cfg.roughness_min,
            noise_std=cfg.noise_std,
        )

    def init_model(self, unet: UNetConfig, key: PRNGKeyArray) -> Model:
        return Model(UNet(unet, key=key), {"log_intensity": jnp.log(jnp.float32(self.intensity_init))})

    @classmethod
    def ode_size(cls, cfg) -> int:
        """The crop's size: the ODE runs on crops of the frame."""
        return cfg.crop

    @classmethod
    def renders_per_loss(cls, cfg) -> int:
        """Every crop (local loss) or pixel shuffle (init loss) of an iteration."""
        return cfg.crops

    @classmethod
    def shown_channels(cls, cfg) -> int:
        """The maps and the height."""
        return svbrdf_channels(cfg.brdf)

    @classmethod
    def with_size(cls, cfg, size: int):
        """The config at another frame size, each crop keeping its ratio to the frame (a multiple of the network's)."""
        m = cfg.unet.multiple

        def scaled(crop: int) -> int:
            return crop and max(m, round(size * crop / cfg.size / m) * m)

        def each(phases):
            return tuple(dataclasses.replace(p, crop=scaled(p.crop)) for p in phases)

        return dataclasses.replace(
            cfg, size=size, crop=scaled(cfg.crop), phases=each(cfg.phases), teacher_phases=each(cfg.teacher_phases)
        )

    def intensity(self, model: Model) -> Float[Array, ""]:
        return jnp.exp(model.extra["log_intensity"])

    def raw_maps(self, z: Float[Array, "... c"]) -> renderer.SvbrdfMaps:
        """The maps as the latent holds them (may leave their range; the penalty sees these)."""
        mc = map_channels(self.brdf)
        v = z[..., :mc] * 0.5 + 0.5
        rough = v[..., 6:8] if mc == 8 else jnp.concatenate([v[..., 6:7], v[..., 6:7]], axis=-1)
        return renderer.SvbrdfMaps(v[..., 0:3], v[..., 3:6], rough, self._height(z))

    def maps(self, z: Float[Array, "... c"]) -> renderer.SvbrdfMaps:
        """The maps clipped to their valid ranges (roughness from ``roughness_min``): what is rendered and
        exported."""
        m = self.raw_maps(z)
        return renderer.SvbrdfMaps(
            jnp.clip(m.diffuse, 0.0, 1.0),
            jnp.clip(m.specular, 0.0, 1.0),
            jnp.clip(m.roughness, max(renderer.ALPHA_MIN, self.roughness_min), 1.0),
            m.height,
        )

    def render(self, model: Model, z: Float[Array, "s s c"], light=CENTRE_LIGHT) -> Float[Array, "s s 3"]:
        """The latent seen as a whole frame of its own size under a flash at ``light`` (x, y), through the capture
        camera (its vignetting, over each pixel's footprint): what is compared with the exemplar's photographs."""
        return renderer.render_footprint(
            self.maps(z), z.shape[0], 0, 0, light, self.intensity(model), self.supersample, self.vignetting
        )

    def appearance(self, model: Model, z: Float[Array, "s s c"]) -> Float[Array, "s s 3"]:
        return self.render(model, z)

    def _height(self, z: Float[Array, "*shape c"]) -> Float[Array, "*shape"]:
        return z[..., map_channels(self.brdf)]

    def _penalty(self, z) -> Float[Array, ""]:
        return self.penalty_weight * range_penalty_l2(z[..., : map_channels(self.brdf)] * 0.5 + 0.5)

    def _init_loss(self, model, z, target, key) -> Float[Array, ""]:
        n = self.crop * self.crop
        maps = self.maps(z.reshape(n, -1))
        flat = jnp.zeros((n, 3)).at[:, 2].set(1.0)
        target = target.reshape(-1, 3)
        light = jnp.asarray(CENTRE_LIGHT)

        def one(k):
            idx = jax.random.permutation(k, self.full * self.full)[:n]
            points = renderer.pixel_points(
                self.full, (idx // self.full).astype(jnp.float32), (idx % self.full).astype(jnp.float32)
            )
            linear = renderer.shade(maps, flat, points, light, self.intensity(model))
            pred = renderer.tonemap(linear * renderer.vignette(points, self.vignetting)[:, None])
            return jnp.mean(jnp.square(pred - target[idx]))

        err = jnp.mean(jax.vmap(one)(jax.random.split(key, self.crops)))
        return err + self.height_weight * jnp.mean(jnp.square(self._height(z)))

    def _local_loss(self, model, z, target, key) -> Float[Array, ""]:
        maps = self.maps(z)
        c = self.crop

        def one(k):
            kp, kd = jax.random.split(k)
            row, col = jax.random.randint(kp, (2,), 0, self.full - c + 1)
            pred = renderer.render_footprint(
                maps, self.full, row, col, CENTRE_LIGHT, self.intensity(model), self.supersample, self.vignetting
            )
            tgt = jax.lax.dynamic_slice(target, (row, col, 0), (c, c, 3))
            d = LOSSES[self.distance](self.features(pred), self.features(tgt), kd)
            d = d + self.colour_weight * mean_colour(pred, tgt)
            if self.palette_weight:  # its own directions, so the other terms draw what they drew without it
                d = d + self.palette_weight * palette(pred, tgt, jax.random.fold_in(kd, 1))
            if self.highlight_weight:
                d = d + self.highlight_weight * highlight(pred, tgt)
            return d

        # one crop at a time: a batch of 36 feature pyramids at 128^2 is slower per crop than one (memory traffic)
        dx, dy = renderer.height_slopes(self._height(z))
        relief = self.relief_weight * jnp.mean(jnp.square(dx) + jnp.square(dy))
        loss = jnp.mean(jax.lax.map(one, jax.random.split(key, self.crops))) + relief
        spec = maps.specular
        if self.tint_weight:
            loss = loss + self.tint_weight * jnp.mean(jnp.square(spec - spec.mean(axis=-1, keepdims=True)))
        if self.specular_weight:
            loss = loss + self.specular_weight * jnp.mean(spec)
        return loss

    def loss(
        self, phase: str, model: Model, z: Float[Array, "c c ch"], target: Float[Array, "th tw k"], key
    ) -> Float[Array, ""]:
        if phase == "distil":
            return distil(z, target, self.gradient_weight, key)
        if phase == "init":
            return self._init_loss(model, z, target, key) + self._penalty(z)
        if phase == "local":
            return self._local_loss(model, z, target, key) + self._penalty(z)
        raise ValueError(f"svBRDF variant has no '{phase}' loss (init, local, distil)")

    def picture_of(self, image: Float[ArrayLike, "h w 3"]) -> Float[Array, "h w 3"]:
        """The albedo that displays as ``image``: the renderer's tone map (gamma 2.2) inverted."""
        return jnp.power(jnp.clip(image, 0.0, 1.0), 2.2)


VARIANTS = {"rgb": RGBVariant, "svbrdf": SVBRDFVariant}


def make_variant(cfg, features: FeatureNet | None) -> Variant:
    """The variant a run config describes (``features`` is only needed to evaluate texture losses)."""
    if cfg.kind not in VARIANTS:
        raise ValueError(f"unknown kind '{cfg.kind}' ({', '.join(VARIANTS)})")
    return VARIANTS[cfg.kind].from_config(cfg, features)
