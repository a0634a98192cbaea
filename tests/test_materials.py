"""Material library loading, offline guessing and the VLM answer parser."""

import json
import pathlib

import pytest

from drake_twin.errors import ConfigError, VLMError
from drake_twin.twin.materials import DEFAULT_MATERIAL, Material, guess_material, load_materials, material_from_vlm

REQUIRED = {"wood", "plastic", "plastic_hollow", "ceramic", "metal", "steel", "cardboard", "foam",
            "fruit", "glass", "rubber", "paper", "fabric"}


def test_library_has_required_materials_with_physical_values():
    lib = load_materials()
    assert REQUIRED <= set(lib)
    for name, m in lib.items():
        assert isinstance(m, Material)
        # Densities of tabletop materials span foam (~30) to steel (7850) kg/m^3.
        assert 20 <= m.density <= 8000, name
        # Drake hydroelastic handles compliant moduli of 1e5..1e7 Pa well (NOTES-drake.md).
        assert 1e5 <= m.hydroelastic_modulus <= 1e7, name
        assert 0 < m.dynamic_friction <= m.static_friction <= 1.2, name
        assert 0 < m.mass_rel_std < 0.5 and 0 < m.friction_rel_std < 0.5, name
    # Exact figures from the YAML (tolerance: float parsing only).
    assert lib["steel"].density == pytest.approx(7850.0, rel=1e-12)
    assert lib["ceramic"].shell_thickness == pytest.approx(0.004, rel=1e-12)
    assert lib["wood"].shell_thickness is None


def _write(tmp_path: pathlib.Path, text: str) -> pathlib.Path:
    path = tmp_path / "materials.yaml"
    path.write_text(text)
    return path


GOOD = """
wood:
  description: d
  density: 600
  shell_thickness: null
  static_friction: 0.5
  dynamic_friction: 0.4
  hydroelastic_modulus: 1.0e+6
  hunt_crossley_dissipation: 1.0
  mass_rel_std: 0.1
  friction_rel_std: 0.1
"""


def test_strict_loading_rejects_unknown_missing_and_inconsistent(tmp_path):
    lib = load_materials(_write(tmp_path, GOOD))
    assert lib["wood"].density == pytest.approx(600.0, rel=1e-12)  # int accepted as float exactly
    with pytest.raises(ConfigError, match="unknown key 'colour'.*Valid keys"):
        load_materials(_write(tmp_path, GOOD + "  colour: brown\n"))
    with pytest.raises(ConfigError, match="required key 'density'"):
        load_materials(_write(tmp_path, GOOD.replace("  density: 600\n", "")))
    with pytest.raises(ConfigError, match="dynamic_friction <= static_friction"):
        load_materials(_write(tmp_path, GOOD.replace("dynamic_friction: 0.4", "dynamic_friction: 0.7")))
    with pytest.raises(ConfigError, match="does not exist"):
        load_materials(tmp_path / "nope.yaml")


@pytest.mark.parametrize("label, colour, expected", [
    ("wooden box", None, "wood"),
    ("cup", None, "ceramic"),
    ("white cup", None, "ceramic"),
    ("blue cup", None, "plastic_hollow"),
    ("cup", "blue", "plastic_hollow"),
    ("banana", "yellow", "fruit"),
    ("lemon", None, "fruit"),
    ("orange", None, "fruit"),
    ("orange box", None, "cardboard"),
    ("blue can", None, "metal"),
    ("long cutlery box", None, "cardboard"),
    ("cardboard box", None, "cardboard"),
    ("foam brick", None, "foam"),
    ("mug", "red", "ceramic"),
    ("basket", None, "plastic_hollow"),
    ("plastic basket", None, "plastic_hollow"),
    ("yellow cube", None, "plastic"),
    ("white box", None, "cardboard"),
    ("glass jar", None, "glass"),
])
def test_guess_material(label, colour, expected):
    assert guess_material(label, colour) == expected


def test_guess_unknown_falls_back_with_logged_reason(caplog):
    with caplog.at_level("INFO"):
        assert guess_material("zorblax") == DEFAULT_MATERIAL
    assert "zorblax" in caplog.text
    assert DEFAULT_MATERIAL in load_materials()


class FakeVLM:
    def __init__(self, answer):
        self.answer = answer
        self.calls = []

    def ask(self, prompt, images, schema=None):
        self.calls.append((prompt, images, schema))
        return self.answer


@pytest.mark.parametrize("answer", ["ceramic", " Ceramic.\n", '"ceramic"', json.dumps({"material": "ceramic"})])
def test_material_from_vlm_parses(answer):
    lib = load_materials()
    vlm = FakeVLM(answer)
    assert material_from_vlm(vlm, "IMAGE", "white mug", lib) == "ceramic"
    prompt, images, schema = vlm.calls[0]
    assert "white mug" in prompt and "plastic_hollow" in prompt and images == ["IMAGE"]
    assert schema["properties"]["material"]["enum"] == sorted(lib)


@pytest.mark.parametrize("answer", ["porcelain", "It is ceramic", '{"material": "unobtainium"}', "{bad json", 42])
def test_material_from_vlm_rejects(answer):
    with pytest.raises(VLMError) as err:
        material_from_vlm(FakeVLM(answer), None, "mug", load_materials())
    assert "mug" in str(err.value)
    if isinstance(answer, str) and not answer.startswith("{bad"):
        assert "Valid choices" in str(err.value) or "not" in str(err.value)
