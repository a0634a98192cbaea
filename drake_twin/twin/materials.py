"""Material library and material choice for a twin.

The library (``models/materials.yaml``) maps a name to density, friction, Drake
hydroelastic contact parameters and the uncertainty used by robustness
perturbations. A material is chosen offline from the object's label words and
colour (:func:`guess_material`) or by asking a VLM (:func:`material_from_vlm`).
"""

from __future__ import annotations

import json
import logging
import pathlib
import re
from dataclasses import dataclass
from typing import Any, Mapping

from drake_twin import paths
from drake_twin.config import from_dict, read_yaml
from drake_twin.errors import ConfigError, VLMError, choices

__all__ = [
    "Material",
    "load_materials",
    "guess_material",
    "material_from_vlm",
    "material_question",
    "DEFAULT_MATERIAL",
]

log = logging.getLogger(__name__)

DEFAULT_MATERIAL = "plastic"
"""What :func:`guess_material` answers when no word of the label is known."""


@dataclass(frozen=True)
class Material:
    """Physical parameters of one material (SI units; see models/materials.yaml)."""

    description: str
    density: float  # kg/m^3 of the material itself
    shell_thickness: float | None  # m; None = solid object
    static_friction: float
    dynamic_friction: float
    hydroelastic_modulus: float  # Pa (Drake compliant hydroelastic)
    hunt_crossley_dissipation: float  # s/m
    mass_rel_std: float
    friction_rel_std: float

    def __post_init__(self) -> None:
        if not self.density > 0:
            raise ValueError(f"density must be > 0 kg/m^3, got {self.density}")
        if self.shell_thickness is not None and not self.shell_thickness > 0:
            raise ValueError(f"shell_thickness must be > 0 m or null, got {self.shell_thickness}")
        if not 0 <= self.dynamic_friction <= self.static_friction:
            raise ValueError(
                f"need 0 <= dynamic_friction <= static_friction (Drake requires it), "
                f"got {self.dynamic_friction} and {self.static_friction}"
            )
        if not self.hydroelastic_modulus > 0:
            raise ValueError(f"hydroelastic_modulus must be > 0 Pa, got {self.hydroelastic_modulus}")
        if self.hunt_crossley_dissipation < 0:
            raise ValueError(f"hunt_crossley_dissipation must be >= 0 s/m, got {self.hunt_crossley_dissipation}")
        for name in ("mass_rel_std", "friction_rel_std"):
            if not 0 <= getattr(self, name) < 1:
                raise ValueError(f"{name} must be in [0, 1), got {getattr(self, name)}")


def load_materials(path: str | pathlib.Path | None = None) -> dict[str, Material]:
    """Read the material library (default ``models/materials.yaml``).

    Every entry must have exactly the :class:`Material` fields; an unknown or
    missing key, a wrong type or an inconsistent value is a ConfigError naming it.
    """
    path = pathlib.Path(path) if path is not None else paths.models_dir() / "materials.yaml"
    data = read_yaml(path, what="material library")
    if not isinstance(data, Mapping) or not data:
        raise ConfigError(f"material library '{path}': expected a non-empty mapping of name -> material")
    library = {}
    for name, entry in data.items():
        if not isinstance(name, str) or not re.fullmatch(r"[a-z][a-z0-9_]*", name):
            raise ConfigError(f"material library '{path}': name {name!r} must be lower_snake_case")
        library[name] = from_dict(Material, entry, where=f"materials.{name}")
    return library


# Explicit material words in a label win over the noun ('wooden box' -> wood).
_MATERIAL_WORDS: dict[str, tuple[str, ...]] = {
    "wood": ("wooden", "wood", "timber", "bamboo"),
    "cardboard": ("cardboard", "carton", "paperboard"),
    "foam": ("foam", "sponge", "styrofoam"),
    "steel": ("steel", "iron"),
    "metal": ("metal", "metallic", "aluminium", "aluminum", "tin"),
    "glass": ("glass",),
    "ceramic": ("ceramic", "porcelain", "stoneware"),
    "rubber": ("rubber",),
    "paper": ("paper",),
    "fabric": ("fabric", "cloth", "woollen", "cotton"),
    "plastic": ("plastic",),
}
# Nouns, checked in this order after the material words.
_NOUNS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("cardboard", ("cutlery box", "cereal box", "cracker box", "sugar box", "gelatin box")),
    ("steel", ("spoon", "fork", "knife", "cutlery", "wrench", "scissors")),
    ("metal", ("can", "soda")),
    ("glass", ("jar", "wine")),
    ("ceramic", ("mug", "bowl", "plate", "saucer", "teapot")),
    ("rubber", ("eraser", "tyre", "tire", "ball")),
    ("paper", ("book", "notebook", "notepad", "envelope")),
    ("fabric", ("towel", "sock", "plush", "teddy", "napkin")),
    ("fruit", ("banana", "lemon", "lime", "apple", "pear", "peach", "plum", "fruit",
               "tomato", "potato", "avocado", "mango", "kiwi", "strawberry")),
    ("plastic_hollow", ("basket", "bottle", "bucket", "tub", "container", "bin", "crate", "tray")),
    ("plastic", ("cube", "block", "brick", "lego", "toy", "duck", "fish", "laptop", "remote",
                 "marker", "pen")),
    ("cardboard", ("box",)),  # a box with no other word: most tabletop boxes are cardboard
)
# Thin-walled nouns: 'plastic cup' / 'plastic basket' are plastic_hollow, not solid plastic.
_HOLLOW_NOUNS = ("cup", "basket", "bottle", "bucket", "tub", "container", "bin", "crate", "tray", "bowl")
# Colours of ceramic cups. A cup in any other colour is taken as plastic: ceramic cups
# are mostly white or neutral, brightly coloured ones mostly plastic (the paper's
# "blue cup" is a plastic cup; its "white cup" holds a lemon).
_NEUTRAL_COLOURS = ("white", "cream", "beige", "grey", "gray", "black", "brown")


