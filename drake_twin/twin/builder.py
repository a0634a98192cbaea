"""End-to-end digital twin of one observed object: mask + RGB-D view → SDF.

Steps of :func:`build_twin` (each one a module of this package):

1. the object's world cloud from the mask and depth (robot points removed with
   ``exclude_fn``, points within ``table_clearance`` of the table dropped);
2. a mesh from the configured :class:`MeshSource` (fit / library / hunyuan3d);
3. alignment — skipped for fitted meshes (they carry ``X_WO`` at true scale),
   two-stage (or direct) for library and generated meshes, which also gives scale;
4. the material: ``config.material``, a VLM answer, or the offline guess from the
   label and the observed colour;
5. mass properties of the (scaled) mesh from the material's density and shell;
6. convex collision pieces to a face budget (or CoACD parts);
7. :class:`SdfModel` → :func:`write_sdf`, plus ``<slug>.twin.json`` (the summary).

Grasped objects: with ``robot_state`` (its ``X_WG``) the result also holds
``X_GO = inv(X_WG) @ X_WO``; the gripper's points are removed with ``exclude_fn``
or, when none is given, with :func:`gripper_exclude_fn`: two finger boxes and the
palm at ``X_WG``, sized and oriented by the robot model's pad geometry
(``drake_twin.sim.robot.load_robot_config(robot_state.robot).pad``) when it loads.
With the pad geometry and ``robot_state.gripper_width`` the alignment is also told the
grasp (:class:`~drake_twin.twin.align.GraspContact`: pads at ``X_WG``, the measured
opening), which its contact prior uses when ``AlignConfig.contact_turns`` /
``contact_weight`` are set (off by default).
Arm links other than the fingers are not excluded (pass an ``exclude_fn`` for them).
"""

from __future__ import annotations

import logging
import pathlib
import tempfile
import time
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import trimesh

from drake_twin.config import to_dict
from drake_twin.episode import CameraView, RobotState
from drake_twin.errors import DrakeTwinError, choices
from drake_twin.geometry import invert, make_transform, pose_to_dict
from drake_twin.runtime.files import atomic_write_json
from drake_twin.twin.align import (AlignConfig, AlignmentResult, GraspContact, MovedView, Observation,
                                    align_direct, align_two_stage)
from drake_twin.twin.align.types import ExcludeFn, as_exclude_fn, boxes_exclude_fn
from drake_twin.twin.collision import convex_collision
from drake_twin.twin.inertia import mass_properties
from drake_twin.twin.materials import guess_material, load_materials, material_from_vlm
from drake_twin.twin.mesh_source import MeshSourceConfig, make_mesh_source
from drake_twin.twin.sdf import SdfModel, sanitize_name, write_sdf

__all__ = ["TwinConfig", "Twin", "TwinError", "build_twin", "gripper_exclude_fn", "grasp_contact", "TWIN_FORMAT"]

log = logging.getLogger(__name__)

TWIN_FORMAT = "drake_twin.twin/1"


class TwinError(DrakeTwinError):
    """A twin cannot be built from these inputs (bad mask, no depth, unknown material)."""

    exit_code = 3


