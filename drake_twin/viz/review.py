"""Review a run folder (``drake_twin.planning.plan`` output) in Meshcat.

Reads, relative to ``RUN``:

- ``plan.json`` (required): the chosen plan, animated (:func:`~drake_twin.viz.recording.record_plan`);
- ``twins/twins.json`` (required): the planner's twin table, stored as
  ``{"key", "data": {name: {"role", "sdf", "X_WO", ...}}}`` (``role: manipulated``
  marks the held / grasped object; ``sdf`` absolute or relative to ``twins/``);
- ``candidates.json`` (optional): ``{"key", "data": {"phase": "place", "candidates":
  [{"index", "X_WO", "label" (fractional success or null), "probability"?,
  "X_WO_final"?}, ...]}}``; a grasp phase's file has no poses and draws nothing;
- ``config.yaml`` (optional): ``robot`` (default: the plan's robot);
- ``inputs.json`` (optional): ``episode``, the Episode folder whose base view gives
  the observed cloud and whose robot state gives the robot base and start (skipped
  with a warning when the folder is gone).

The robot base ``X_WB`` comes from ``plan.metadata["X_WB"]`` when the planner wrote
it, else from the Episode's robot state (``X_WG`` and ``q`` by forward kinematics,
as the planner does), else the world origin.
"""

from __future__ import annotations

import json
import logging
import pathlib

import numpy as np
import yaml

from drake_twin.geometry import invert, pose_from_dict
from drake_twin.plan import Plan, load_plan
from drake_twin.viz.recording import record_plan
from drake_twin.viz.scene import CandidateView, ReviewScene, TwinView, VizError, build_review_scene

log = logging.getLogger(__name__)

__all__ = ["REVIEW_HTML", "review", "write_review_html", "load_twin_views", "load_candidate_views"]

REVIEW_HTML = "review.html"


def _read_json(path: pathlib.Path, what: str, *, required: bool = True):
    if not path.is_file():
        if required:
            raise VizError(f"run folder '{path.parent}': {what} '{path.name}' does not exist")
        return None
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise VizError(f"{path}: not valid JSON ({exc})") from None
    if isinstance(data, dict) and set(data) == {"key", "data"}:  # RunFolder.store envelope
        data = data["data"]
    return data


def load_twin_views(run_dir: str | pathlib.Path) -> list[TwinView]:
    """The twins of ``RUN/twins/twins.json`` as :class:`TwinView` s."""
    twins_dir = pathlib.Path(run_dir) / "twins"
    data = _read_json(twins_dir / "twins.json", "twin table")
    if not isinstance(data, dict) or not data or not all(isinstance(v, dict) for v in data.values()):
        raise VizError(f"{twins_dir / 'twins.json'}: expected {{name: {{role, sdf, X_WO}}}} for at least one twin")
    views = []
    for name, tw in data.items():
        missing = [k for k in ("sdf", "X_WO") if k not in tw]
        if missing:
            raise VizError(f"{twins_dir / 'twins.json'}: twin {name!r} lacks {missing}")
        sdf = pathlib.Path(tw["sdf"])
        if not sdf.is_absolute():
            sdf = twins_dir / sdf
        if not sdf.is_file() and (twins_dir / sdf.name).is_file():  # the run folder was moved
            sdf = twins_dir / sdf.name
        try:
            X_WO = pose_from_dict(tw["X_WO"], where=f"twin {name!r}: X_WO")
        except VizError:
            raise
        except Exception as exc:
            raise VizError(str(exc)) from None
        views.append(TwinView(name, sdf, X_WO, manipulated=tw.get("role") == "manipulated"))
    return views


def load_candidate_views(run_dir: str | pathlib.Path) -> list[CandidateView]:
    """The placement candidates of ``RUN/candidates.json`` (empty when absent or a grasp phase)."""
    path = pathlib.Path(run_dir) / "candidates.json"
    data = _read_json(path, "candidates file", required=False)
    if data is None or not isinstance(data, dict) or data.get("phase") == "grasp":
        return []
    rows = data.get("candidates")
    if not isinstance(rows, list):
        raise VizError(f"{path}: expected a 'candidates' list")
    views = []
    for k, r in enumerate(rows):
        try:
            outcome = r.get("X_WO_final")
            views.append(CandidateView(
                index=int(r.get("index", k)), X_WO=pose_from_dict(r["X_WO"], where=f"{path}: candidates[{k}].X_WO"),
                probability=None if r.get("probability") is None else float(r["probability"]),
                label=r.get("label"),
                X_WO_outcome=None if outcome is None else pose_from_dict(outcome, where=f"{path}: candidates[{k}].X_WO_final")))
        except VizError:
            raise
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise VizError(f"{path}: candidates[{k}] is malformed ({type(exc).__name__}: {exc})") from None
        except Exception as exc:  # pose errors from geometry
            raise VizError(str(exc)) from None
    return views


