"""Generate models/kinova_gen3_lite/gen3_lite_2f.sdf from the vendor description.

Reads (never copies) the Kinova description in ``drake_twin.paths.data_dir() /
"kinova_gen3_lite"`` and writes the project's own SDFormat model:

* kinematics (joint origins, axes), inertials, velocity and effort limits are
  read from the ROS2 pre-expanded URDF (all vendor files agree on them, see
  SOURCE.txt);
* position limits are the TIGHTER of the ROS1 xacro (gen3_lite_macro.xacro) and
  the ROS2 URDF, per joint and side; the older standalone GEN3-LITE.urdf is
  ignored because its link layout (BASE/SHOULDER/..., joints J0..J5) differs;
* collision geometry: boxes / cylinders fitted to the vendor STL meshes (every
  vertex inside; 1 to 3 primitives per link, chosen by smallest total volume);
* the 2F gripper as a parallel jaw: two prismatic fingers whose opening range
  equals the vendor finger-pad opening measured on the distal-link STLs with
  the vendor kinematics (mimic joints applied by hand).

Usage: ``python tools/fit_kinova_collision.py [--out PATH]``. It logs the fit
report (volume ratio primitives / convex hull per link, gripper numbers).
"""

from __future__ import annotations

import argparse
import itertools
import logging
import math
import pathlib
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np
import trimesh
from scipy.spatial import ConvexHull

from drake_twin.paths import data_dir, models_dir

log = logging.getLogger("fit_kinova_collision")

ARM_LINKS = ["base_link", "shoulder_link", "arm_link", "forearm_link", "lower_wrist_link", "upper_wrist_link"]
ARM_JOINTS = [f"joint_{i}" for i in range(1, 7)]
LINK_COLOUR = "0.18 0.18 0.19 1"  # the real arm is dark anthracite grey
GRIPPER_COLOUR = "0.08 0.08 0.09 1"  # gripper body and fingers are near black


def vendor_paths(root: pathlib.Path) -> dict[str, pathlib.Path]:
    return {
        "ros2_urdf": root / "ros2_kortex/kortex_description/robots/gen3_lite.urdf",
        "ros1_xacro": root / "kortex_description/arms/gen3_lite/6dof/urdf/gen3_lite_macro.xacro",
        "arm_meshes": root / "kortex_description/arms/gen3_lite/6dof/meshes",
        "gripper_meshes": root / "kortex_description/grippers/gen3_lite_2f/meshes",
    }


def _joints(path: pathlib.Path) -> dict[str, ET.Element]:
    tree = ET.parse(path)
    return {j.get("name").replace("${prefix}", ""): j for j in tree.iter("joint") if j.get("type")}


def tighter_limits(ros1_xacro: pathlib.Path, ros2_urdf: pathlib.Path) -> dict[str, tuple[float, str, float, str]]:
    """Per arm joint ``(lower, source, upper, source)``: the tighter of the two files."""
    ros1, ros2 = _joints(ros1_xacro), _joints(ros2_urdf)
    out = {}
    for name in ARM_JOINTS:
        l1, u1 = (float(ros1[name].find("limit").get(k)) for k in ("lower", "upper"))
        l2, u2 = (float(ros2[name].find("limit").get(k)) for k in ("lower", "upper"))
        lower, lsrc = (l1, "ROS1 xacro") if l1 >= l2 else (l2, "ROS2 urdf")
        upper, usrc = (u1, "ROS1 xacro") if u1 <= u2 else (u2, "ROS2 urdf")
        out[name] = (lower, lsrc, upper, usrc)
    return out


# ---------------------------------------------------------------- primitive fitting
@dataclass
class Primitive:
    kind: str  # "box" | "cylinder"
    R_LP: np.ndarray  # (3, 3) primitive axes in the link frame (cylinder axis = column 2)
    p_LP: np.ndarray  # (3,) centre in the link frame
    size: tuple[float, ...]  # box (x, y, z) or cylinder (radius, length)

    @property
    def volume(self) -> float:
        if self.kind == "box":
            return float(np.prod(self.size))
        return math.pi * self.size[0] ** 2 * self.size[1]


