"""How the reference renderer shades the instruments and lights the scene.

Real STRAS frames show black, slightly glossy flexible sheaths ending in short metallic grippers,
lit by the endoscope's own light next to the lens: surfaces close to the camera are bright, far
ones fall off, and highlights sit where the surface faces the lens. Phong materials and one
positional light at the camera centre reproduce that.
"""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class Material:
    """Phong coefficients of one VTK actor (colours RGB in [0, 1])."""

    color: tuple[float, float, float]
    ambient: float
    diffuse: float
    specular: float
    specular_power: float
    specular_color: tuple[float, float, float] = (1.0, 1.0, 1.0)


SHEATH = Material(color=(0.05, 0.05, 0.055), ambient=0.6, diffuse=0.9, specular=0.5, specular_power=12.0)
METAL = Material(color=(0.66, 0.67, 0.7), ambient=0.15, diffuse=0.75, specular=0.9, specular_power=30.0)


@dataclass(frozen=True)
class FillLight:
    """A directional light; ``direction`` points from the scene towards the light (camera frame).

    It stands for the light the surrounding mucosa sends back onto the instruments: it gives
    the sheaths the glossy streaks along their edges that the head light alone cannot (a tube
    pointing away from a co-located light and camera shows no mirror highlight).
    """

    direction: tuple[float, float, float]
    intensity: float
    color: tuple[float, float, float] = (1.0, 0.82, 0.8)


@dataclass(frozen=True)
class Lighting:
    """A positional light at the camera centre, looking down the optical axis, plus fill lights.

    attenuation: (constant, linear, quadratic) in mm; intensity falls as 1 / (c + l d + q d^2).
    """

    intensity: float = 1.8
    attenuation: tuple[float, float, float] = (0.6, 0.0, 1.0 / 45.0**2)
    ambient: tuple[float, float, float] = (0.08, 0.08, 0.08)
    fills: tuple[FillLight, ...] = (
        FillLight(direction=(0.2, -1.0, 0.9), intensity=0.7),
        FillLight(direction=(-0.3, 1.0, 0.8), intensity=0.35),
    )


@dataclass(frozen=True)
class Appearance:
    """Materials per section name (sections not named take ``default``) and the light."""

    default: Material = SHEATH
    by_section: dict[str, Material] = field(default_factory=lambda: {"tool": METAL, "jaws": METAL})
    lighting: Lighting = Lighting()

    def material(self, section_name: str) -> Material:
        return self.by_section.get(section_name, self.default)


STRAS_LOOK = Appearance()
