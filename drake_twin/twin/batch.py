"""Twins of every task object of an Episode, from masks + labels or a perception folder.

Perception output folder (written by ``drake-twin perceive``)::

    PERCEPTION/
      taskspec.json                 the TaskSpec (optional here)
      masks/<role>_<name>.png       one mask per task object, e.g. manipulated_yellow_cube.png,
                                    target_white_box.png (non-zero = object)

The role is the file name's prefix (``manipulated``, ``target0``, ...); the rest is
the object's name. Its label — what the mesh source and the material guess see —
is the ref's words from ``summary.json`` (``objects[].key/ref``) when present, else
the name with underscores read as spaces. Plain ``masks/<name>.png`` work too (no role).
"""

from __future__ import annotations

import json
import logging
import pathlib
import re
from dataclasses import dataclass

import numpy as np

from drake_twin.episode import Episode
from drake_twin.runtime.files import atomic_write_json
from drake_twin.twin.builder import Twin, TwinConfig, TwinError, build_twin

__all__ = ["MaskedObject", "read_mask", "load_perception_masks", "build_twins", "ROLE_PATTERN"]

log = logging.getLogger(__name__)

ROLE_PATTERN = re.compile(r"^(manipulated|target\d*|distractor\d*|object\d*)_(.+)$")
"""File-name prefixes read as roles (``target0_basket``: role 'target0'); others are part of the name."""


@dataclass(frozen=True)
class MaskedObject:
    """One object to build: ``name`` (file-safe), ``label`` (words), ``role``, ``mask (H, W)`` bool."""

    name: str
    label: str
    role: str | None
    mask: np.ndarray


def read_mask(path: str | pathlib.Path) -> np.ndarray:
    """A PNG mask as ``(H, W)`` bool (non-zero in any channel = object)."""
    import cv2

    path = pathlib.Path(path)
    if not path.is_file():
        raise TwinError(f"mask file '{path}' does not exist")
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise TwinError(f"mask file '{path}' is not a readable image (PNG expected)")
    return (image.any(axis=2) if image.ndim == 3 else image > 0).astype(bool)


def load_perception_masks(folder: str | pathlib.Path) -> list[MaskedObject]:
    """The task objects of a perception output folder (see the module docstring)."""
    folder = pathlib.Path(folder)
    mask_dir = folder / "masks"
    if not mask_dir.is_dir():
        raise TwinError(f"perception folder '{folder}' has no masks/ folder (expected masks/<role>_<name>.png, "
                        "as written by 'drake-twin perceive')")
    labels = _summary_labels(folder)
    objects = []
    for path in sorted(mask_dir.glob("*.png")):
        match = ROLE_PATTERN.match(path.stem)
        role, rest = (match.group(1), match.group(2)) if match else (None, path.stem)
        label = labels.get(path.stem, rest.replace("_", " "))
        objects.append(MaskedObject(rest, label, role, read_mask(path)))
    if not objects:
        raise TwinError(f"perception folder '{folder}': masks/ holds no PNG files")
    return objects


def _summary_labels(folder: pathlib.Path) -> dict[str, str]:
    """Mask key -> the TaskSpec ref's words, from ``summary.json`` when it has them."""
    path = folder / "summary.json"
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise TwinError(f"{path}: not valid JSON ({exc})") from None
    rows = data.get("objects", []) if isinstance(data, dict) else []
    return {str(r["key"]): str(r["ref"]) for r in rows if isinstance(r, dict) and "key" in r and r.get("ref")}


def build_twins(episode: Episode, objects: list[MaskedObject] | str | pathlib.Path, config: TwinConfig | None = None,
                *, rng: np.random.Generator, out_dir: str | pathlib.Path, vlm=None,
                exclude_fn=None) -> dict[str, Twin]:
    """A twin per object (a list of :class:`MaskedObject`, or a perception folder) in
    ``out_dir``, plus ``out_dir/twins.json`` listing them. The manipulated object is
    taken as grasped when the Episode's robot state says the gripper holds something
    (its width is below the open width of 8 cm) and its mask touches the gripper."""
    if not isinstance(objects, list):
        objects = load_perception_masks(objects)
    out_dir = pathlib.Path(out_dir)
    names = [o.name for o in objects]
    if len(set(names)) != len(names):
        raise TwinError(f"object names must be unique, got {names}")
    twins: dict[str, Twin] = {}
    for obj in objects:
        robot_state = _held_state(episode, obj)
        twins[obj.name] = build_twin(episode.view, obj.mask, obj.label, config, rng=rng, out_dir=out_dir,
                                     name=obj.name, robot_state=robot_state,
                                     exclude_fn=exclude_fn, vlm=vlm)
    atomic_write_json(out_dir / "twins.json", {
        "format": "drake_twin.twins/1",
        "twins": [{"name": n, "role": o.role, "sdf": t.sdf_path.name} for (n, t), o in zip(twins.items(), objects)],
    })
    return twins


_OPEN_WIDTH = 0.08  # m; a Gen3 Lite 2F gripper opens to ~85 mm


def _held_state(episode: Episode, obj: MaskedObject):
    state = episode.robot_state
    if obj.role != "manipulated" or state is None or state.X_WG is None or state.gripper_width is None:
        return None
    if state.gripper_width >= _OPEN_WIDTH:
        return None
    # Held only if the tool frame projects into (or next to) the object's mask.
    from drake_twin.geometry import invert, project_points

    p_CG = (invert(episode.view.X_WC) @ np.append(state.X_WG[:3, 3], 1.0))[:3]
    if p_CG[2] <= 0:
        return None
    u, v = project_points(p_CG[None], episode.view.intrinsics)[0]
    rows, cols = np.nonzero(obj.mask)
    near = 20  # pixels of slack around the mask's box
    if rows.min() - near <= v <= rows.max() + near and cols.min() - near <= u <= cols.max() + near:
        return state
    return None