def _frames(points: np.ndarray) -> list[np.ndarray]:
    """Candidate primitive orientations: link axes (each as the cylinder axis) and the OBB."""
    eye = np.eye(3)
    frames = [eye[:, [1, 2, 0]], eye[:, [2, 0, 1]], eye]
    to_origin, _ = trimesh.bounds.oriented_bounds(points)
    R_obb = to_origin[:3, :3].T
    frames += [R_obb[:, [1, 2, 0]], R_obb[:, [2, 0, 1]], R_obb]
    return frames


def _fit_one(points: np.ndarray) -> Primitive:
    if len(points) > 8:  # a bounding primitive depends only on the hull vertices
        points = points[ConvexHull(points).vertices]
    best = None
    for R in _frames(points):
        local = points @ R
        lo, hi = local.min(0), local.max(0)
        box = Primitive("box", R, R @ ((lo + hi) / 2), tuple(hi - lo))
        xy = local[:, :2]
        if len(xy) > 3:
            xy = xy[ConvexHull(xy).vertices]
        centre, radius = trimesh.nsphere.minimum_nsphere(xy)
        c = np.array([centre[0], centre[1], (lo[2] + hi[2]) / 2])
        cyl = Primitive("cylinder", R, R @ c, (float(radius), float(hi[2] - lo[2])))
        for cand in (box, cyl):
            if best is None or cand.volume < best.volume:
                best = cand
    return best


def fit_primitives(points: np.ndarray, max_parts: int = 3, gain: float = 0.85) -> list[Primitive]:
    """Cover ``points`` (n, 3) with 1..max_parts primitives split along one axis.

    A split with one more part is kept only if it shrinks the total volume below
    ``gain`` times the best with fewer parts (fewer primitives, faster contact)."""
    best = [_fit_one(points)]
    qs = np.linspace(0.1, 0.9, 9)
    for n_parts in range(2, max_parts + 1):
        cand_best = None
        frames = _frames(points)
        for R in (np.eye(3), frames[5]):
            for axis in range(3):
                s = points @ R[:, axis]
                cuts_all = np.quantile(s, qs)
                for cuts in itertools.combinations(cuts_all, n_parts - 1):
                    edges = [-np.inf, *cuts, np.inf]
                    parts = [points[(s >= a) & (s <= b)] for a, b in zip(edges[:-1], edges[1:])]
                    if any(len(p) < 4 for p in parts):
                        continue
                    prims = [_fit_one(p) for p in parts]
                    if cand_best is None or sum(p.volume for p in prims) < sum(p.volume for p in cand_best):
                        cand_best = prims
        if cand_best and sum(p.volume for p in cand_best) < gain * sum(p.volume for p in best):
            best = cand_best
    return best


# ---------------------------------------------------------------- gripper measurement
def measure_gripper(paths: dict[str, pathlib.Path]) -> dict[str, float]:
    """Finger-pad opening of the vendor gripper over its bottom-joint range [0, 0.85].

    Pad surface = distal-link vertices whose normal points to the other finger
    (cosine > 0.5 along the closing axis y of gripper_base_link); the opening is
    the gap along y between the two pad surfaces."""
    from pydrake.multibody.parsing import Parser
    from pydrake.multibody.plant import MultibodyPlant

    plant = MultibodyPlant(0.0)
    parser = Parser(plant)
    parser.package_map().Add("kortex_description", str(paths["arm_meshes"].parents[3]))
    parser.AddModels(str(paths["ros2_urdf"]))
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    joints = {j.name(): j for j in (plant.get_joint(i) for i in plant.GetJointIndices())}
    mimic = {"right_finger_bottom_joint": (1.0, 0.0), "left_finger_bottom_joint": (1.0, 0.0),
             "right_finger_tip_joint": (-0.676, 0.149), "left_finger_tip_joint": (-0.676, 0.149)}
    base = plant.GetFrameByName("gripper_base_link")
    meshes = {s: trimesh.load(paths["gripper_meshes"] / f"{s}_finger_dist_link.STL") for s in ("left", "right")}

    def gap(q: float) -> tuple[float, float]:
        qs = np.zeros(plant.num_positions())
        for name, (mult, off) in mimic.items():
            qs[joints[name].position_start()] = mult * q + off
        plant.SetPositions(ctx, qs)
        inner = {}
        for side, inward in (("left", -1.0), ("right", 1.0)):
            X = plant.CalcRelativeTransform(ctx, base, plant.GetFrameByName(f"{side}_finger_dist_link")).GetAsMatrix4()
            v = meshes[side].vertices @ X[:3, :3].T + X[:3, 3]
            n = meshes[side].vertex_normals @ X[:3, :3].T
            pad = v[n[:, 1] * inward > 0.5]
            inner[side] = pad[np.argmin(pad[:, 1])] if side == "left" else pad[np.argmax(pad[:, 1])]
        return float(inner["left"][1] - inner["right"][1]), float((inner["left"][2] + inner["right"][2]) / 2)

    open_gap, open_z = gap(0.0)
    closed_gap, _ = gap(0.85)
    # The vendor model lets the fingertips pass through each other before 0.85:
    # find the bottom-joint angle where the pads touch (gap 0) by bisection.
    lo, hi = 0.0, 0.85
    for _ in range(40):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if gap(mid)[0] > 0 else (lo, mid)
    dwidth_dq = open_gap / lo
    obb = meshes["right"].bounding_box_oriented.primitive.extents
    return {"open_gap": open_gap, "open_contact_z": open_z, "gap_at_0.85": closed_gap, "q_touch": lo,
            "mean_dwidth_dq": dwidth_dq, "dist_extents": tuple(float(e) for e in sorted(obb))}


