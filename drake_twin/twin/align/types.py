"""Configuration, inputs and result of mesh-to-observation alignment.

Pose convention of every result: the mesh's vertices ``p_OV`` (unit scale, its own
canonical frame O) appear in the world at ``p_WV = X_WO @ (scale * p_OV)``.
"""

from __future__ import annotations

import dataclasses
import pathlib
from dataclasses import dataclass, field
from typing import Callable, Literal, Sequence

import numpy as np
import trimesh

from drake_twin.episode import CameraView
from drake_twin.errors import DrakeTwinError
from drake_twin.geometry import depth_to_points, invert, transform_points

__all__ = ["AlignConfig", "Observation", "AlignmentResult", "AlignmentError", "ExcludeFn", "boxes_exclude_fn",
           "as_exclude_fn", "check_mesh"]

ExcludeFn = Callable[[np.ndarray], np.ndarray]
"""Maps world points ``p_WP (N, 3)`` to an ``(N,)`` bool mask: True where the point is the robot."""


class AlignmentError(DrakeTwinError):
    """Alignment inputs are inconsistent (empty mask, size mismatch, mesh without faces)."""

    exit_code = 3


@dataclass
class AlignConfig:
    """Two-stage alignment (render-and-compare, then bbox scale + RANSAC + ICP) and the
    direct baseline. Lengths in metres, angles in radians."""

    num_rotations: int = 240                   # super-Fibonacci rotation hypotheses over SO(3)
    # elongated objects (model's and observed cloud's principal std ratio >= principal_axis_elongation):
    # also the rotations putting the model's long axis on the observed one, both ways, turned in
    # principal_axis_spins steps about it (rotations.principal_axis_rotations); 0 = off
    principal_axis_spins: int = 12
    principal_axis_elongation: float = 2.5          # banana 3.1 (observed 3.0-5.0, end-on 1.65); bottle 1.97, boxes <= 1.76
    render_size: tuple[int, int] = (160, 120)  # coarse renders (width, height), pixels
    refine_render_size: tuple[int, int] = (320, 240)  # model-side partial cloud renders
    crop_margin: float = 1.5                   # virtual crop camera's field / object's angular size
    occluder_dropout_px: float = 2.0           # Episode-camera pixels without depth this near an occluder's (robot,
    # nearer surface) are not compared (a sensor drops an occluder's edge: object or background; make_crop)
    coarse_corrections: int = 1                # centroid + silhouette-area scale corrections per hypothesis
    prefilter_top_k: int = 24                  # hypotheses rendered after the point-splat pre-filter; 0 = all
    prefilter_points: int = 6000               # oriented surface samples splatted by the pre-filter
    prefilter_downsample: int = 2              # pre-filter image = render_size / this
    local_top_k: int = 3                       # best grid hypotheses refined by a local rotation search (4 -> 3:
    # Table I 137 / 140 both, the same failures; coarse renders 265 -> 229, mean 0.52 -> 0.46 s untextured)
    local_corrections: int = 1                 # centroid + area corrections per local-search move
    local_iterations: int = 3                  # step halvings of that search (2 measured: -27 % renders, 4 of 30 held-banana / held-foam / sugar-box trials lost)
    silhouette_weight: float = 1.0             # score = w_s IoU - w_d depth residual + w_c colour + w_f features
    depth_weight: float = 0.5
    depth_truncation: float = 0.02             # depth residuals clipped here (m) before averaging
    color_weight: float = 0.0                  # coarse colour re-rank of textured meshes; off: at 0.2 it changed none of
    # Table I's 140 outcomes (dd65223) for 16 colour + 16 depth renders (~0.07 s); colour decides at the selection
    features: Literal["offline", "dinov2"] = "offline"
    feature_weight: float = 1.0                # weight of the DINOv2 cosine similarity
    dinov2_weights: pathlib.Path | None = None  # TorchScript file or Hugging Face folder of DINOv2
    appearance_top_k: int = 16                 # hypotheses re-ranked with colour / DINOv2 terms
    voxel_size: float | None = None            # registration voxel (m); None: object extent / 25, in [2 mm, 1 cm]
    ransac_iterations: int = 100000
    ransac_confidence: float = 0.999
    icp_threshold: float | None = None         # ICP correspondence distance (m); None: 2 voxels
    icp_iterations: int = 60
    refine_rounds: int = 2                     # bbox scale + RANSAC/ICP rounds, re-rendering the model side
    refine_hypotheses: int = 2                 # distinct coarse hypotheses fully refined; best re-rendered score wins
    hypothesis_separation: float = 0.5236      # rad (30 deg): refined hypotheses differ at least this much
    flip_hypotheses: bool = True               # also refine the best one turned 180 deg about each box axis (ICP)
    quarter_turn_hypotheses: bool = True       # ... and turned by the other turn_steps multiples about each (ICP)
    turn_steps: int = 6                        # ... those turns: the multiples of 360/turn_steps deg (6: 60 deg)
    # the box-turn seeds (10 on a mug, 15 on a box) screened as a spin's turns (pipeline._screen_turns:
    # a cheap ICP in the coarse crop, the coarse selection score) and only the turn_screen_keep best
    # refined; 0 = all. Table I at 20 trials: 4 the same per row as 0 (273 / 280), the alignment
    # 0.87 of the time; 3 traded a free mug for a held one
    turn_screen_keep: int = 4
    # every first-round pose of a mesh without a near-symmetry axis turned 180 deg about the box axes whose
    # half turn is a near-symmetry (spin.half_turn_axes: a box's three, the mustard bottle's long one),
    # screened (pipeline._screen_turns), the refined_flips best refined once: the print can only choose among
    # a near-box's half-turned members that are in the set (pipeline._refined_flips); 0 = off
    refined_flips: int = 2
    refine_keep: int = 4                       # starts refined past the first round (best by selection score)
    free_space_weight: float = 0.5             # selection: - w_v (rendered pixels in front of an observed surface)
    # selection: + w (colour correlation, select.py), textured meshes only. A generated texture is wrong in
    # places (a thin wall's inside colour on the outside); at 1 its correlation outvoted the geometry's
    # handle on the mug (free 17, held 12: view 0.936 vs 0.911, print 0.41 vs 0.60). Table I at 20 trials:
    # 0.5 is >= 1 on every row (273 -> 274 / 280), mug rows over seeds 0-2 108 against 100 of 120; 0.25
    # lost held foam bricks (95 -> 85), whose quarter turns only the print tells apart
    selection_color_weight: float = 0.5
    selection_print_weight: float = 0.5        # texture source: weight of the grey print against the hue's 1
    # (select.texture_agreement; on 213 recorded trials 0.5 picked a right start in 208, 1 in 204)
    selection_color_source: Literal["texture", "render"] = "texture"  # selection colour: the texture at the shown
    # surface (hue + grey print, select.texture_agreement) or the lit render's grey print (select.color_agreement)
    refine_occlusion: bool = True              # refinement: model pixels behind a nearer non-object surface left out
    refine_mask_dropouts: bool = True          # refinement: model pixels in the mask without observed depth left out
    direct_points: int = 5000                  # surface samples of the whole mesh in the direct baseline
    coarse_occlusion: bool = True              # coarse + pre-filter: rendered pixels behind a nearer non-object surface are not compared
    spin_hypotheses: int = 0                   # coarse: best hypotheses also turned 360/n deg steps about each box axis; 0 = off
    spin_top_k: int = 2                        # ... that many best distinct hypotheses are turned
    spin_local_top_k: int = 2                  # ... local search from that many best turned copies
    # held objects (align_two_stage(grasp=), contact.py): the spin_top_k best hypotheses turned in
    # 360/n deg steps about the closing axis and the box axes; only the contact_render_k with the
    # lowest pad-contact residual (and <= contact_tolerance x the opening) are rendered; 0/1 = off.
    # Off by default with contact_weight 0: 12 / 5.0 took the held mug 7 -> 8 of 10 but lost a held
    # foam brick 9 -> 8 (a contact-consistent quarter turn), +15-20 % coarse renders (alignment.md)
    contact_turns: int = 0
    contact_render_k: int = 8
    contact_local_top_k: int = 1               # ... local search from that many best rendered ones
    contact_tolerance: float = 0.15
    contact_weight: float = 0.0                # selection: - w (pad-contact residual - slack) / opening (5: opt-in)
    contact_slack: float = 0.005               # m of pad-contact residual not penalised (generated-mesh error)
    # held objects: each of the refine_keep best first-round poses whose scale differs from the one
    # the gripper opening gives its rotation (contact.grasp_scaled) by more than this fraction is
    # also refined from that scale (the fingers hide most of a held brick: its seen part's bbox scale
    # was 0.68 of the truth in a Table I trial); 0 = off
    grasp_scale_tolerance: float = 0.12
    # held objects (coarse._grasp_grid), when the best coarse hypothesis's scale disagrees with the
    # opening's for its rotation by more than grasp_scale_tolerance: the rotation grid again, each at
    # its opening scale (within grasp_grid_scale_range x the bbox scale either way), pre-filtered, the
    # grasp_grid_top_k best rendered with the scale kept, the grasp_grid_keep best distinct ones refined
    # as more starts (ICP, the scale kept in their first round); 0 = off. Held foam brick 16: the bbox
    # scale of what the fingers leave in view is 0.68, the right rotation ranks 224th of 240 at it,
    # first at the opening's scale (pre-filter rank 25: hence 32 rendered)
    grasp_grid_keep: int = 2
    grasp_grid_top_k: int = 32
    grasp_grid_scale_range: float = 1.6
    # refinement's last search (spin.py): the axis_spin_top_k best refined poses (one per pose family)
    # turned in 360/axis_spin_steps deg steps about each near-symmetry axis of the mesh (a mug's body
    # axis: a 45 deg turn keeps the samples' distance quantile within axis_spin_tolerance x the sampling's
    # own), the best turns ICP-refined; judged by the selection score. At least 2 families where a half turn
    # across the axis maps the mesh onto itself too (spin.half_turn_axes: a closed can, whose upright and
    # upside-down poses only the print tells apart). axis_spin_top_k 2 -> 1 (session 15): the same outcome
    # on all 280 trials of Table I's axis rows compared (mug free / held seeds 0-3, cup seeds 0-1, soup can
    # seed 1; alignment.py --compare), alignment 0.86-0.97x (session 11's code had lost a held mug with 1)
    axis_spin_steps: int = 24                  # 0 = off
    axis_spin_top_k: int = 1
    axis_spin_tolerance: float = 2.0           # measured: mug, cup, soup can body axes 1.06-1.20; every other box axis of Table I's objects >= 3.58
    axis_spin_keep: int = 3                    # best turns of all the spins together (local maxima of each spin's score) ICP-refined
    # ... the axis_spin_screen best turns (local maxima) first get a cheap ICP (coarse crop,
    # axis_spin_screen_iterations iterations) and are judged again; the axis_spin_keep best of them are
    # refined. An unrefined 15-deg turn's score ranks the right one 5th-8th of 8 on Table I's mugs
    # (free 4 / 18, held 0), its refined copy first. <= axis_spin_keep: no screen
    axis_spin_screen: int = 8
    axis_spin_screen_iterations: int = 5
    # the selection's fine turns (spin.fine_turn, pipeline._fine_turns): the fine_turn_top_k best refined
    # poses whose surfaces lie apart (distinct_fraction, as the margin's) turned about each near-symmetry
    # axis by +-k fine_turn_step_deg (k <= fine_turn_steps), then half a step either side of the best, by
    # the coarse selection score; the best turn replaces the pose when its full-resolution score is higher.
    # ICP leaves the turn about a mug's axis to its handle's few points, and the print's score peaks a few
    # degrees away; 0 = off. Ungated (fine_turns_when_hidden false) on Table I's 120 mug trials of seeds 0-2:
    # 108 -> 107, its 4 gains all with the handle hidden, its 5 losses all with some of it in view
    fine_turn_top_k: int = 3
    fine_turn_step_deg: float = 2.5
    fine_turn_steps: int = 4
    # ... only when the best refined pose hides the mesh's asymmetric part (fine_turns_when_hidden; false:
    # always). Where the pose shows its handle, ICP and the view score have pinned the turn and a fine turn
    # only lifts wrong poses on the print; where it shows none, the texture alone sets the turn. Gated:
    # Table I's mug rows 108 -> 110 of 120 at seeds 0-2 (2 gained, none lost), held-out seeds 3-5 111 -> 112
    # (3 gained, 2 lost, both with the handle hidden), alignment 0.99-1.06x
    fine_turns_when_hidden: bool = True
    # a pose hides the mesh's asymmetric part (spin.asymmetric_faces: faces whose quarter turns about the
    # near-symmetry axis land more than asymmetric_distance x the half-diagonal from the surface — a mug's
    # handle) when at most hidden_part_fraction of its visible pixels show it; AlignmentResult.part_hidden
    # says so of the chosen pose. Table I's mugs, seeds 0-2: the chosen pose showed <= 0.0014 on 20 trials
    # (19 with none of the true handle in view) and >= 0.0029 on the other 100
    hidden_part_fraction: float = 0.002
    asymmetric_distance: float = 0.1
    # the selected pose's last refinement (pipeline._polish): polish_rounds more bbox-scale + ICP
    # rounds from it at polish_voxel x the registration voxel, kept unless the selection score drops
    # (held banana MSSD 0.134 -> 0.083 of the diameter, wooden box 0.129 -> 0.072; 2 rounds: 0.039 /
    # 0.070 at ~3x the cost, +0.3 s on a textured mug)
    polish_rounds: int = 1                     # 0 = off
    polish_voxel: float = 0.5
    # the selection's margin (AlignmentResult.selection_margin): the chosen pose's score minus the best
    # one among the refined poses that differ from it materially — the two placed surfaces lie more
    # than distinct_fraction of the mesh's size apart (Hausdorff; the bounding-box diagonal); a margin
    # below ambiguity_margin marks the result ambiguous (AlignmentResult.ambiguous): the one view
    # barely told the two apart (a mug's hidden handle), and a second view would be worth taking
    distinct_fraction: float = 0.1
    ambiguity_margin: float = 0.05

    def __post_init__(self):
        if self.num_rotations < 1:
            raise ValueError(f"num_rotations must be >= 1, got {self.num_rotations}")
        for name in ("render_size", "refine_render_size"):
            w, h = getattr(self, name)
            if w < 16 or h < 16:
                raise ValueError(f"{name} must be at least 16x16 pixels, got {w}x{h}")
        if self.occluder_dropout_px < 0:
            raise ValueError(f"occluder_dropout_px must be >= 0 Episode-camera pixels, got {self.occluder_dropout_px}")
        if self.crop_margin < 1.0:
            raise ValueError(f"crop_margin must be >= 1 (the crop must contain the object), got {self.crop_margin}")
        if self.depth_truncation <= 0:
            raise ValueError(f"depth_truncation must be positive metres, got {self.depth_truncation}")
        if self.voxel_size is not None and self.voxel_size <= 0:
            raise ValueError(f"voxel_size must be positive metres or null, got {self.voxel_size}")
        if self.icp_threshold is not None and self.icp_threshold <= 0:
            raise ValueError(f"icp_threshold must be positive metres or null, got {self.icp_threshold}")
        if self.prefilter_top_k < 0 or self.prefilter_points < 100 or self.prefilter_downsample < 1:
            raise ValueError("prefilter_top_k must be >= 0 (0 = off), prefilter_points >= 100, prefilter_downsample >= 1")
        if self.free_space_weight < 0 or self.selection_color_weight < 0 or self.selection_print_weight < 0:
            raise ValueError(f"free_space_weight, selection_color_weight and selection_print_weight must be >= 0, got "
                             f"{self.free_space_weight}, {self.selection_color_weight}, {self.selection_print_weight}")
        if self.refined_flips < 0:
            raise ValueError(f"refined_flips must be >= 0 (0 = no half turns of the refined poses), got {self.refined_flips}")
        if self.turn_screen_keep < 0:
            raise ValueError(f"turn_screen_keep must be >= 0 (0 = every box-turn seed refined), got {self.turn_screen_keep}")
        if self.turn_steps < 2:
            raise ValueError(f"turn_steps must be >= 2 (box-turn seeds every 360/turn_steps deg), got {self.turn_steps}")
        if self.selection_color_source not in ("texture", "render"):
            raise ValueError(f"selection_color_source must be 'texture' or 'render', "
                             f"got {self.selection_color_source!r}")
        if self.refine_hypotheses < 1 or self.hypothesis_separation < 0 or self.refine_keep < 1:
            raise ValueError("refine_hypotheses must be >= 1, refine_keep >= 1 and hypothesis_separation >= 0 rad")
        if self.spin_hypotheses == 1 or self.spin_hypotheses < 0 or self.spin_top_k < 1 or self.spin_local_top_k < 0:
            raise ValueError(f"spin_hypotheses must be 0 (off) or >= 2 turns, spin_top_k >= 1 and spin_local_top_k >= 0, "
                             f"got {self.spin_hypotheses}, {self.spin_top_k}, {self.spin_local_top_k}")
        if min(self.contact_turns, self.contact_render_k, self.contact_local_top_k, self.contact_tolerance,
               self.contact_weight, self.contact_slack) < 0:
            raise ValueError(f"contact_turns, contact_render_k, contact_local_top_k, contact_tolerance, contact_weight "
                             f"and contact_slack must be >= 0, got {self.contact_turns}, {self.contact_render_k}, "
                             f"{self.contact_local_top_k}, {self.contact_tolerance}, {self.contact_weight}, "
                             f"{self.contact_slack}")
        if self.grasp_scale_tolerance < 0:
            raise ValueError(f"grasp_scale_tolerance must be >= 0 (0 = off), got {self.grasp_scale_tolerance}")
        if self.grasp_grid_keep < 0 or self.grasp_grid_top_k < 1 or not self.grasp_grid_scale_range > 1:
            raise ValueError(f"grasp_grid_keep must be >= 0 (0 = off), grasp_grid_top_k >= 1 and grasp_grid_scale_range "
                             f"> 1, got {self.grasp_grid_keep}, {self.grasp_grid_top_k}, {self.grasp_grid_scale_range}")
        if self.axis_spin_steps == 1 or min(self.axis_spin_steps, self.axis_spin_top_k, self.axis_spin_keep,
                                            self.axis_spin_screen) < 0 or self.axis_spin_screen_iterations < 1 \
                or self.axis_spin_tolerance < 1.0:
            raise ValueError(f"axis_spin_steps must be 0 (off) or >= 2 turns, axis_spin_top_k, axis_spin_keep and "
                             f"axis_spin_screen >= 0, axis_spin_screen_iterations >= 1, axis_spin_tolerance >= 1 "
                             f"(1 = a perfect symmetry), got {self.axis_spin_steps}, {self.axis_spin_top_k}, "
                             f"{self.axis_spin_keep}, {self.axis_spin_screen}, {self.axis_spin_screen_iterations}, "
                             f"{self.axis_spin_tolerance}")
        if self.fine_turn_top_k < 0 or not self.fine_turn_step_deg > 0 or self.fine_turn_steps < 1:
            raise ValueError(f"fine_turn_top_k must be >= 0 (0 = off), fine_turn_step_deg > 0 degrees and "
                             f"fine_turn_steps >= 1, got {self.fine_turn_top_k}, {self.fine_turn_step_deg}, "
                             f"{self.fine_turn_steps}")
        if not 0.0 <= self.hidden_part_fraction < 1.0 or not self.asymmetric_distance > 0:
            raise ValueError(f"hidden_part_fraction must be in [0, 1) (a share of the pose's visible pixels) and "
                             f"asymmetric_distance > 0 (a fraction of the mesh's half-diagonal), got "
                             f"{self.hidden_part_fraction}, {self.asymmetric_distance}")
        if self.principal_axis_spins < 0 or self.principal_axis_elongation < 1.0:
            raise ValueError(f"principal_axis_spins must be >= 0 (0 = off) and principal_axis_elongation >= 1, got "
                             f"{self.principal_axis_spins}, {self.principal_axis_elongation}")
        if self.local_corrections < 0 or self.coarse_corrections < 0:
            raise ValueError(f"coarse_corrections and local_corrections must be >= 0, got {self.coarse_corrections}, "
                             f"{self.local_corrections}")
        if self.refine_rounds < 1 or self.ransac_iterations < 1 or self.icp_iterations < 1:
            raise ValueError("refine_rounds, ransac_iterations and icp_iterations must be >= 1")
        if not self.distinct_fraction > 0 or self.ambiguity_margin < 0:
            raise ValueError(f"distinct_fraction must be > 0 (of the mesh's size) and ambiguity_margin >= 0 (0 = never "
                             f"ambiguous), got {self.distinct_fraction}, {self.ambiguity_margin}")
        if self.polish_rounds < 0 or not 0 < self.polish_voxel <= 1:
            raise ValueError(f"polish_rounds must be >= 0 (0 = off) and polish_voxel in (0, 1] of the registration "
                             f"voxel, got {self.polish_rounds}, {self.polish_voxel}")


