"""Configuration of the segmentation core: cost classes, prompt sets, backends.

Every field mirrors one ROS parameter of the ``segmentation`` node (``ros.params.declare_config``);
lists are tuples so that the dataclasses stay frozen. A bad value raises ``ValueError`` whose
message starts with the field name and states what is allowed, at start-up.

Cost classes follow the AMCO scheme the paper uses (cheapest first): ``stable`` (concrete,
pavement), ``granular`` (sand, gravel, dirt), ``poor_foothold`` (rocks), ``high_resistance``
(tall grass, vines, shrubs), plus ``obstacle`` at cost 1 (tree, dense bush, wall, person).
Class ids on the wire are indices into :attr:`CostClassConfig.names`; 255 is unknown.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from splatblox_ros.core.checks import check_choice, check_range

#: Class id of "no prompt / rule fits" in class images.
UNKNOWN_CLASS = 255
#: The name a colour rule uses to mark pixels as unknown (sky, over-exposed areas, ...).
UNKNOWN_NAME = "unknown"

BACKENDS = ("clipseg", "color")
PROMPT_SETS = ("default", "fast")
DEVICES = ("cpu", "cuda")
#: ``clipseg.runtime`` values: ``auto`` picks :data:`AUTO_CPU_RUNTIME` on the CPU, ``eager`` on CUDA.
RUNTIMES = ("auto", "eager", "onnx", "onnx_int8")
#: What ``auto`` runs on the CPU: the fastest runtime that passes the agreement test
#: (test/core/segmentation/test_clipseg_runtime.py; docs/segmentation.md gives its figures).
AUTO_CPU_RUNTIME = "onnx_int8"  # 0.85x the CPU time of "onnx", 98.9-99.2 % class agreement on random weights


def resolve_runtime(runtime: str, device_type: str) -> str:
    """The runtime ``runtime`` means on a device of type ``device_type`` (``cpu`` / ``cuda``)."""
    if runtime != "auto":
        return runtime
    return AUTO_CPU_RUNTIME if device_type == "cpu" else "eager"


def _strings(name: str, values: tuple, allow_empty: bool = False) -> None:
    if not isinstance(values, tuple) or not all(isinstance(v, str) for v in values):
        raise ValueError(f"{name} must be a list of strings, got {values!r}")
    if not allow_empty and not values:
        raise ValueError(f"{name} must not be empty")
    if not all(v.strip() for v in values):
        raise ValueError(f"{name} must not contain empty strings, got {values!r}")


@dataclass(frozen=True)
class CostClassConfig:
    """The cost classes: ``names[i]`` has cost ``costs[i]`` (unitless, in [0, 1]) and class id ``i``.

    Attributes:
        names: class names, unique, at most 255 (id 255 is unknown); ``unknown`` is reserved.
        costs: [-] traversability cost per class in [0, 1]; 1 is an obstacle.
    """

    names: tuple[str, ...] = ("stable", "granular", "poor_foothold", "high_resistance", "obstacle")
    costs: tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)

    def __post_init__(self) -> None:
        _strings("names", self.names)
        if len(self.names) > UNKNOWN_CLASS:
            raise ValueError(f"names must hold at most {UNKNOWN_CLASS} classes, got {len(self.names)}")
        if len(set(self.names)) != len(self.names):
            raise ValueError(f"names must be unique, got {self.names!r}")
        if UNKNOWN_NAME in self.names:
            raise ValueError(f"names must not contain the reserved name '{UNKNOWN_NAME}'")
        object.__setattr__(self, "costs", tuple(float(c) for c in self.costs))
        if len(self.costs) != len(self.names):
            raise ValueError(f"costs must have one value per class ({len(self.names)}), got {len(self.costs)}")
        for c in self.costs:
            check_range("costs", c, 0.0, 1.0)

    def index(self, name: str) -> int:
        """Class id of ``name`` (``UNKNOWN_CLASS`` for ``unknown``); ValueError if it is not a class."""
        if name == UNKNOWN_NAME:
            return UNKNOWN_CLASS
        try:
            return self.names.index(name)
        except ValueError:
            raise ValueError(f"class '{name}' is not one of {self.names!r}") from None


@dataclass(frozen=True)
class PromptSet:
    """Text prompts and the cost class each belongs to (``classes[i]`` for ``prompts[i]``)."""

    prompts: tuple[str, ...] = ("concrete",)
    classes: tuple[str, ...] = ("stable",)

    def __post_init__(self) -> None:
        _strings("prompts", self.prompts)
        _strings("classes", self.classes)
        if len(set(self.prompts)) != len(self.prompts):
            raise ValueError(f"prompts must be unique, got {self.prompts!r}")
        if len(self.classes) != len(self.prompts):
            raise ValueError(f"classes must name one class per prompt ({len(self.prompts)}), got {len(self.classes)}")


@dataclass(frozen=True)
class DefaultPromptSet(PromptSet):
    """The paper's 14 prompts in the AMCO classes plus obstacles (a class of its own so that the
    ROS parameter defaults, which come from the class, are these)."""

    prompts: tuple[str, ...] = (
        "concrete",
        "pavement",
        "asphalt road",
        "sand",
        "gravel",
        "dirt",
        "rocks",
        "tall grass",
        "vines",
        "shrubs",
        "tree",
        "dense bush",
        "wall",
        "person",
    )
    classes: tuple[str, ...] = (
        "stable", "stable", "stable",
        "granular", "granular", "granular",
        "poor_foothold",
        "high_resistance", "high_resistance", "high_resistance",
        "obstacle", "obstacle", "obstacle", "obstacle",
    )  # fmt: skip


@dataclass(frozen=True)
class FastPromptSet(PromptSet):
    """The paper's 4-prompt fast preset; "bush" is pliable vegetation here (rigid obstacles come from the LiDAR)."""

    prompts: tuple[str, ...] = ("concrete", "grass", "bush", "dirt")
    classes: tuple[str, ...] = ("stable", "high_resistance", "high_resistance", "granular")


