"""Typed YAML configuration: strict keys, types and choices."""

import pathlib
from dataclasses import dataclass, field
from typing import Literal

import pytest

from drake_twin.config import load_config, to_dict
from drake_twin.errors import ConfigError


@dataclass
class Sampler:
    num_candidates: int = 128
    rotations: Literal["uniform", "canonical", "both"] = "both"
    scale: float = 1.0


@dataclass
class Root:
    random_seed: int = 0
    sampler: Sampler = field(default_factory=Sampler)
    names: list[str] = field(default_factory=list)
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)
    out: pathlib.Path | None = None


def test_inline_yaml_fills_nested_dataclasses_and_converts_types():
    cfg = load_config(Root, "random_seed: 3\nsampler: {num_candidates: 64, scale: 2}\npose: [1, 2, 3]\nout: runs/x\n")
    assert cfg.random_seed == 3 and cfg.sampler.num_candidates == 64
    assert cfg.sampler.scale == 2.0 and isinstance(cfg.sampler.scale, float)  # ints accepted for floats
    assert cfg.pose == (1.0, 2.0, 3.0) and cfg.out == pathlib.Path("runs/x")
    assert load_config(Root, None) == Root()  # defaults
    assert load_config(Root, to_dict(cfg)) == cfg  # round trip


@pytest.mark.parametrize(
    "text, message",
    [
        ("sampler: {num_candidate: 3}", "sampler: unknown key 'num_candidate'. Valid keys: 'num_candidates', 'rotations', 'scale'"),
        ("randm_seed: 1", "unknown key 'randm_seed'"),
        ("sampler: {rotations: random}", "sampler.rotations: invalid value 'random'. Valid choices: 'both', 'canonical', 'uniform'"),
        ("random_seed: 1.5", "random_seed: expected an integer"),
        ("random_seed: true", "random_seed: expected an integer"),
        ("pose: [1, 2]", "pose: expected 3 values"),
        ("names: [1]", "names[0]: expected a string"),
        ("sampler: 5", "sampler: expected a mapping"),
        ("a: [", "not valid YAML"),
    ],
)
def test_bad_config_names_key_and_choices(text, message):
    with pytest.raises(ConfigError) as err:
        load_config(Root, text)
    assert message in str(err.value)


def test_missing_file_is_a_clear_error(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_config(Root, tmp_path / "nope.yaml")