def _has(text: str, word: str) -> bool:
    return f" {word} " in text or f" {word}s " in text


def guess_material(label: str, colour: str | None = None) -> str:
    """Library name for an object from its label words and colour name (offline).

    Rules, first match wins: an explicit material word (``'wooden box'`` → wood,
    ``'foam brick'`` → foam; ``'plastic'`` with a thin-walled noun → plastic_hollow);
    a ``cup``: ceramic when its colour (``colour`` or a colour word in the label) is
    white/neutral or unknown, plastic_hollow otherwise (``'blue cup'``); then the
    noun (``'banana'`` → fruit, ``'can'`` → metal, ``'mug'`` → ceramic, ``'basket'``
    → plastic_hollow, ``'cube'`` → plastic, ``'box'`` → cardboard). Anything else →
    :data:`DEFAULT_MATERIAL` with a logged reason.
    """
    text = " " + " ".join(re.findall(r"[a-z]+", label.lower())) + " "
    hollow = any(_has(text, w) for w in _HOLLOW_NOUNS)
    for material, words in _MATERIAL_WORDS.items():
        if any(_has(text, w) for w in words):
            return "plastic_hollow" if material == "plastic" and hollow else material
    if _has(text, "cup"):
        colour_name = colour.strip().lower() if colour else next(
            (w for w in text.split() if w in _COLOUR_WORDS), None)
        return "ceramic" if colour_name is None or colour_name in _NEUTRAL_COLOURS else "plastic_hollow"
    for material, words in _NOUNS:
        if any(_has(text, w) for w in words):
            return material
    if text.split()[-1:] == ["orange"]:  # 'orange' is a fruit only as the noun, not as a colour
        return "fruit"
    log.info("material: no known word in label %r (colour %r); using %r", label, colour, DEFAULT_MATERIAL)
    return DEFAULT_MATERIAL


_COLOUR_WORDS = {"red", "green", "blue", "yellow", "orange", "purple", "pink", "cyan", "magenta",
                 *_NEUTRAL_COLOURS}


def material_question(label: str, names) -> str:
    """The paper's material question for ``label``, restricted to the library ``names``."""
    return (
        f"Look at the {label} in the image. What material is it mainly made of? "
        f"Answer with exactly one of these words and nothing else: {', '.join(sorted(names))}."
    )


def material_from_vlm(vlm: Any, image: Any, label: str, materials: Mapping[str, Material]) -> str:
    """Ask ``vlm`` (any object with ``ask(prompt, images, schema=...) -> str``) which
    library material ``label`` is made of, and parse the answer strictly.

    The answer may be the bare name (quotes, case, surrounding spaces and a final
    full stop are ignored) or JSON ``{"material": name}``. Anything else, or a
    name outside ``materials``, raises :class:`VLMError` quoting the answer.
    """
    names = sorted(materials)
    if not names:
        raise VLMError("material_from_vlm: the material library is empty")
    schema = {
        "type": "object",
        "properties": {"material": {"type": "string", "enum": names}},
        "required": ["material"],
        "additionalProperties": False,
    }
    answer = vlm.ask(material_question(label, names), [image], schema=schema)
    if not isinstance(answer, str):
        raise VLMError(f"material question for {label!r}: VLM returned {type(answer).__name__}, expected text")
    text = answer.strip()
    if text.startswith("{"):
        try:
            parsed = json.loads(text)
        except json.JSONDecodeError:
            raise VLMError(f"material question for {label!r}: answer {answer!r} is not valid JSON") from None
        if not isinstance(parsed, dict) or set(parsed) != {"material"} or not isinstance(parsed["material"], str):
            raise VLMError(f"material question for {label!r}: answer {answer!r} is not {{\"material\": <name>}}")
        text = parsed["material"]
    name = text.strip().strip("'\"`").rstrip(".").strip().lower()
    if name not in materials:
        raise VLMError(
            f"material question for {label!r}: answer {answer!r} is not a library material. "
            f"Valid choices: {choices(names)}"
        )
    return name