# ---------------------------------------------------------------- SDF emission
def _f(x: float) -> str:
    return f"{x:.9g}"


def _pose(xyz, rpy=(0.0, 0.0, 0.0), relative_to: str | None = None) -> str:
    rel = f' relative_to="{relative_to}"' if relative_to else ""
    return f"<pose{rel}>{' '.join(map(str, xyz))} {' '.join(map(str, rpy))}</pose>"


def _rpy(R: np.ndarray) -> tuple[float, float, float]:
    from pydrake.math import RollPitchYaw, RotationMatrix

    rpy = RollPitchYaw(RotationMatrix(np.linalg.qr(R)[0] * np.sign(np.linalg.det(R)))).vector()
    return tuple(float(_f(a)) for a in rpy)


def _geometry(prim: Primitive) -> str:
    if prim.kind == "box":
        return f"<box><size>{' '.join(_f(s) for s in prim.size)}</size></box>"
    return f"<cylinder><radius>{_f(prim.size[0])}</radius><length>{_f(prim.size[1])}</length></cylinder>"


def _shapes(link: str, prims: list[Primitive], colour: str) -> str:
    out = []
    for i, p in enumerate(prims):
        pose = _pose(tuple(float(_f(c)) for c in p.p_LP), _rpy(p.R_LP))
        geo = _geometry(p)
        out.append(f'      <collision name="{link}_collision_{i}">{pose}<geometry>{geo}</geometry></collision>')
        out.append(f'      <visual name="{link}_visual_{i}">{pose}<geometry>{geo}</geometry>'
                   f"<material><diffuse>{colour}</diffuse></material></visual>")
    return "\n".join(out)