DEFAULT_PROMPTS = DefaultPromptSet()
FAST_PROMPTS = FastPromptSet()


@dataclass(frozen=True)
class ClipSegConfig:
    """The CLIPSeg backend.

    Attributes:
        model_path: folder holding a saved ``CLIPSegForImageSegmentation`` and its processor
            (``~`` expanded), or a hub id such as ``CIDAS/clipseg-rd64-refined`` where a hub is reachable.
        device: ``cpu`` or ``cuda`` (``cuda:N`` also accepted).
        half: run in float16 (CUDA only).
        input_size: [px] side of the square image the model sees (352 for rd64-refined); a
            multiple of the model's patch size, checked when the model loads.
        num_threads: torch (and ONNX Runtime) intra-op threads on CPU; 0 keeps their default.
        runtime: how the per-frame model runs: ``eager`` (the transformers modules in torch, any
            device), ``onnx`` (the graph exported to ONNX Runtime, float32, CPU), ``onnx_int8``
            (the same with the ViT's attention projections and its deepest layers' MLPs in int8,
            CPU; faster, and within the agreement bar), or ``auto`` (the default:
            :data:`AUTO_CPU_RUNTIME` on the CPU, ``eager`` on CUDA). The ONNX runtimes export the
            graph from the loaded weights on first use and cache it next to the weights folder.
    """

    model_path: str = "~/.cache/splatblox_ros/clipseg-rd64-refined"
    device: str = "cpu"
    half: bool = False
    input_size: int = 352
    num_threads: int = 0
    runtime: str = "auto"

    def __post_init__(self) -> None:
        if not isinstance(self.model_path, str) or not self.model_path.strip():
            raise ValueError(f"model_path must be a folder or hub id, got {self.model_path!r}")
        dev = self.device.split(":")[0] if isinstance(self.device, str) else None
        if dev not in DEVICES:
            raise ValueError(f"device must be one of {DEVICES} (or cuda:N), got {self.device!r}")
        if self.half and dev != "cuda":
            raise ValueError(f"half must be false on device '{self.device}': float16 needs cuda")
        check_range("input_size", self.input_size, 16, 2048, unit="px", integer=True)
        check_range("num_threads", self.num_threads, 0, 256, integer=True)
        check_choice("runtime", self.runtime, RUNTIMES)
        if self.runtime in ("onnx", "onnx_int8") and dev != "cpu":
            raise ValueError(f"runtime '{self.runtime}' runs on the CPU only; use eager or auto on device '{self.device}'")

    @property
    def resolved_runtime(self) -> str:
        """The runtime that runs (``auto`` resolved for ``device``)."""
        return resolve_runtime(self.runtime, self.device.split(":")[0])