@dataclass
class Observation:
    """What alignment sees of one object.

    mask : ``(H, W)`` bool, the object's pixels in ``view``.
    view : the Episode's CameraView (colour, float32 depth in metres with NaN, camera).
    p_WP : ``(N, 3)`` the object's world-frame cloud; back-projected from mask and
        depth when None.
    """

    mask: np.ndarray
    view: CameraView
    p_WP: np.ndarray | None = None

    def validated(self) -> "Observation":
        """Checked copy with ``p_WP`` filled; raises :class:`AlignmentError` naming the problem."""
        mask = np.asarray(self.mask)
        depth = np.asarray(self.view.depth)
        K = self.view.intrinsics
        if mask.ndim != 2:
            raise AlignmentError(f"observation mask must be a 2-D (H, W) array, got shape {mask.shape}")
        if depth.shape != (K.height, K.width):
            raise AlignmentError(f"depth is {depth.shape[1]}x{depth.shape[0]} but the camera is {K.width}x{K.height}")
        if mask.shape != depth.shape:
            raise AlignmentError(
                f"mask is {mask.shape[1]}x{mask.shape[0]} but depth is {depth.shape[1]}x{depth.shape[0]}; "
                "the mask must come from this camera view")
        mask = mask.astype(bool)
        if not mask.any():
            raise AlignmentError("observation mask is empty: the object has no pixels in this view")
        p_WP = self.p_WP
        if p_WP is None:
            p_WP = transform_points(self.view.X_WC, depth_to_points(depth, K, mask))
        p_WP = np.asarray(p_WP, dtype=float).reshape(-1, 3)
        p_WP = p_WP[np.all(np.isfinite(p_WP), axis=1)]
        if len(p_WP) < 30:
            raise AlignmentError(
                f"the object's cloud has {len(p_WP)} valid points (needs >= 30): no depth inside the mask?")
        return dataclasses.replace(self, mask=mask, p_WP=p_WP)