def _inertial(link: ET.Element) -> str:
    inertial = link.find("inertial")
    xyz = inertial.find("origin").get("xyz").split()
    mass = inertial.find("mass").get("value")
    I = inertial.find("inertia").attrib
    terms = "".join(f"<{k}>{I[k]}</{k}>" for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"))
    return f"      <inertial><pose>{' '.join(xyz)} 0 0 0</pose><mass>{mass}</mass><inertia>{terms}</inertia></inertial>"


def _hull_ratio(points: np.ndarray, prims: list[Primitive]) -> float:
    return sum(p.volume for p in prims) / ConvexHull(points).volume


def build_sdf(root: pathlib.Path) -> tuple[str, list[str]]:
    """The SDF text and the fit report lines."""
    paths = vendor_paths(root)
    urdf = ET.parse(paths["ros2_urdf"]).getroot()
    links = {l.get("name"): l for l in urdf.iter("link")}
    joints = {j.get("name"): j for j in urdf.iter("joint")}
    limits = tighter_limits(paths["ros1_xacro"], paths["ros2_urdf"])
    report = []

    fits = {}
    for name in ARM_LINKS + ["gripper_base_link"]:
        folder = paths["gripper_meshes"] if name.startswith("gripper") else paths["arm_meshes"]
        points = np.asarray(trimesh.load(folder / f"{name}.STL").vertices)
        fits[name] = fit_primitives(points)
        kinds = "+".join(p.kind for p in fits[name])
        report.append(f"{name}: {kinds}, volume / convex hull = {_hull_ratio(points, fits[name]):.2f}")
    g = measure_gripper(paths)
    half_open = g["open_gap"] / 2
    depth, width, thick = g["dist_extents"][2], g["dist_extents"][1], g["dist_extents"][0]
    pad_z = 0.130  # grasp centre on the vendor tool_frame (dummy_link + 0.130 z)
    stem_bottom = 0.0776  # top of the vendor gripper_base_link mesh (its bounds: z up to 0.0776)
    finger_velocity = g["mean_dwidth_dq"] / 2 * float(joints["right_finger_bottom_joint"].find("limit").get("velocity"))
    report.append(
        f"gripper: pad opening {g['open_gap'] * 1e3:.2f} mm at bottom joint 0, pads touch at "
        f"{g['q_touch']:.3f} rad, gap at 0.85 rad {g['gap_at_0.85'] * 1e3:.2f} mm (interpenetrating); "
        f"distal link extents {[round(e * 1e3, 2) for e in g['dist_extents']]} mm; "
        f"open-contact height\n         {g['open_contact_z'] * 1e3:.1f} mm above gripper_base_link"
    )

    out = ['<?xml version="1.0"?>',
           "<!-- GENERATED by tools/fit_kinova_collision.py from the Kinova ros_kortex / ros2_kortex",
           "     description (BSD-3, see ../shared/data/kinova_gen3_lite/SOURCE.txt). Do not edit by hand:",
           "     change the script and re-run it. No vendor file or mesh is copied here.",
           "",
           "     Kinematics, inertials, velocity and effort limits: ROS2 kortex_description/robots/gen3_lite.urdf",
           "     (the ROS1 xacro agrees on all of them). Position limits: the tighter of ROS1",
           "     gen3_lite_macro.xacro and the ROS2 urdf per joint and side (source named at each joint).",
           "     The old standalone GEN3-LITE.urdf is ignored: its link layout (BASE, SHOULDER, ... / J0..J5) differs.",
           "     Collision = visual = boxes / cylinders fitted around every vertex of the vendor STL of each link:",
           *[f"       {line}" for line in report[:-1]],
           "",
           "     Gripper (Gen3 Lite 2F) as a PARALLEL JAW: the vendor gripper is a 4-bar-like linkage",
           "     (right_finger_bottom_joint in [0, 0.85] rad drives the other three joints by <mimic>).",
           "     Measured on the vendor distal-link STLs with the vendor kinematics:",
           *[f"       {line}" for line in report[-1].splitlines()],
           "     Here: left_finger_joint and right_finger_joint are prismatic along +y / -y of",
           "     gripper_base_link, each at width / 2 (0 = pads touching, vendor bottom joint ~"
           f"{g['q_touch']:.2f} rad; {_f(half_open)} = fully open, vendor bottom joint 0).",
           f"     Pads: boxes {_f(width)} (x) x {_f(thick)} (y, thickness) x {_f(depth)} (z, along approach) m, the",
           "     vendor distal link's bounding-box size, centred on tool_frame's height (z 0.130 above",
           "     dummy_link): the grasp centre of the pads is tool_frame. The finger's stem (a box from the",
           "     gripper base top up to the pad, recessed 5 mm from the pad face) stands for the proximal link.",
           "     Not modelled: the fingers' inward swing while closing (the vendor pads travel ~40 mm along z),",
           "     and the proximal links' outward bulge when open. Finger mass = vendor proximal + distal",
           "     link masses, inertia of a solid pad box (a simplification, not a vendor fact).",
           f"     Finger velocity limit {_f(finger_velocity)} m/s = vendor 0.6 rad/s x mean d(width/2)/dq;",
           "     finger effort 20 N is a CHOSEN value (the vendor 50 N.m on a linkage joint does not map).",
           "-->",
           '<sdf version="1.9">',
           '  <model name="kinova_gen3_lite">']
    parent = None
    chain = ARM_LINKS + ["gripper_base_link"]
    for i, name in enumerate(chain):
        if i == 0:
            pose = _pose((0, 0, 0))
        else:
            jname = ARM_JOINTS[i - 1]
            o = joints[jname].find("origin")
            pose = _pose(o.get("xyz").split(), o.get("rpy").split(), relative_to=parent)
        colour = GRIPPER_COLOUR if name.startswith("gripper") else LINK_COLOUR
        out += [f'    <link name="{name}">', f"      {pose}", _inertial(links[name]), _shapes(name, fits[name], colour), "    </link>"]
        if i > 0:
            j = joints[ARM_JOINTS[i - 1]]
            lim = j.find("limit")
            lower, lsrc, upper, usrc = limits[ARM_JOINTS[i - 1]]
            out += [f'    <joint name="{ARM_JOINTS[i - 1]}" type="revolute">',
                    f"      <parent>{parent}</parent><child>{name}</child>",
                    f"      <axis><xyz>{j.find('axis').get('xyz')}</xyz>",
                    f"        <!-- lower {lower} from {lsrc}, upper {upper} from {usrc}; effort, velocity: ROS2 urdf -->",
                    f"        <limit><lower>{lower}</lower><upper>{upper}</upper>"
                    f"<effort>{lim.get('effort')}</effort><velocity>{lim.get('velocity')}</velocity></limit>",
                    "      </axis>", "    </joint>"]
        parent = name
    tool = joints["tool_frame_joint"].find("origin")
    out += ["    <!-- vendor end_effector_link, dummy_link and gripper_base_link coincide (identity fixed joints) -->",
            '    <frame name="end_effector_link" attached_to="gripper_base_link"><pose relative_to="gripper_base_link">0 0 0 0 0 0</pose></frame>',
            '    <frame name="dummy_link" attached_to="end_effector_link"><pose relative_to="end_effector_link">0 0 0 0 0 0</pose></frame>',
            f'    <frame name="tool_frame" attached_to="dummy_link">{_pose(tool.get("xyz").split(), tool.get("rpy").split(), "dummy_link")}</frame>']
    prox, dist = (float(links[f"right_finger_{k}_link"].find("inertial/mass").get("value")) for k in ("prox", "dist"))
    mass = prox + dist
    for side, sign in (("left", 1.0), ("right", -1.0)):
        pad_c = (0.0, sign * thick / 2, pad_z)
        stem_len = pad_z - depth / 2 - stem_bottom
        stem_c = (0.0, sign * (0.005 + (thick - 0.005) / 2), stem_bottom + stem_len / 2)
        ixx = mass / 12 * (thick**2 + depth**2)
        iyy = mass / 12 * (width**2 + depth**2)
        izz = mass / 12 * (width**2 + thick**2)
        shapes = []
        for part, c, size in (("pad", pad_c, (width, thick, depth)), ("stem", stem_c, (width, thick - 0.005, stem_len))):
            pose = _pose(tuple(float(_f(v)) for v in c))
            geo = f"<box><size>{' '.join(_f(s) for s in size)}</size></box>"
            shapes.append(f'      <collision name="{side}_finger_{part}">{pose}<geometry>{geo}</geometry></collision>')
            shapes.append(f'      <visual name="{side}_finger_{part}_visual">{pose}<geometry>{geo}</geometry>'
                          f"<material><diffuse>{GRIPPER_COLOUR}</diffuse></material></visual>")
        out += [f'    <link name="{side}_finger_link">',
                '      <pose relative_to="gripper_base_link">0 0 0 0 0 0</pose>',
                f"      <inertial><pose>{' '.join(_f(v) for v in pad_c)} 0 0 0</pose><mass>{_f(mass)}</mass>"
                f"<inertia><ixx>{_f(ixx)}</ixx><ixy>0</ixy><ixz>0</ixz><iyy>{_f(iyy)}</iyy><iyz>0</iyz><izz>{_f(izz)}</izz></inertia></inertial>",
                *shapes, "    </link>",
                f'    <joint name="{side}_finger_joint" type="prismatic">',
                f"      <parent>gripper_base_link</parent><child>{side}_finger_link</child>",
                f"      <axis><xyz>0 {int(sign)} 0</xyz>",
                f"        <limit><lower>0</lower><upper>{_f(half_open)}</upper><effort>20</effort><velocity>{_f(finger_velocity)}</velocity></limit>",
                "      </axis>", "    </joint>"]
    out += ["  </model>", "</sdf>", ""]
    return "\n".join(out), report


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, default=models_dir() / "kinova_gen3_lite" / "gen3_lite_2f.sdf")
    args = ap.parse_args()
    root = data_dir() / "kinova_gen3_lite"
    if not root.is_dir():
        raise SystemExit(f"vendor description not found at {root} (set DRAKE_TWIN_DATA)")
    text, report = build_sdf(root)
    args.out.write_text(text)
    for line in report:
        log.info(line)
    log.info("wrote %s", args.out)


if __name__ == "__main__":
    main()
