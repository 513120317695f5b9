"""The light every frame is rendered under: plain settings, so a perturbation can name one.

TinyRenderer lights a scene with one directional light that also casts the shadows. A field
left ``None`` is not passed to ``getCameraImage``, so the renderer keeps its own default and a
default :class:`Lighting` renders exactly what the project always rendered.
"""

from __future__ import annotations

from dataclasses import dataclass

LIGHT_DIRECTION = (0.4, -0.3, 1.0)
"""Fixed light so shadows fall the same way in every scene."""
LIGHT_DISTANCE = 4.0
"""Distance of the shadow-casting light from the origin."""
RENDERER_DEFAULTS = {"colour": (1.0, 1.0, 1.0), "ambient": 0.6, "diffuse": 0.35, "specular": 0.05}
"""TinyRenderer's own light colour and coefficients, used when a field is ``None`` (PyBullet's
``TinyRendererVisualShapeConverter``: ambient 0.6, diffuse 0.35, specular 0.05, white)."""


@dataclass(frozen=True)
class Lighting:
    """The light of a render: direction (towards the light), colour and the three Phong
    coefficients; ``None`` keeps the renderer's default (:data:`RENDERER_DEFAULTS`)."""

    direction: tuple[float, float, float] = LIGHT_DIRECTION
    colour: tuple[float, float, float] | None = None
    ambient: float | None = None
    diffuse: float | None = None
    specular: float | None = None

    def camera_image_args(self) -> dict:
        """The keyword arguments of ``getCameraImage`` that set this light."""
        args: dict = {"lightDirection": list(self.direction), "lightDistance": LIGHT_DISTANCE}
        optional = {
            "lightColor": None if self.colour is None else list(self.colour),
            "lightAmbientCoeff": self.ambient,
            "lightDiffuseCoeff": self.diffuse,
            "lightSpecularCoeff": self.specular,
        }
        args.update({name: value for name, value in optional.items() if value is not None})
        return args