@dataclass
class AlignmentResult:
    """Pose and scale of the mesh in the world (``p_WV = X_WO @ (scale * p_OV)``),
    registration quality (``rmse`` m, ``fitness`` fraction of source points with a
    correspondence) and stage timings (s)."""

    X_WO: np.ndarray
    scale: float
    rmse: float
    fitness: float
    coarse_score: float | None
    hypotheses_tried: int
    timings: dict[str, float] = field(default_factory=dict)
    X_GO: np.ndarray | None = None             # object in gripper, when X_WG was given
    X_WO_coarse: np.ndarray | None = None
    scale_coarse: float | None = None
    method: Literal["two_stage", "direct"] = "two_stage"
    # every refined start as (X_WO, scale, selection score), in the order tried: what the
    # selection chose among (diagnostics; empty for the direct baseline)
    hypotheses: list = field(default_factory=list)
    # the chosen pose's selection score minus the best materially different refined pose's
    # (AlignConfig.distinct_fraction; inf: none differs), that runner-up (None: none), and whether
    # the margin is below AlignConfig.ambiguity_margin (the direct baseline: never judged)
    selection_margin: float = float("inf")
    X_WO_runner_up: np.ndarray | None = None
    scale_runner_up: float | None = None
    ambiguous: bool = False
    # the share of the chosen pose's visible pixels that show the mesh's asymmetric part (a mug's handle;
    # AlignConfig.hidden_part_fraction), None where the mesh has no near-symmetry axis or no such part; and
    # whether it hides that part — its turn about the axis then rests on the texture alone
    part_shown: float | None = None
    part_hidden: bool = False