def _episode(run_dir: pathlib.Path):
    inputs = _read_json(run_dir / "inputs.json", "inputs file", required=False) or {}
    folder = inputs.get("episode")
    if not folder:
        return None
    try:
        from drake_twin.episode import load_episode

        return load_episode(folder)
    except Exception as exc:  # a moved or deleted Episode: review without the cloud
        log.warning("review: Episode '%s' cannot be read (%s); no observed cloud", folder, exc)
        return None


def _robot_start(robot_config, episode, plan: Plan):
    """(X_WB, q_arm, gripper width) of the robot at the plan's start."""
    q_start = None
    names = list(plan.trajectory.joint_names)
    if all(j in names for j in robot_config.arm_joints):
        q_start = plan.trajectory.positions[0][[names.index(j) for j in robot_config.arm_joints]]
    state = episode.robot_state if episode is not None else None
    width = state.gripper_width if state is not None else None
    if "X_WB" in plan.metadata:
        return pose_from_dict(plan.metadata["X_WB"], where="plan.json metadata.X_WB"), q_start, width
    if state is None or state.X_WG is None or not all(j in state.q for j in robot_config.arm_joints):
        return np.eye(4), q_start, width
    from pydrake.multibody.plant import MultibodyPlant

    from drake_twin.sim.robot import add_robot

    plant = MultibodyPlant(0.0)
    handles = add_robot(plant, robot_config)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    q = plant.GetPositions(ctx)
    q[handles.arm_position_indices(plant)] = [state.q[j] for j in robot_config.arm_joints]
    plant.SetPositions(ctx, q)
    X_BG = plant.CalcRelativeTransform(ctx, handles.base_frame, handles.tool_frame).GetAsMatrix4()
    return np.asarray(state.X_WG) @ invert(X_BG), q_start, width


def review(run_dir: str | pathlib.Path, *, meshcat=None, html: str | pathlib.Path | None = None,
           voxel_size: float = 0.004) -> ReviewScene:
    """Draw run folder ``run_dir`` into ``meshcat`` (a new ``Meshcat()`` when None) and
    animate its plan; write the static page to ``html`` when given. ``voxel_size`` m:
    the observed cloud is downsampled to it (keeps the page small)."""
    run_dir = pathlib.Path(run_dir)
    if not run_dir.is_dir():
        raise VizError(f"run folder '{run_dir}' does not exist")
    if not (run_dir / "plan.json").is_file():
        present = sorted(p.name for p in run_dir.iterdir())
        raise VizError(f"'{run_dir}' is not a run folder: it has no plan.json (it holds {present or 'nothing'})")
    plan = load_plan(run_dir / "plan.json")
    twins = load_twin_views(run_dir)
    candidates = load_candidate_views(run_dir)
    config = {}
    if (run_dir / "config.yaml").is_file():
        config = yaml.safe_load((run_dir / "config.yaml").read_text()) or {}
    from drake_twin.sim.robot import load_robot_config

    robot_config = load_robot_config(config.get("robot", plan.robot))
    episode = _episode(run_dir)
    p_W = rgb = None
    if episode is not None:
        from drake_twin.perception.cloud import world_cloud

        cloud = world_cloud(episode.view, voxel_size=voxel_size)
        p_W, rgb = cloud.p_W, cloud.rgb
    X_WB, q_start, width = _robot_start(robot_config, episode, plan)
    if meshcat is None:
        from pydrake.geometry import Meshcat

        meshcat = Meshcat()
    target = plan.place.X_WO[:3, 3] if plan.place is not None else None
    scene = build_review_scene(meshcat, twins, robot=robot_config, X_WB=X_WB, q_arm=q_start, gripper_width=width,
                               p_W=p_W, rgb=rgb, candidates=candidates, camera_target=target)
    record_plan(scene, plan, initial_gripper_width=width)
    log.info("review: %d twins, %d candidates, %.1f s plan in %s", len(twins), len(candidates),
             scene.recording_duration, meshcat.web_url())
    if html is not None:
        scene.write_html(html)
    return scene


def write_review_html(run_dir: str | pathlib.Path, out_html: str | pathlib.Path | None = None) -> pathlib.Path:
    """Write the review page of ``run_dir`` (default ``RUN/review.html``); returns its path."""
    out = pathlib.Path(run_dir) / REVIEW_HTML if out_html is None else pathlib.Path(out_html)
    review(run_dir, html=out)
    return out
