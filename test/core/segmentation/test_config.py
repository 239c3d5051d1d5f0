"""Segmentation configuration: defaults, validation messages, the YAML mirrors the dataclasses."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest
import yaml

from splatblox_ros.core.segmentation import (
    ClipSegConfig,
    ColorConfig,
    CostClassConfig,
    DefaultPromptSet,
    FastPromptSet,
    PromptSet,
    SegmentationConfig,
)

_N = len(ColorConfig().rule_names)  # rules in the default colour table
YAML = Path(__file__).resolve().parents[3] / "config" / "segmentation.yaml"


def test_defaults_are_the_papers_prompt_sets():
    cfg = SegmentationConfig()
    assert len(cfg.default.prompts) == 14
    assert cfg.fast.prompts == ("concrete", "grass", "bush", "dirt")
    assert cfg.prompts is cfg.default
    assert dataclasses.replace(cfg, prompt_set="fast").prompts is cfg.fast
    # every class has a prompt in the default set, costs rise with the class order
    assert set(cfg.default.classes) == set(cfg.classes.names)
    assert list(cfg.classes.costs) == sorted(cfg.classes.costs)
    assert cfg.classes.costs[cfg.classes.index("obstacle")] == 1.0


@pytest.mark.parametrize(
    ("build", "field"),
    [
        (lambda: SegmentationConfig(backend="deeplab"), "backend"),
        (lambda: SegmentationConfig(prompt_set="slow"), "prompt_set"),
        (lambda: SegmentationConfig(min_score=1.0), "min_score"),
        (lambda: SegmentationConfig(min_score=-0.1), "min_score"),
        (lambda: CostClassConfig(names=("a", "b"), costs=(0.0,)), "costs"),
        (lambda: CostClassConfig(names=("a", "b"), costs=(0.0, 1.5)), "costs"),
        (lambda: CostClassConfig(names=("a", "a"), costs=(0.0, 1.0)), "names"),
        (lambda: CostClassConfig(names=("a", "unknown"), costs=(0.0, 1.0)), "names"),
        (lambda: PromptSet(prompts=("a", "b"), classes=("stable",)), "classes"),
        (lambda: PromptSet(prompts=("a", "a"), classes=("stable", "stable")), "prompts"),
        (lambda: PromptSet(prompts=(), classes=()), "prompts"),
        (lambda: ClipSegConfig(device="tpu"), "device"),
        (lambda: ClipSegConfig(half=True), "half"),
        (lambda: ClipSegConfig(input_size=8), "input_size"),
        (lambda: ClipSegConfig(num_threads=-1), "num_threads"),
        (lambda: ClipSegConfig(model_path=""), "model_path"),
        (lambda: ColorConfig(texture_window=4), "texture_window"),
        (lambda: ColorConfig(hue_min=(0.0,)), "hue_min"),
        (lambda: ColorConfig(sat_min=(0.5,) * _N, sat_max=(0.4,) * _N), "sat_min must be <="),
        (lambda: ColorConfig(exg_max=(3.0,) * _N), "exg_max must be in"),
        (lambda: ColorConfig(hue_max=(400.0,) * _N), "hue_max must be in"),
        (lambda: SegmentationConfig(default=PromptSet(prompts=("x",), classes=("lava",))), "default.classes"),
        (lambda: SegmentationConfig(color=ColorConfig(default_class="lava")), "color.rule_classes"),
    ],
)
def test_bad_values_name_the_field(build, field):
    with pytest.raises(ValueError) as err:
        build()
    assert str(err.value).startswith(field), str(err.value)


def _flatten_instance(obj, prefix):
    """{parameter name: value} for every (nested) field of a config instance."""
    out = {}
    for f in dataclasses.fields(obj):
        v = getattr(obj, f.name)
        if dataclasses.is_dataclass(v):
            out.update(_flatten_instance(v, f"{prefix}{f.name}."))
        else:
            out[f"{prefix}{f.name}"] = v
    return out


def _flatten_yaml(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flatten_yaml(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def test_yaml_mirrors_the_config_and_validates():
    doc = yaml.safe_load(YAML.read_text())
    params = _flatten_yaml(doc["segmentation"]["ros__parameters"])
    fields = _flatten_instance(SegmentationConfig(), "")
    missing = set(fields) - set(params)
    assert not missing, f"config/segmentation.yaml lacks {sorted(missing)}"
    core = {k: v for k, v in params.items() if k in fields}

    def nest(flat):
        tree: dict = {}
        for k, v in flat.items():
            *path, leaf = k.split(".")
            node = tree
            for p in path:
                node = node.setdefault(p, {})
            node[leaf] = tuple(v) if isinstance(v, list) else v
        return tree

    tree = nest(core)
    subs = {
        "classes": CostClassConfig,
        "default": DefaultPromptSet,
        "fast": FastPromptSet,
        "clipseg": ClipSegConfig,
        "color": ColorConfig,
    }
    kwargs = {k: (subs[k](**v) if k in subs else v) for k, v in tree.items()}
    cfg = SegmentationConfig(**kwargs)  # validates
    assert len(cfg.default.prompts) == 14 and len(cfg.fast.prompts) == 4
    # the YAML's colour rules are the dataclass defaults (one source of truth for the defaults)
    assert cfg.color == ColorConfig()
    assert cfg.classes == CostClassConfig()


def test_yaml_comments_every_parameter():
    lines = [ln for ln in YAML.read_text().splitlines() if ":" in ln and not ln.strip().startswith("#")]
    leaf = [ln for ln in lines if not ln.rstrip().endswith(":") and "ros__parameters" not in ln]
    uncommented = [ln for ln in leaf if "#" not in ln]
    assert not uncommented, uncommented