@dataclass(frozen=True)
class ColorConfig:
    """The weight-free colour backend: an ordered list of rules, the first rule that holds wins.

    Rule ``i`` holds for a pixel when its hue lies in ``[hue_min[i], hue_max[i]]`` (degrees, wraps
    around 360 when ``hue_min > hue_max``), its saturation and value in the given [0, 1] ranges,
    its excess-green index ``ExG = 2g - r - b`` (chromaticity, in [-1, 2]) in the given range and
    its local texture (standard deviation of the value channel over a ``texture_window`` box, in
    [0, 1]) in the given range. ``rule_classes[i]`` names a cost class or ``unknown``.
    A pixel no rule takes gets ``default_class``.

    Confidence (see ``color.py``): how far, in units of the ``margin_*`` of each feature, a pixel's
    features would have to move for its class to change (leave its rule's box, or enter an earlier
    rule of another class), capped at 1. A pixel below ``min_confidence`` is unknown (NaN cost): the
    rules do not clearly fire there, and the fusion falls back to the LiDAR.

    Attributes:
        rule_names: a label per rule (for logs and docs).
        rule_classes: the cost class each rule assigns.
        hue_min, hue_max: [deg] in [0, 360].
        sat_min, sat_max, val_min, val_max: [-] in [0, 1].
        exg_min, exg_max: [-] in [-1, 2].
        texture_min, texture_max: [-] in [0, 1].
        texture_window: [px] odd box size for the texture measure.
        default_class: class of pixels no rule takes (a class name or ``unknown``).
        margin_hue: [deg] (0, 180]; margin_sat, margin_val: [-] (0, 1]; margin_exg: [-] (0, 3];
            margin_texture: [-] (0, 1]: the distance inside a rule's range at which the rule fires
            with full confidence, per feature.
        rule_confidence: [-] per rule, in [0, 1]: the most confidence a pixel of that rule gets (how far
            the rule's evidence can be trusted at all); below ``min_confidence`` the rule only ever says unknown.
        min_confidence: [-] in [0, 1]; pixels with a lower confidence are unknown (0: never).
    """

    # Tuned on the simulator's palette (splatblox_ros.sim.classes); re-tune for a real camera.
    rule_names: tuple[str, ...] = (
        "sky",
        "foliage",
        "shade",
        "grey_wall",
        "lawn",
        "grass",
        "soil",
        "gravel",
        "pavement",
    )
    rule_classes: tuple[str, ...] = (
        "unknown", "obstacle", "obstacle", "obstacle", "granular", "high_resistance", "granular", "poor_foothold", "stable",
    )  # fmt: skip
    hue_min: tuple[float, ...] = (190.0, 110.0, 0.0, 0.0, 84.0, 55.0, 10.0, 0.0, 0.0)
    hue_max: tuple[float, ...] = (250.0, 200.0, 360.0, 360.0, 110.0, 110.0, 55.0, 360.0, 360.0)
    sat_min: tuple[float, ...] = (0.1, 0.2, 0.0, 0.0, 0.35, 0.0, 0.2, 0.0, 0.0)
    sat_max: tuple[float, ...] = (0.7, 1.0, 1.0, 0.15, 1.0, 1.0, 1.0, 0.2, 0.2)
    val_min: tuple[float, ...] = (0.7, 0.0, 0.0, 0.0, 0.45, 0.0, 0.0, 0.0, 0.0)
    val_max: tuple[float, ...] = (1.0, 1.0, 0.32, 0.44, 1.0, 1.0, 1.0, 1.0, 1.0)
    exg_min: tuple[float, ...] = (-1.0, 0.03, -1.0, -1.0, -1.0, 0.12, -1.0, -1.0, -1.0)
    exg_max: tuple[float, ...] = (2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0, 2.0)
    texture_min: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.04, 0.0)
    texture_max: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 0.032, 1.0, 1.0, 1.0, 1.0)
    texture_window: int = 7
    default_class: str = "unknown"
    # Darkness alone (shade) and dark grey (grey_wall) are also asphalt, kerbs, tyre marks and shadows
    # on a real camera: their obstacle calls are never sure enough (< min_confidence), so those pixels
    # are unknown and the LiDAR decides there.
    rule_confidence: tuple[float, ...] = (1.0, 1.0, 0.4, 0.4, 1.0, 1.0, 1.0, 1.0, 1.0)
    margin_hue: float = 5.0
    margin_sat: float = 0.03
    margin_val: float = 0.05
    margin_exg: float = 0.02
    margin_texture: float = 0.005
    min_confidence: float = 0.5

    def __post_init__(self) -> None:
        _strings("rule_names", self.rule_names)
        n = len(self.rule_names)
        _strings("rule_classes", self.rule_classes)
        if len(self.rule_classes) != n:
            raise ValueError(f"rule_classes must have one entry per rule ({n}), got {len(self.rule_classes)}")
        ranges = {
            "hue_min": (0.0, 360.0), "hue_max": (0.0, 360.0),
            "sat_min": (0.0, 1.0), "sat_max": (0.0, 1.0),
            "val_min": (0.0, 1.0), "val_max": (0.0, 1.0),
            "exg_min": (-1.0, 2.0), "exg_max": (-1.0, 2.0),
            "texture_min": (0.0, 1.0), "texture_max": (0.0, 1.0),
            "rule_confidence": (0.0, 1.0),
        }  # fmt: skip
        for name, (lo, hi) in ranges.items():
            values = tuple(float(v) for v in getattr(self, name))
            object.__setattr__(self, name, values)
            if len(values) != n:
                raise ValueError(f"{name} must have one value per rule ({n}), got {len(values)}")
            for v in values:
                check_range(name, v, lo, hi)
        for lo_name in ("sat", "val", "exg", "texture"):
            lo, hi = getattr(self, f"{lo_name}_min"), getattr(self, f"{lo_name}_max")
            for i, (a, b) in enumerate(zip(lo, hi)):
                if a > b:
                    raise ValueError(f"{lo_name}_min must be <= {lo_name}_max, rule {self.rule_names[i]}: {a} > {b}")
        check_range("texture_window", self.texture_window, 1, 63, unit="px", integer=True,
                    hint="odd: a window centred on the pixel")
        if not self.texture_window % 2:
            raise ValueError(f"texture_window must be odd (a window centred on the pixel), got {self.texture_window!r}")
        if not isinstance(self.default_class, str) or not self.default_class:
            raise ValueError(f"default_class must be a class name or '{UNKNOWN_NAME}', got {self.default_class!r}")
        for name, hi in (("margin_hue", 180.0), ("margin_sat", 1.0), ("margin_val", 1.0), ("margin_exg", 3.0),
                         ("margin_texture", 1.0)):
            check_range(name, getattr(self, name), 0.0, hi, lo_open=True)
        check_range("min_confidence", self.min_confidence, 0.0, 1.0)