@dataclass
class TwinConfig:
    """How a twin is built. Lengths in metres.

    mesh_source: where the mesh comes from. align / align_method: alignment of library
    and generated meshes. collision_max_faces / collision_decompose: the collision
    budget (NOTES-drake.md: ~250 faces keeps hydroelastic rollouts fast).
    material: library name that overrides the choice; material_source: 'offline'
    (label + colour) or 'vlm' (needs a VLM passed to build_twin). table_distance:
    RANSAC inlier distance of the table plane when its height is not given.
    table_clearance: object points lower than this above the table are dropped.
    gripper_*: the default gripper exclusion (finger box size (x, y, z) in G, palm
    box size and its centre along G's z, margin added to every box).
    """

    mesh_source: MeshSourceConfig = field(default_factory=MeshSourceConfig)
    align: AlignConfig = field(default_factory=AlignConfig)
    align_method: Literal["two_stage", "direct"] = "two_stage"
    collision_max_faces: int = 250
    collision_decompose: bool = False
    material: str | None = None
    material_source: Literal["offline", "vlm"] = "offline"
    resolution_hint: float = 0.01
    table_distance: float = 0.004
    table_clearance: float = 0.003
    gripper_finger_size: tuple[float, float, float] = (0.02, 0.012, 0.05)
    gripper_palm_size: tuple[float, float, float] = (0.06, 0.10, 0.04)
    gripper_palm_z: float = -0.045
    gripper_margin: float = 0.004
    library_collision: bool = True  # library meshes collide through the library's own convex pieces

    def __post_init__(self):
        if self.collision_max_faces < 4:
            raise ValueError(f"collision_max_faces must be >= 4 (a tetrahedron), got {self.collision_max_faces}")
        if self.material is not None:
            names = load_materials()
            if self.material not in names:
                raise ValueError(f"unknown material {self.material!r}. Valid choices: {choices(names)}")
        for name in ("table_distance", "resolution_hint"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive metres, got {getattr(self, name)}")


@dataclass
class Twin:
    """A built twin. ``X_WO`` (4, 4): the twin's frame O (its SDF link frame) in world;
    ``X_GO`` the same in the gripper frame when grasped; ``mass`` kg; ``scale`` applied
    to the source mesh (1 for fitted meshes); friction coefficients; paths of the SDF
    and of the twin's visual mesh (in O, metres)."""

    name: str
    label: str
    sdf_path: pathlib.Path
    X_WO: np.ndarray
    X_GO: np.ndarray | None
    mass: float
    material: str
    mesh_path: pathlib.Path
    alignment: AlignmentResult | None
    source: str
    kind: str
    scale: float
    p_OCom: np.ndarray
    I_Com: np.ndarray
    mu_static: float
    mu_dynamic: float
    mass_method: str
    collision_pieces: int
    residual_rms: float | None = None
    timings: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        alignment = None
        if self.alignment is not None:
            a = self.alignment
            alignment = {"method": a.method, "scale": a.scale, "rmse": a.rmse, "fitness": a.fitness,
                         "coarse_score": a.coarse_score, "hypotheses_tried": a.hypotheses_tried,
                         "selection_margin": None if not np.isfinite(a.selection_margin) else a.selection_margin,
                         "ambiguous": a.ambiguous, "part_shown": a.part_shown, "part_hidden": a.part_hidden,
                         "timings": dict(a.timings)}
        return {
            "format": TWIN_FORMAT, "name": self.name, "label": self.label,
            "sdf": self.sdf_path.name, "mesh": str(self.mesh_path.relative_to(self.sdf_path.parent)),
            "X_WO": pose_to_dict(self.X_WO), "X_GO": None if self.X_GO is None else pose_to_dict(self.X_GO),
            "mass": self.mass, "material": self.material, "mass_method": self.mass_method,
            "p_OCom": [float(v) for v in self.p_OCom], "I_Com": np.asarray(self.I_Com).tolist(),
            "mu_static": self.mu_static, "mu_dynamic": self.mu_dynamic,
            "source": self.source, "kind": self.kind, "scale": self.scale, "residual_rms": self.residual_rms,
            "collision_pieces": self.collision_pieces, "alignment": alignment, "timings": dict(self.timings),
        }


def gripper_exclude_fn(X_WG: np.ndarray, gripper_width: float | None, config: TwinConfig, *,
                       pad=None) -> ExcludeFn:
    """Boxes of the gripper at tool pose ``X_WG``: two fingers either side of the closing
    axis at ``±(width/2 + thickness/2)`` and the palm behind them; points between the
    pads (the held object) are kept. ``pad``: the robot's
    :class:`drake_twin.sim.robot.PadGeometry` (closing / approach axes and pad size in
    the tool frame); without it the closing axis is G's y, the approach G's z and the
    finger box ``config.gripper_finger_size``."""
    width = 0.04 if gripper_width is None else float(gripper_width)
    X_WG = np.asarray(X_WG, dtype=float)
    if pad is not None:
        X_GP = pad.X_TG()  # pad frame: y closing, z approach, origin between the pads
        size = (pad.width, pad.thickness, pad.depth)
    else:
        X_GP, size = np.eye(4), tuple(config.gripper_finger_size)
    X_WP = X_WG @ X_GP
    boxes = [(X_WP @ make_transform(None, [0.0, side * (width / 2 + size[1] / 2), 0.0]), size) for side in (-1.0, 1.0)]
    boxes.append((X_WP @ make_transform(None, [0.0, 0.0, config.gripper_palm_z]), config.gripper_palm_size))
    return boxes_exclude_fn(boxes, margin=config.gripper_margin)


def _robot_pad(robot_state: RobotState):
    """The named robot's pad geometry, or None when its model cannot be loaded."""
    try:
        from drake_twin.sim.robot import load_robot_config

        return load_robot_config(robot_state.robot).pad
    except (ImportError, DrakeTwinError) as exc:
        log.info("twin: no pad geometry for robot %r (%s); using config.gripper_finger_size", robot_state.robot, exc)
        return None


def grasp_contact(robot_state: RobotState, pad) -> GraspContact | None:
    """What the robot knows of its grasp, for the alignment's pad-contact prior: the pads
    of ``pad`` (:class:`drake_twin.sim.robot.PadGeometry`) at the tool pose
    ``robot_state.X_WG`` with the measured opening ``robot_state.gripper_width``. None
    without a pad geometry, a pose or a width, or with a closed gripper (0 m: nothing is
    between the pads); a negative width is a :class:`TwinError`."""
    width = robot_state.gripper_width
    if width is not None and not width >= 0:
        raise TwinError(f"robot_state.gripper_width must be >= 0 m (the opening between the pads), got {width}")
    if pad is None or robot_state.X_WG is None or not width:
        return None
    return GraspContact.from_tool(np.asarray(robot_state.X_WG, dtype=float), float(width), pad)


def _check_mask(view: CameraView, mask) -> np.ndarray:
    mask = np.asarray(mask)
    h, w = view.intrinsics.height, view.intrinsics.width
    if mask.ndim == 3 and mask.shape[2] in (3, 4):  # an RGB(A) PNG: any non-black pixel
        mask = mask[..., :3].any(axis=2)
    if mask.shape != (h, w):
        raise TwinError(f"mask is {mask.shape[1] if mask.ndim > 1 else '?'}x{mask.shape[0]} but the image is "
                        f"{w}x{h}; the mask must come from this Episode's base camera")
    mask = mask.astype(bool)
    if not mask.any():
        raise TwinError("mask is empty: the object has no pixels in this view")
    return mask


def _table_plane(view: CameraView, mask: np.ndarray, config: TwinConfig, rng) -> tuple[float, np.ndarray]:
    """Table height and normal from the depth outside the mask (RANSAC)."""
    from drake_twin.perception import fit_table_plane, world_cloud

    sparse = np.zeros_like(mask)
    sparse[::4, ::4] = True  # every 16th pixel: plenty for a plane, 10x faster than all of them
    cloud = world_cloud(view, sparse & ~mask, with_colors=False)
    plane = fit_table_plane(cloud.p_W, distance=config.table_distance, iterations=500, rng=rng)
    return float(-plane.offset), np.asarray(plane.normal_W, dtype=float)


def _object_cloud(view, mask, table_height, normal, exclude_fn, config, label):
    from drake_twin.perception import world_cloud

    cloud = world_cloud(view, mask, with_colors=True)
    keep = cloud.p_W @ normal - table_height > config.table_clearance
    if exclude_fn is not None:
        keep &= ~np.asarray(exclude_fn(cloud.p_W), dtype=bool).reshape(-1)
    if np.count_nonzero(keep) < 30:
        raise TwinError(f"the cloud of {label!r} has {np.count_nonzero(keep)} points above the table and off the "
                        "robot (needs >= 30): no depth inside the mask?")
    return cloud.p_W[keep], cloud.rgb[keep]


def _choose_material(label, rgb, view, mask, config, vlm, library) -> str:
    if config.material is not None:
        return config.material
    if config.material_source == "vlm":
        if vlm is None:
            raise TwinError("material_source is 'vlm' but no VLM was passed to build_twin; "
                            "pass vlm=... or set material_source: offline")
        return material_from_vlm(vlm, view.color, label, library)
    from drake_twin.perception import name_colour

    return guess_material(label, name_colour(rgb)[0])


def _library_pieces(source, scale: float) -> list[trimesh.Trimesh] | None:
    """The library object's convex collision pieces scaled like its mesh, or None when
    the source is not an object-library mesh. A single hull of an open box or cup is
    solid: nothing could go "in" it in simulation; the library's pieces (bottom plate +
    walls) keep containers hollow."""
    if source.source != "library":
        return None
    from drake_twin.objects import get_object, list_objects

    if source.kind not in list_objects():
        return None
    pieces = []
    for path in get_object(source.kind).collision_meshes:
        piece = trimesh.load(path, force="mesh")
        piece.apply_scale(scale)
        pieces.append(piece)
    return pieces or None


def _export(mesh: trimesh.Trimesh, path: pathlib.Path) -> pathlib.Path:
    plain = trimesh.Trimesh(np.asarray(mesh.vertices), np.asarray(mesh.faces), process=False)
    path.write_text(trimesh.exchange.obj.export_obj(plain, include_normals=True, include_color=False,
                                                    include_texture=False))
    return path


def _moved_views(more_views, X_WG, config: TwinConfig) -> tuple:
    """:class:`MovedView` s of a grasped object from ``(view, mask, robot_state)`` triples:
    the motion is the tool's from the first state (``X_WG``) to each one's, the robot's
    points removed at each state's tool pose and opening."""
    more_views = tuple(more_views)
    if not more_views:
        return ()
    if X_WG is None:
        raise TwinError("more_views are views of a grasped object after the arm moved it: they need robot_state "
                        "(with X_WG) for the first view too")
    moved = []
    for k, item in enumerate(more_views):
        if len(item) != 3:
            raise TwinError(f"more_views[{k}] must be (view, mask, robot_state), got {len(item)} items")
        view_k, mask_k, state_k = item
        if state_k is None or state_k.X_WG is None:
            raise TwinError(f"more_views[{k}]: its robot_state has no X_WG (the tool pose that moved the object)")
        X_WG_k = np.asarray(state_k.X_WG, dtype=float)
        exclude_k = gripper_exclude_fn(X_WG_k, state_k.gripper_width, config, pad=_robot_pad(state_k))
        moved.append(MovedView(Observation(_check_mask(view_k, mask_k), view_k), X_WG_k @ invert(X_WG), exclude_k))
    return tuple(moved)


def build_twin(view: CameraView, mask, label: str, config: TwinConfig | None = None, *,
               rng: np.random.Generator, out_dir: str | pathlib.Path, name: str | None = None,
               table_height: float | None = None, table_normal=(0.0, 0.0, 1.0),
               robot_state: RobotState | None = None, exclude_fn=None, vlm=None, more_views=()) -> Twin:
    """Build the twin of the object under ``mask`` (``(H, W)`` bool of ``view``) and write
    ``<out_dir>/<slug>.sdf``, its meshes and ``<slug>.twin.json``. ``table_height`` (m,
    plane ``n · p = h`` with ``table_normal``) is estimated from the view when None.
    ``robot_state`` (with ``X_WG``) marks the object as grasped; ``exclude_fn`` maps
    world points to True where they are the robot. ``more_views``: for a grasped object,
    ``(view, mask, robot_state)`` of it seen again after the arm moved it (the wrist
    turned; each state with its ``X_WG``): the two-stage alignment uses them all
    (``align_two_stage(more_views=)``), the pose is the first view's."""
    config = config or TwinConfig()
    name = sanitize_name(name or label)
    out_dir = pathlib.Path(out_dir)
    timings: dict[str, float] = {}
    start = time.perf_counter()
    mask = _check_mask(view, mask)
    X_WG, grasp = None, None
    if robot_state is not None:
        if robot_state.X_WG is None:
            raise TwinError("robot_state has no X_WG: the grasped case needs the tool pose")
        X_WG = np.asarray(robot_state.X_WG, dtype=float)
        pad = _robot_pad(robot_state)
        grasp = grasp_contact(robot_state, pad)
        if exclude_fn is None:
            exclude_fn = gripper_exclude_fn(X_WG, robot_state.gripper_width, config, pad=pad)
    exclude_fn = as_exclude_fn(exclude_fn)
    moved = _moved_views(more_views, X_WG, config)
    if table_height is None:
        table_height, table_normal = _table_plane(view, mask, config, rng)
    normal = np.asarray(table_normal, dtype=float) / np.linalg.norm(table_normal)
    p_WP, rgb = _object_cloud(view, mask, table_height, normal, exclude_fn, config, label)
    timings["cloud"] = time.perf_counter() - start

    t = time.perf_counter()
    rows, cols = np.nonzero(mask)
    crop = np.ascontiguousarray(view.color[rows.min():rows.max() + 1, cols.min():cols.max() + 1, :3])
    source = make_mesh_source(config.mesh_source).mesh_for(label=label, color_crop=crop, cloud_W=p_WP,
                                                           table_height=table_height, table_normal=normal)
    timings["mesh"] = time.perf_counter() - t

    t = time.perf_counter()
    alignment = None
    mesh = source.mesh.copy()
    if source.X_WO is not None:
        X_WO, scale = np.asarray(source.X_WO, dtype=float), 1.0
    else:
        observation = Observation(mask, view, p_WP)
        if config.align_method == "two_stage":
            alignment = align_two_stage(mesh, observation, config.align, rng=rng, exclude_fn=exclude_fn, X_WG=X_WG,
                                        grasp=grasp, more_views=moved)
        else:
            alignment = align_direct(mesh, observation, config.align, rng=rng, exclude_fn=exclude_fn, X_WG=X_WG)
        X_WO, scale = alignment.X_WO, float(alignment.scale)
        mesh.apply_scale(scale)
        if alignment.ambiguous:
            log.warning("twin %r: the pose is ambiguous from this view (a materially different pose scores within "
                        "%.3f of it, AlignConfig.ambiguity_margin %.3f); another view of the object would tell them "
                        "apart (build_twin(more_views=...))", label, alignment.selection_margin,
                        config.align.ambiguity_margin)
        if alignment.part_hidden:  # information, not a warning: Table I's mugs, seeds 0-2: 16 of 19 such right
            log.info("twin %r: the part that breaks its symmetry about its axis (a handle) is hidden from this "
                        "view (%.4f of the pose's pixels show it, AlignConfig.hidden_part_fraction %.4f): its turn "
                        "about the axis rests on the texture alone; another view would show it "
                        "(build_twin(more_views=...))", label, alignment.part_shown, config.align.hidden_part_fraction)
    timings["align"] = time.perf_counter() - t

    t = time.perf_counter()
    library = load_materials()
    material_name = _choose_material(label, rgb, view, mask, config, vlm, library)
    material = library[material_name]
    props = mass_properties(mesh, material.density, shell_thickness=material.shell_thickness)
    pieces = _library_pieces(source, scale) if config.library_collision else None
    if pieces is None:
        pieces = convex_collision(mesh, max_faces=config.collision_max_faces, decompose=config.collision_decompose)
    rgba = tuple(float(c) for c in np.append(rgb.mean(axis=0) / 255.0, 1.0))
    with tempfile.TemporaryDirectory(prefix="drake_twin_twin_") as tmp:
        tmp = pathlib.Path(tmp)
        visual = _export(mesh, tmp / "visual.obj")
        collision = [_export(p, tmp / f"collision_{i:02d}.obj") for i, p in enumerate(pieces)]
        model = SdfModel(name=name, visual_mesh=visual, collision_meshes=collision, mass=props.mass,
                         p_OCom=props.p_OCom, I_Com=props.I_Com, mu_static=material.static_friction,
                         mu_dynamic=material.dynamic_friction, hydroelastic_modulus=material.hydroelastic_modulus,
                         dissipation=material.hunt_crossley_dissipation, rgba=rgba,
                         resolution_hint=config.resolution_hint)
        sdf_path = write_sdf(model, out_dir)
    timings["physics"] = time.perf_counter() - t
    timings["total"] = time.perf_counter() - start
    slug = sdf_path.stem
    mesh_path = out_dir / f"{slug}_meshes" / "visual.obj"
    twin = Twin(name=name, label=label, sdf_path=sdf_path, X_WO=X_WO,
                X_GO=None if X_WG is None else invert(X_WG) @ X_WO, mass=props.mass, material=material_name,
                mesh_path=mesh_path, alignment=alignment, source=source.source, kind=source.kind, scale=scale,
                p_OCom=props.p_OCom, I_Com=props.I_Com, mu_static=material.static_friction,
                mu_dynamic=material.dynamic_friction, mass_method=props.method, collision_pieces=len(pieces),
                residual_rms=source.residual_rms, timings=timings)
    summary = twin.to_dict()
    summary["config"] = to_dict(config)
    atomic_write_json(out_dir / f"{slug}.twin.json", summary)
    log.info("twin %r: %s/%s mesh, %s %.3f kg, %d collision pieces, %.2f s", name, source.source, source.kind,
             material_name, props.mass, len(pieces), timings["total"])
    return twin