def check_mesh(mesh) -> trimesh.Trimesh:
    """The mesh as a Trimesh with faces and finite vertices, or :class:`AlignmentError`."""
    if isinstance(mesh, trimesh.Scene):
        mesh = mesh.to_geometry() if hasattr(mesh, "to_geometry") else mesh.dump(concatenate=True)
    if not isinstance(mesh, trimesh.Trimesh):
        raise AlignmentError(f"expected a trimesh.Trimesh, got {type(mesh).__name__}")
    if len(mesh.faces) == 0 or len(mesh.vertices) < 3:
        raise AlignmentError("the mesh has no faces: alignment renders and samples triangles")
    if not np.all(np.isfinite(mesh.vertices)) or float(np.ptp(mesh.vertices, axis=0).max()) <= 0:
        raise AlignmentError("the mesh's vertices are not finite or span no volume")
    return mesh


def boxes_exclude_fn(boxes: Sequence, *, margin: float = 0.0) -> ExcludeFn:
    """An :data:`ExcludeFn` from world-frame boxes. Each box is an object with ``X_WB``
    ``(4, 4)`` and ``size`` ``(3,)`` (full edge lengths, m) attributes, or a pair
    ``(X_WB, size)``; ``margin`` (m) grows every box."""
    parsed = []
    for i, box in enumerate(boxes):
        X_WB, size = (box.X_WB, box.size) if hasattr(box, "X_WB") else box
        X_WB, size = np.asarray(X_WB, dtype=float), np.asarray(size, dtype=float).reshape(3)
        if X_WB.shape != (4, 4) or np.any(size <= 0):
            raise AlignmentError(f"exclusion box {i}: needs X_WB (4, 4) and a positive size (3,), got {X_WB.shape}, {size}")
        parsed.append((invert(X_WB), size / 2.0 + margin))

    def is_robot(p_WP: np.ndarray) -> np.ndarray:
        inside = np.zeros(len(p_WP), dtype=bool)
        for X_BW, half in parsed:
            inside |= np.all(np.abs(transform_points(X_BW, p_WP)) <= half, axis=1)
        return inside

    return is_robot


