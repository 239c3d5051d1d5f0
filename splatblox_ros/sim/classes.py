"""The simulator's semantic class table: id, name, kind, ground-truth cost and appearance.

Every surface in a simulated world belongs to one class. ``kind`` says how a robot may treat it:

- ``rigid``: must be avoided (tree trunk, dense bush, rock, fence/wall); cost 1.
- ``pliable``: vegetation a robot can push through (tall grass, vines, low shrub); it is
  volumetric for the LiDAR (hits stochastically along a ray) so a geometry-only mapper sees it as
  an obstacle.
- ``ground``: the surface the robot stands on (pavement, concrete, mulch, dirt, gravel, lawn), each
  with its own traversal cost.
- ``sky``: no surface (id 0, the class of pixels that see nothing).

Ids are stable: the ground-truth class image (``mono8``) stores them, other parts of the project key
on them. Appearance parameters (albedo, texture) are what the camera renderer uses; they make rigid
and pliable vegetation both green but distinguishable by shade, hue and texture (dense bush:
darker, bluer, blotchy; grass: lighter, yellower, fine vertical streaks).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

RIGID = "rigid"
PLIABLE = "pliable"
GROUND = "ground"
SKY = "sky"
KINDS = (RIGID, PLIABLE, GROUND, SKY)
RIGID_KIND, PLIABLE_KIND = RIGID, PLIABLE  # exported names that do not clash with the grid codes

#: Texture styles the renderer knows (see ``sim.render``).
TEXTURES = ("smooth", "bark", "blotchy", "mottled", "planks", "streaks", "tangles", "leafy", "speckle", "gravel", "lawn", "sky")


@dataclass(frozen=True)
class SemanticClass:
    """One class of the simulated world.

    Attributes:
        id: class id (0..254; 255 is "unknown" in class images).
        name: short name (``tall_grass``).
        kind: ``rigid`` | ``pliable`` | ``ground`` | ``sky``.
        cost: ground-truth traversal cost in [0, 1] (1 = lethal, rigid classes).
        albedo: base colour, RGB in [0, 1].
        texture: procedural texture style (one of ``TEXTURES``).
        texture_scale: [1/m] spatial frequency of the texture.
        texture_contrast: amplitude of the texture's brightness modulation, in [0, 1].
        lidar_hit_rate: [1/m] LiDAR return rate inside the volume (pliable volumes; the chance a
            ray returns within one metre is ``1 - exp(-rate)``); ``inf`` for solid surfaces.
        reflectivity: OS1 reflectivity value of the surface, 0..255.
        prompt: a natural-language name (what a promptable segmenter would be asked).
    """

    id: int
    name: str
    kind: str
    cost: float
    albedo: tuple[float, float, float]
    texture: str
    texture_scale: float = 10.0
    texture_contrast: float = 0.2
    lidar_hit_rate: float = float("inf")
    reflectivity: int = 60
    prompt: str = ""

    def __post_init__(self) -> None:
        if not 0 <= self.id <= 254:
            raise ValueError(f"id must be in [0, 254], got {self.id}")
        if self.kind not in KINDS:
            raise ValueError(f"kind must be one of {KINDS}, got {self.kind!r}")
        if not 0.0 <= self.cost <= 1.0:
            raise ValueError(f"cost must be in [0, 1], got {self.cost}")
        if self.texture not in TEXTURES:
            raise ValueError(f"texture must be one of {TEXTURES}, got {self.texture!r}")
        if not self.lidar_hit_rate > 0:
            raise ValueError(f"lidar_hit_rate must be > 0 1/m (inf = solid), got {self.lidar_hit_rate}")
        if not 0 <= self.reflectivity <= 255:
            raise ValueError(f"reflectivity must be in [0, 255], got {self.reflectivity}")

    @property
    def volumetric(self) -> bool:
        """True when LiDAR rays return stochastically inside the volume (pliable vegetation)."""
        return bool(np.isfinite(self.lidar_hit_rate))

    @property
    def rigid(self) -> bool:
        return self.kind == RIGID

    @property
    def pliable(self) -> bool:
        return self.kind == PLIABLE


_C = SemanticClass
#: The class table. Colours are linear-ish RGB in [0, 1] before shading.
CLASSES: tuple[SemanticClass, ...] = (
    _C(0, "sky", SKY, 0.0, (0.62, 0.76, 0.93), "sky", prompt="sky"),
    # rigid: dark, bluish or grey, strong texture
    _C(1, "tree_trunk", RIGID, 1.0, (0.30, 0.21, 0.14), "bark", 9.0, 0.35, reflectivity=45, prompt="tree trunk"),
    _C(2, "dense_bush", RIGID, 1.0, (0.11, 0.27, 0.17), "blotchy", 14.0, 0.55, lidar_hit_rate=40.0, reflectivity=35, prompt="bush"),
    _C(3, "rock", RIGID, 1.0, (0.36, 0.36, 0.35), "mottled", 6.0, 0.35, reflectivity=70, prompt="rock"),
    _C(4, "fence", RIGID, 1.0, (0.47, 0.38, 0.30), "planks", 8.0, 0.30, reflectivity=90, prompt="fence"),
    _C(5, "wall", RIGID, 1.0, (0.55, 0.50, 0.46), "smooth", 2.0, 0.10, reflectivity=110, prompt="wall"),
    _C(6, "tree_canopy", RIGID, 1.0, (0.10, 0.24, 0.14), "blotchy", 10.0, 0.55, lidar_hit_rate=12.0, reflectivity=30, prompt="tree"),
    # pliable: lighter, yellower, fine texture
    _C(10, "tall_grass", PLIABLE, 0.35, (0.55, 0.62, 0.28), "streaks", 55.0, 0.30, lidar_hit_rate=5.0, reflectivity=25, prompt="tall grass"),
    _C(11, "vines", PLIABLE, 0.45, (0.42, 0.56, 0.22), "tangles", 25.0, 0.30, lidar_hit_rate=6.0, reflectivity=28, prompt="vines"),
    _C(12, "low_shrub", PLIABLE, 0.5, (0.46, 0.58, 0.26), "leafy", 30.0, 0.28, lidar_hit_rate=7.0, reflectivity=30, prompt="shrub"),
    # ground surfaces
    _C(20, "pavement", GROUND, 0.0, (0.58, 0.58, 0.57), "speckle", 40.0, 0.06, reflectivity=60, prompt="pavement"),
    _C(21, "concrete", GROUND, 0.0, (0.66, 0.65, 0.62), "speckle", 30.0, 0.05, reflectivity=70, prompt="concrete"),
    _C(22, "mulch", GROUND, 0.15, (0.44, 0.30, 0.20), "speckle", 25.0, 0.25, reflectivity=40, prompt="mulch"),
    _C(23, "dirt", GROUND, 0.1, (0.50, 0.40, 0.29), "speckle", 12.0, 0.12, reflectivity=50, prompt="dirt"),
    _C(24, "gravel", GROUND, 0.3, (0.56, 0.53, 0.49), "gravel", 30.0, 0.25, reflectivity=65, prompt="rocky ground"),
    _C(25, "lawn", GROUND, 0.1, (0.42, 0.58, 0.27), "lawn", 60.0, 0.12, reflectivity=35, prompt="grass"),
)


class ClassTable:
    """Lookup over ``CLASSES`` by id and name, and dense per-id arrays for vectorised use."""

    def __init__(self, classes: tuple[SemanticClass, ...] = CLASSES) -> None:
        ids = [c.id for c in classes]
        if len(set(ids)) != len(ids):
            raise ValueError("class ids must be unique")
        self.classes = classes
        self._by_id = {c.id: c for c in classes}
        self._by_name = {c.name: c for c in classes}
        n = 256
        self.cost = np.zeros(n, np.float32)  # [256] ground-truth cost by id
        self.is_rigid = np.zeros(n, bool)  # [256]
        self.is_pliable = np.zeros(n, bool)  # [256]
        self.is_ground = np.zeros(n, bool)  # [256]
        self.albedo = np.zeros((n, 3), np.float32)  # [256, 3] RGB in [0, 1]
        self.hit_rate = np.full(n, np.inf, np.float32)  # [256] 1/m
        self.reflectivity = np.zeros(n, np.float32)  # [256]
        for c in classes:
            self.cost[c.id] = c.cost
            self.is_rigid[c.id] = c.kind == RIGID
            self.is_pliable[c.id] = c.kind == PLIABLE
            self.is_ground[c.id] = c.kind == GROUND
            self.albedo[c.id] = c.albedo
            self.hit_rate[c.id] = c.lidar_hit_rate
            self.reflectivity[c.id] = c.reflectivity

    def __getitem__(self, key: int | str) -> SemanticClass:
        try:
            return self._by_id[key] if isinstance(key, (int, np.integer)) else self._by_name[key]
        except KeyError as exc:
            raise KeyError(f"unknown class {key!r}; known: {sorted(self._by_name)}") from exc

    def id(self, name: str) -> int:
        return self[name].id

    def __iter__(self):
        return iter(self.classes)

    def __len__(self) -> int:
        return len(self.classes)

    def names(self, kind: str | None = None) -> list[str]:
        return [c.name for c in self.classes if kind is None or c.kind == kind]

    def as_rows(self) -> list[dict]:
        """The table as plain rows (id, name, kind, cost, prompt) for docs, YAML and other parts."""
        return [{"id": c.id, "name": c.name, "kind": c.kind, "cost": c.cost, "prompt": c.prompt} for c in self.classes]


#: The default table.
CLASS_TABLE = ClassTable()
SKY_ID = 0
UNKNOWN_ID = 255