@dataclass(frozen=True)
class SegmentationConfig:
    """Everything the segmentation core needs; the node's parameters mirror it one to one.

    Attributes:
        backend: ``color`` (weight-free colour rules, a degraded mode; the default, as it runs
            anywhere) or ``clipseg`` (the paper's promptable model; needs the weights).
        prompt_set: which prompt set the clipseg backend uses: ``default`` (14) or ``fast`` (4).
        min_score: [-] CLIPSeg probability (sigmoid of the logit) below which no prompt fits and
            the pixel is unknown (class 255, cost NaN); in [0, 1).
        classes: the cost classes.
        default, fast: the two prompt sets.
        clipseg, color: backend settings.
    """

    backend: str = "color"
    prompt_set: str = "default"
    min_score: float = 0.3
    classes: CostClassConfig = field(default_factory=CostClassConfig)
    default: PromptSet = field(default_factory=DefaultPromptSet)
    fast: PromptSet = field(default_factory=FastPromptSet)
    clipseg: ClipSegConfig = field(default_factory=ClipSegConfig)
    color: ColorConfig = field(default_factory=ColorConfig)

    def __post_init__(self) -> None:
        check_choice("backend", self.backend, BACKENDS)
        check_choice("prompt_set", self.prompt_set, PROMPT_SETS)
        check_range("min_score", self.min_score, 0, 1, hi_open=True)
        for set_name in PROMPT_SETS:
            for c in getattr(self, set_name).classes:
                if c not in self.classes.names:
                    raise ValueError(f"{set_name}.classes: '{c}' is not one of classes.names {self.classes.names!r}")
        for c in (*self.color.rule_classes, self.color.default_class):
            if c != UNKNOWN_NAME and c not in self.classes.names:
                raise ValueError(
                    f"color.rule_classes: '{c}' is not one of classes.names {self.classes.names!r} or '{UNKNOWN_NAME}'"
                )

    @property
    def prompts(self) -> PromptSet:
        """The active prompt set."""
        return getattr(self, self.prompt_set)