@dataclass(frozen=True)
class MovedView:
    """Another observation of the same object after a known rigid motion of it: a held
    object seen again after the wrist turned (the camera need not move).

    observation : the :class:`Observation` after the motion.
    X_moved : ``(4, 4)`` the motion in the world: the object's pose there is
        ``X_moved @ X_WO`` for its pose ``X_WO`` in the first observation (for a held
        object ``X_WG' X_WG^-1``, the gripper's poses after and before).
    exclude_fn : the robot's points in this view, as ``align_two_stage``'s ``exclude_fn``.
    """

    observation: Observation
    X_moved: np.ndarray
    exclude_fn: object = None

    def __post_init__(self):
        X = np.asarray(self.X_moved, dtype=float)
        if X.shape != (4, 4) or not np.all(np.isfinite(X)) or not np.allclose(X[:3, :3].T @ X[:3, :3], np.eye(3),
                                                                             atol=1e-6):
            raise AlignmentError(f"MovedView.X_moved must be a finite rigid (4, 4) transform, got shape {X.shape}")
        object.__setattr__(self, "X_moved", X)


def as_exclude_fn(exclude) -> ExcludeFn | None:
    """``None``, a callable, or a sequence of boxes (see :func:`boxes_exclude_fn`)."""
    if exclude is None or callable(exclude):
        return exclude
    return boxes_exclude_fn(exclude)
