"""The two phases of :func:`drake_twin.planning.planner.plan` (see its docstring)."""

from __future__ import annotations

import logging
import time

import numpy as np

from drake_twin.config import to_dict
from drake_twin.errors import DrakeTwinError, PlanningError
from drake_twin.geometry import invert, pose_from_dict, pose_to_dict, transform_points
from drake_twin.plan import Alternative, GraspTarget, GripperCommand, JointTrajectory, PlaceTarget, Plan
from drake_twin.planning.observe import Observed, TaskObject, observe_grasp_phase, observe_place_phase
from drake_twin.planning.trajectory import SceneChecker, Segment, backed_off, lifted, solve_waypoints, via_sequences

log = logging.getLogger(__name__)
progress_log = logging.getLogger("drake_twin.planning.progress")


def _library_match(words) -> str | None:
    from drake_twin.objects import list_objects

    names = set(list_objects())
    for start in range(len(words)):
        name = "_".join(words[start:])
        if name in names:
            return name
    return None


def _poses(data):
    return np.array([pose_from_dict(d) for d in data]) if data else np.zeros((0, 4, 4))


class _Phase:
    def __init__(self, episode, config, run, key, *, vlm=None, prior=None):
        self.episode, self.config, self.folder, self.key, self.vlm = episode, config, run, key, vlm
        self.prior = prior  # a drake_twin.planning.prior.GraspPrior (place phase only) or None
        self.timings: dict[str, float] = {}
        from drake_twin.sim.robot import load_robot_config

        self.robot_config = load_robot_config(config.robot)

    def rng(self, stream: int) -> np.random.Generator:
        return np.random.default_rng([self.config.random_seed, stream])

    def progress(self, stage: str, done: int, total: int) -> None:
        """``stage done/total`` on ``drake_twin.planning.progress``, about every tenth."""
        if total > 0 and (done == total or done % max(1, total // 10) == 0):
            progress_log.info("%s %d/%d", stage, done, total)

    # -- perception -----------------------------------------------------------------------
    def observe(self, place: bool) -> Observed:
        from drake_twin.perception.taskspec import TaskSpec

        t = time.perf_counter()
        key = self.key + ":perception"
        cached = self.folder.cached("perception.json", key)
        if cached is not None and (self.folder / "perception.npz").is_file():
            masks = np.load(self.folder / "perception.npz")
            objects = [TaskObject(o["key"], o["role"], o["label"], masks[o["key"]], tuple(o["words"]),
                                  o.get("support_height")) for o in cached["objects"]]
            grasps = None
            if cached["grasps"]:
                grasps = {"X_WG": masks["grasp_X_WG"], "width": masks["grasp_width"], "score": masks["grasp_score"]}
            obs = Observed(TaskSpec.from_dict(cached["taskspec"]), objects, cached["table_height"], grasps)
            log.info("perception: reused from the run folder")
        else:
            fn = observe_place_phase if place else observe_grasp_phase
            obs = fn(self.episode, self.config.perception, self.rng(1), robot_mask_fn=self.robot_mask(),
                     obstacles=self.config.obstacles)
            arrays = {o.key: o.mask for o in obs.objects}
            if obs.grasps is not None:
                arrays.update(grasp_X_WG=obs.grasps["X_WG"], grasp_width=obs.grasps["width"],
                              grasp_score=obs.grasps["score"])
            np.savez_compressed(self.folder / "perception.npz", **arrays)
            self.folder.store("perception.json", key, {
                "taskspec": obs.spec.to_dict(), "table_height": obs.table_height, "grasps": obs.grasps is not None,
                "objects": [{"key": o.key, "role": o.role, "label": o.label, "words": list(o.words),
                             "pixels": int(o.mask.sum()), "support_height": o.support_height} for o in obs.objects]})
        self.folder.write_json("taskspec.json", obs.spec.to_dict())
        self.timings["perception_s"] = time.perf_counter() - t
        return obs

    def robot_mask(self):
        """The robot's base column, wrist and fingers in the view (``p_W -> bool``), kept out of the
        segments; None without a robot state (nothing known of where the robot is)."""
        return episode_robot_mask(self.episode, self.robot_config)

    # -- twins ----------------------------------------------------------------------------
    def twins(self, obs: Observed, held: bool) -> dict[str, dict]:
        import dataclasses

        from drake_twin.twin.builder import build_twin
        from drake_twin.twin.mesh_source import MeshSourceConfig

        t = time.perf_counter()
        key = self.key + ":twins"
        cached = self.folder.cached("twins/twins.json", key)
        if cached is None:
            cached = {}
            for i, o in enumerate(obs.objects):
                match = _library_match(o.words)
                container = False
                if match is not None:
                    from drake_twin.objects import get_object

                    container = get_object(match).is_container
                kind = "fit" if o.role == "obstacle" else self.config.mesh_source
                if kind == "auto":
                    kind = "library" if (match is not None and container) else "fit"
                if kind == "library" and match is None:
                    kind = "fit"
                    log.warning("twin %s: label %r matches no library object; using the fitted mesh", o.key, o.label)
                source = dataclasses.replace(self.config.twin.mesh_source, kind=kind,
                                             library={**self.config.twin.mesh_source.library, o.label: match or ""})
                cfg = dataclasses.replace(self.config.twin, mesh_source=source)
                state = self.episode.robot_state if (held and o.role == "manipulated") else None
                try:
                    twin = build_twin(self.episode.view, o.mask, o.label, cfg, rng=self.rng(10 + i),
                                      out_dir=self.folder / "twins", name=o.key,
                                      table_height=obs.table_height if o.support_height is None else o.support_height,
                                      robot_state=state)
                except DrakeTwinError as exc:
                    if o.role != "obstacle":
                        raise
                    log.warning("obstacle %s: no twin (%s); left out of the planning scene", o.key, exc)
                    continue
                axis = None
                if twin.source == "library":
                    from drake_twin.objects import get_object

                    a = get_object(twin.kind).opening_axis_O
                    axis = None if a is None else [float(v) for v in a]
                cached[o.key] = {"role": o.role, "label": o.label, "sdf": str(twin.sdf_path),
                                 "mesh": str(twin.mesh_path), "X_WO": pose_to_dict(twin.X_WO),
                                 "X_GO": None if twin.X_GO is None else pose_to_dict(twin.X_GO),
                                 "source": twin.source, "kind": twin.kind, "mass": twin.mass,
                                 "material": twin.material, "opening_axis_O": axis, "from": "rebuilt"}
                if o.role == "target" and axis is not None and obs.spec.relation == "in":
                    self._stand_opening_up(cached[o.key], o, obs, 10 + i)
                log.info("twin %s (%r): %s mesh (%s), %s, %.3f kg", o.key, o.label, twin.source, twin.kind,
                         twin.material, twin.mass)
            self.folder.store("twins/twins.json", key, cached)
        else:
            log.info("twins: reused from the run folder (%s)", ", ".join(f"{k}: {v['source']}" for k, v in cached.items()))
        self.timings["twins_s"] = time.perf_counter() - t
        return cached

    def _stand_opening_up(self, tw: dict, o, obs: Observed, stream: int) -> None:
        """An ``in`` target aligned with its opening more than 60 degrees off vertical
        is turned opening-up on its support (:mod:`.upright`)."""
        from drake_twin.perception import world_cloud
        from drake_twin.planning.upright import opening_up, turn_upright

        X_WO = pose_from_dict(tw["X_WO"])
        if opening_up(X_WO, tw["opening_axis_O"]) >= 0.5:
            return
        support = obs.table_height if o.support_height is None else o.support_height
        p_W = world_cloud(self.episode.view, o.mask, with_colors=False).p_W
        p_W = p_W[p_W[:, 2] - support > self.config.twin.table_clearance]
        import trimesh

        mesh = trimesh.load(tw["mesh"], force="mesh")
        p_O = np.concatenate([mesh.vertices, trimesh.sample.sample_surface(mesh, 3000, seed=stream)[0]])
        X_up, info = turn_upright(p_O, X_WO, tw["opening_axis_O"], p_W, support, rng=self.rng(stream + 50))
        log.warning("twin %s: container aligned opening-down (up %.2f) for an 'in' task; turned opening-up (%.2f)",
                    o.key, info["up_before"], info["up_after"])
        tw.update(X_WO=pose_to_dict(X_up), upright=info)

    def vertices(self, twin: dict) -> np.ndarray:
        import trimesh

        return np.asarray(trimesh.load(twin["mesh"], force="mesh").vertices)

    # -- scene ----------------------------------------------------------------------------
    def robot_base(self) -> np.ndarray:
        """X_WB from the robot state (X_WG and q by forward kinematics); identity without one."""
        return episode_robot_base(self.episode, self.robot_config)

    def q_current(self) -> np.ndarray:
        return episode_arm_positions(self.episode, self.robot_config)

    def scene(self, twins: dict, obs: Observed):
        from drake_twin.sim.scene import RobotSpec, SceneSpec, TableSpec, TwinSpec, build_scene

        t = time.perf_counter()
        specs = tuple(TwinSpec(n, tw["sdf"], pose_from_dict(tw["X_WO"]), manipulated=tw["role"] == "manipulated",
                               fixed=tw["role"] == "obstacle" or (self.config.weld_targets and tw["role"] != "manipulated"))
                      for n, tw in twins.items())
        spec = SceneSpec(specs, TableSpec(height=obs.table_height), RobotSpec(self.config.robot, self.robot_base()),
                         self.config.sim)
        scene = build_scene(spec)
        self.timings["scene_s"] = time.perf_counter() - t
        return scene

    def ik_config(self):
        from drake_twin.sim.ik import IKConfig

        return IKConfig(min_distance=0.0)

    def trajectory(self, q_path: list[np.ndarray], dwell_after: int, checker) -> tuple[JointTrajectory, float]:
        """Times for ``q_path`` with a gripper dwell after index ``dwell_after``; returns
        the trajectory and the time of the gripper command."""
        cfg = self.config.trajectory
        v = np.where(np.isfinite(checker.v_max) & (checker.v_max > 0), checker.v_max, 1.0) * cfg.speed_fraction
        times, t = [0.0], 0.0
        q_out = [q_path[0]]
        t_cmd = 0.0
        for k in range(1, len(q_path)):
            t += max(cfg.min_segment_time, float(np.max(np.abs(q_path[k] - q_path[k - 1]) / v)))
            times.append(t)
            q_out.append(q_path[k])
            if k == dwell_after:
                t_cmd = t
                t += cfg.gripper_time
                times.append(t)
                q_out.append(q_path[k])
        return JointTrajectory(tuple(self.robot_config.arm_joints), np.array(times), np.array(q_out)), t_cmd


class GraspPhase(_Phase):
    def run(self) -> Plan:
        obs = self.observe(place=False)
        twins = self.twins(obs, held=False)
        manip = next(n for n, tw in twins.items() if tw["role"] == "manipulated")
        scene = self.scene(twins, obs)
        t = time.perf_counter()
        cfg, tcfg = self.robot_config, self.config.trajectory
        checker = SceneChecker(scene, penetration_tolerance=tcfg.penetration_tolerance)
        pad = cfg.pad
        c_T, a_T = np.asarray(pad.closing_axis_in_tool, float), np.asarray(pad.approach_axis_in_tool, float)
        M_T = np.column_stack([c_T, a_T, np.cross(c_T, a_T)])
        M_P = np.column_stack([[0.0, 1, 0], [0.0, 0, 1], [1.0, 0, 0]])  # perception G: +y closing, +z approach
        R_PT = M_P @ M_T.T
        flip = np.diag([-1.0, -1.0, 1.0])  # the same parallel-jaw grasp turned by pi about the approach axis
        X_WO_manip = pose_from_dict(twins[manip]["X_WO"])
        q0 = self.q_current()
        steps = tcfg.cartesian_steps
        feasible, rejected = [], {}
        grasps = obs.grasps
        tried = min(self.config.max_grasps, len(grasps["X_WG"]))
        for i in range(tried):
            self.progress("grasps", i + 1, tried)
            for variant in (np.eye(3), flip):
                X_WT = grasps["X_WG"][i].copy()
                X_WT[:3, :3] = X_WT[:3, :3] @ R_PT @ variant
                approach = [backed_off(X_WT, tcfg.approach_distance * (1 - k / steps), a_T) for k in range(steps + 1)]
                lift = [lifted(X_WT, tcfg.lift * k / steps) for k in range(1, steps + 1)]
                qs = solve_waypoints(scene, approach + lift, q0, ik_config=self.ik_config(), rng=self.rng(100 + i))
                if qs is None:
                    rejected[f"{i}"] = "IK"
                    continue
                width = float(grasps["width"][i])
                X_GO = invert(X_WT) @ X_WO_manip
                segments = [Segment(np.vstack([q0, qs[0]]), label="to pre-grasp"),
                            Segment(qs[:steps + 1], ignore=frozenset({manip}), label="approach"),
                            Segment(qs[steps:], held=(manip, X_GO), gripper_width=max(width - 0.002, 0.0),
                                    ignore=frozenset({manip}), label="lift")]
                why = next((w for w in (checker.check_segment(s, tcfg.joint_step) for s in segments) if w), None)
                if why:
                    rejected[f"{i}"] = why
                    continue
                feasible.append((i, X_WT, width, X_GO, [q0, *qs]))
                break
            if len(feasible) > self.config.top_k:
                break
        self.timings["grasp_search_s"] = time.perf_counter() - t
        self.folder.write_json("candidates.json", {"phase": "grasp", "tried": min(self.config.max_grasps, len(grasps["X_WG"])),
                                                "feasible": [f[0] for f in feasible], "rejected": rejected})
        if not feasible:
            raise PlanningError(f"no feasible grasp among the top {self.config.max_grasps} of {len(grasps['X_WG'])}: "
                                f"{dict(list(rejected.items())[:5])}")
        i, X_WT, width, X_GO, q_path = feasible[0]
        traj, t_close = self.trajectory(q_path, steps + 1, checker)
        log.info("grasp: #%d of the ranked grasps (score %.3f, width %.1f mm), %d collision checks",
                 i, grasps["score"][i], width * 1000, checker.checks)
        score = lambda k: float(np.clip(grasps["score"][k], 0.0, 1.0))  # noqa: E731 - sampler score, not calibrated
        return Plan(phase="grasp", robot=cfg.name, trajectory=traj,
                    gripper=(GripperCommand(0.0, "open", cfg.max_gripper_width), GripperCommand(t_close, "close", width)),
                    grasp=GraspTarget(manip, X_WT, width, X_GO), success_probability=None,
                    alternatives=tuple(Alternative(f[1], score(f[0])) for f in feasible[1:]),
                    metadata={"grasp_rank": int(i), "grasp_score": float(grasps["score"][i]),
                              "twins": {n: tw["source"] for n, tw in twins.items()},
                              "timings": {k: round(v, 3) for k, v in self.timings.items()}})


class PlacePhase(_Phase):
    def run(self) -> Plan:
        from drake_twin.planning.candidates import check_reachability, sample_place_candidates
        from drake_twin.planning.judges import TwinGeometry, make_judge
        from drake_twin.planning.regions import TargetGeometry, interaction_region
        from drake_twin.planning.taskmap import success_condition

        obs = self.observe(place=True)
        twins = self.twins(obs, held=True) if self.prior is None else self.prior_twins(obs)
        manip = next(n for n, tw in twins.items() if tw["role"] == "manipulated")
        targets = [n for n, tw in twins.items() if tw["role"] == "target"]
        if twins[manip]["X_GO"] is None:
            raise PlanningError(f"the held object's twin {manip!r} has no X_GO: is it in the gripper?")
        X_GO = pose_from_dict(twins[manip]["X_GO"])
        geometry = {n: TwinGeometry(self.vertices(tw), None if tw["opening_axis_O"] is None else np.asarray(tw["opening_axis_O"]))
                    for n, tw in twins.items()}
        spec = obs.spec
        condition = success_condition(spec.relation, spec.orientation, manip, targets)
        judge = make_judge(self.config.judge, condition, geometry, manip, instruction=spec.instruction, vlm=self.vlm)
        region_targets = []
        for n in targets:
            X = pose_from_dict(twins[n]["X_WO"])
            axis = geometry[n].opening_axis_O
            region_targets.append(TargetGeometry(transform_points(X, geometry[n].points_O),
                                                 None if axis is None else X[:3, :3] @ axis, n))
        region = interaction_region(spec.relation, region_targets)
        scene = self.scene(twins, obs)
        up_axis_O = None  # the asked orientation, as the held object's axis that must point up
        if spec.orientation in ("upright", "upside_down") and geometry[manip].opening_axis_O is not None:
            a = np.asarray(geometry[manip].opening_axis_O, dtype=float)
            up_axis_O = a if spec.orientation == "upright" else -a
        cands = self.candidates(scene, region, geometry[manip].points_O, X_GO, judge, up_axis_O=up_axis_O)
        return self.choose(scene, cands, twins, manip, X_GO, condition)

    def prior_twins(self, obs: Observed) -> dict[str, dict]:
        """The grasp phase's twins: targets and obstacles as they were, the held one at
        ``X_WG_now @ X_GO`` with ``X_GO`` predicted from the grasp and refined locally
        (:mod:`drake_twin.planning.prior`)."""
        import trimesh

        from drake_twin.perception import world_cloud
        from drake_twin.planning.prior import PRIOR_SOURCE, predict_X_GO, prior_X_WO, refine_held_pose
        from drake_twin.twin.builder import gripper_exclude_fn

        t = time.perf_counter()
        key = self.key + ":twins"
        cached = self.folder.cached("twins/twins.json", key)
        if cached is not None:
            log.info("twins: reused from the run folder (%s)", ", ".join(f"{k}: {v.get('from')}" for k, v in cached.items()))
            self.timings["twins_s"] = time.perf_counter() - t
            return cached
        state, prior = self.episode.robot_state, self.prior
        if state is None or state.X_WG is None:
            raise PlanningError("the place phase with a grasp-phase prior needs the Episode's robot_state X_WG")
        held = prior.plan.grasp.object
        X_GO_pred = predict_X_GO(prior.plan.grasp.X_WG, prior_X_WO(prior))
        X_WG = np.asarray(state.X_WG, float)
        twin = dict(prior.twins[held])
        mesh = trimesh.load(twin["mesh"], force="mesh")
        p_O = np.asarray(trimesh.sample.sample_surface(mesh, 3000, seed=self.rng(30))[0])
        seen = next((o for o in obs.objects if o.role == "manipulated"), None)
        p_W = np.zeros((0, 3))
        if seen is not None:
            p_W = world_cloud(self.episode.view, seen.mask, with_colors=False).p_W
            table = obs.table_height if seen.support_height is None else seen.support_height
            fingers = gripper_exclude_fn(X_WG, state.gripper_width, self.config.twin, pad=self.robot_config.pad)
            p_W = p_W[(p_W[:, 2] - table > self.config.twin.table_clearance) & ~np.asarray(fingers(p_W), bool).reshape(-1)]
        X_WO, info = refine_held_pose(p_O, p_W, X_WG @ X_GO_pred, rng=self.rng(31))
        log.info("twin %s: from the grasp-phase prior, X_GO = inv(X_WG_grasp) @ X_WO; local refinement %s (%s)",
                 held, "accepted" if info["accepted"] else "refused, prediction kept",
                 info.get("why") or f"moved {info['moved_m'] * 1000:.1f} mm / {info['turned_deg']:.1f} deg")
        twin.update(X_WO=pose_to_dict(X_WO), X_GO=pose_to_dict(invert(X_WG) @ X_WO), X_GO_predicted=pose_to_dict(X_GO_pred),
                    refinement=info, **{"from": PRIOR_SOURCE})
        twins = {held: twin}
        for name, tw in prior.twins.items():
            if name != held:
                twins[name] = {**tw, "from": PRIOR_SOURCE}
                log.info("twin %s (%s): reused from the grasp phase (%s)", name, tw["role"], prior.path)
        # a container's end-to-end flip is a tie of the aligner's hypotheses (its seen side fits
        # both): a grasp-phase target opening downwards is rebuilt from this view instead
        flipped = [n for n, tw in twins.items() if tw["role"] == "target" and tw.get("opening_axis_O") is not None
                   and (pose_from_dict(tw["X_WO"])[:3, :3] @ np.asarray(tw["opening_axis_O"]))[2] < -0.5]
        if flipped:
            rebuilt = self.twins(obs, held=True)
            for n in flipped:
                if n in rebuilt:
                    log.warning("twin %s: the grasp-phase twin opens downwards (a flipped alignment?); rebuilt", n)
                    twins[n] = rebuilt[n]
        self.folder.store("twins/twins.json", key, twins)
        self.timings["twins_s"] = time.perf_counter() - t
        return twins

    def candidates(self, scene, region, points_O, X_GO, judge, *, up_axis_O=None) -> dict:
        from drake_twin.planning._simulate import make_rollout_executor, reach_candidates, roll_out
        from drake_twin.planning.candidates import sample_place_candidates
        from drake_twin.planning.ranker import SuccessRanker

        key = self.key + ":candidates"
        cached = self.folder.cached("candidates.json", key)
        if cached is not None:
            log.info("candidates: %d reused from the run folder (no rollouts)", len(cached["candidates"]))
            return cached
        t = time.perf_counter()
        c = sample_place_candidates(region, points_O, X_GO, self.config.candidates, self.rng(2), up_axis_O=up_axis_O)
        camera_at = self.camera_at(region)  # None: the geometric judge needs no pictures
        # made before the IK: a process pool's workers build their scenes meanwhile
        with make_rollout_executor(scene, self.config.executor) as executor:
            reach_candidates(scene, c, self.q_current(), self.ik_config(), self.rng(3),
                             progress=lambda done, total: self.progress("ik", done, total))
            self.timings["ik_s"] = time.perf_counter() - t
            t = time.perf_counter()
            results = roll_out(executor, c, seed=self.config.random_seed, perturbations=self.config.perturbations,
                               judge=judge, camera_at=camera_at,
                               progress=lambda done, total: self.progress("candidates", done, total))
            rows = []
            for i in range(len(c)):
                row = {"index": i, "X_WO": pose_to_dict(c.X_WO[i]), "X_WG": pose_to_dict(c.X_WG[i]),
                       "rotation": c.rotation[i], "reachable": bool(c.reachable[i]), "label": None}
                if c.reachable[i]:
                    row["q_arm"] = c.q_arm[i].tolist()
                    res = results[i]
                    if not res.outcomes:  # a diverging contact solve (NaN poses): a failed candidate
                        row.update(label=0.0, successes=[0.0], diverged=True)
                        rows.append(row)
                        continue
                    o = res.outcomes[0]
                    row.update(label=float(res.label), successes=[float(s) for s in res.successes],
                               X_WO_final=pose_to_dict(o.X_WO[scene.manipulated]), settle_time=o.settle_time,
                               started_in_penetration=o.started_in_penetration, fallen=list(o.fallen))
                    if o.image is not None:
                        row["outcome_image"] = self.save_outcome(i, o.image)
                rows.append(row)
            self.timings["rollouts_s"] = time.perf_counter() - t
            sim = [r for r in rows if r["label"] is not None]
            log.info("candidates: %d sampled, %d reachable, %d successful rollouts (%d rollouts in %.1f s)",
                     len(rows), len(sim), sum(r["label"] > 0 for r in sim),
                     sum(len(r.outcomes) for r in results.values()), self.timings["rollouts_s"])
            if sim:
                t = time.perf_counter()
                ranker = SuccessRanker(self.config.ranker).fit(_poses([r["X_WO"] for r in sim]), [r["label"] for r in sim])
                probs = ranker.predict_proba(_poses([r["X_WO"] for r in sim]))
                for r, p in zip(sim, probs):
                    r["probability"] = float(p)
                self.timings["ranker_s"] = time.perf_counter() - t
                self.robust_check(executor, c, rows, judge)  # on the open executor: a process pool starts once
        data = {"phase": "place", "candidates": rows, "timings": {k: round(v, 3) for k, v in self.timings.items()}}
        if hasattr(judge, "disagreements"):  # BothJudge: the rollouts the two judges saw differently
            data["disagreements"] = judge.disagreements
            log.info("judges: %d disagreement(s) between the geometric and the VLM judge", len(judge.disagreements))
        self.folder.store("candidates.json", key, data)
        return data

    def robust_check(self, executor, c, rows: list[dict], judge) -> None:
        """The ``robust_top`` most probable simulated successes rolled out again under
        ``robust_perturbations`` (pose, friction and mass noise): each row gets
        ``robust`` (the mean success) and ``robust_successes``; the plan prefers the most
        robust. A stacked cube 17 mm off its support's centre settles in the nominal
        rollout and slides off in the world. Geometric judges only (a VLM judge would be
        asked K times more)."""
        import dataclasses

        from drake_twin.planning._simulate import roll_out
        from drake_twin.planning.judges import GeometricJudge

        n = self.config.robust_top
        good = sorted((r for r in rows if r["label"] is not None and r["label"] > 0),
                      key=lambda r: (-r.get("probability", r["label"]), r["index"]))[:n]
        if not good or not isinstance(judge, GeometricJudge):
            return
        t = time.perf_counter()
        sub = dataclasses.replace(c, reachable=np.isin(np.arange(len(c)), [r["index"] for r in good]))
        results = roll_out(executor, sub, seed=self.config.random_seed + 1, perturbations=self.config.robust_perturbations,
                           judge=judge, camera_at=None)
        for r in good:
            res = results[r["index"]]
            successes = [float(x) for x in (res.successes or [0.0])]
            r.update(robust=float(np.mean(successes)), robust_successes=successes)
        self.timings["robust_s"] = time.perf_counter() - t
        log.info("robustness: %d best successes x %d perturbed rollouts: %s in %.1f s", len(good),
                 self.config.robust_perturbations.count, [round(r["robust"], 2) for r in good], self.timings["robust_s"])

    def camera_at(self, region) -> tuple | None:
        """``(p_W_center, OutcomeCameraConfig)``: the outcome camera aimed at ``region``'s
        centre when the judge looks at pictures (kinds ``vlm`` / ``both``), else None
        (no rendering); the form :mod:`drake_twin.runtime.executors` takes."""
        if not self.config.judge.needs_image:
            return None
        return (np.asarray(region.centroid, dtype=float).copy(), self.config.judge.camera)

    def save_outcome(self, index: int, image: np.ndarray) -> str:
        """``outcomes/<index>.png`` in the run folder; returns its relative path."""
        from drake_twin.runtime.files import atomic_write_bytes
        from drake_twin.vlm.protocol import encode_png

        name = f"outcomes/{index}.png"
        atomic_write_bytes(self.folder / name, encode_png(image))
        return name

    def choose(self, scene, cands: dict, twins: dict, manip: str, X_GO, condition) -> Plan:
        cfg, tcfg = self.robot_config, self.config.trajectory
        rows = [r for r in cands["candidates"] if r["label"] is not None]
        if not rows:
            raise PlanningError(f"none of the {len(cands['candidates'])} placement candidates is reachable by the arm")
        good = [r for r in rows if r["label"] > 0]
        if not good:
            raise PlanningError(f"no placement candidate succeeded in simulation ({len(rows)} reachable ones rolled out, "
                                f"condition {condition})")
        good.sort(key=lambda r: (-r.get("robust", -1.0), -r.get("probability", r["label"]), -r["label"], r["index"]))
        t = time.perf_counter()
        checker = SceneChecker(scene, penetration_tolerance=tcfg.penetration_tolerance)
        q0 = self.q_current()
        steps = tcfg.cartesian_steps
        a_T = np.asarray(cfg.pad.approach_axis_in_tool, float)
        chosen, rejected = None, {}
        for r in good:
            checker.set_state(q0, self._width(), (manip, X_GO))  # rollouts leave the context anywhere
            X_WG, X_WO = pose_from_dict(r["X_WG"]), pose_from_dict(r["X_WO"])
            qs = self._descent_retreat(scene, X_WG, np.asarray(r["q_arm"]), a_T, r["index"])
            if qs is None:
                rejected[r["index"]] = "IK"
                continue
            checker.set_twin_pose(manip, X_WO)
            held = (manip, X_GO)
            segments = [Segment(qs[:steps + 1], held=held, gripper_width=self._width(), label="descent"),
                        Segment(qs[steps:], ignore=frozenset({manip}), label="retreat")]
            why = next((w for w in (checker.check_segment(s, tcfg.joint_step) for s in segments) if w), None)
            vias = None
            if why is None:
                vias, why = self._transfer(scene, checker, q0, qs[0], held, r["index"])
            if why:
                rejected[r["index"]] = why
                continue
            chosen = (r, X_WG, X_WO, [q0, *vias, *qs])
            break
        self.timings["trajectory_s"] = time.perf_counter() - t
        if chosen is None:
            raise PlanningError(f"no collision-free trajectory for any of the {len(good)} successful candidates: "
                                f"{dict(list(rejected.items())[:5])}")
        r, X_WG, X_WO, q_path = chosen
        traj, t_open = self.trajectory(q_path, len(q_path) - steps - 1, checker)
        log.info("place: candidate #%d (%s, label %.2f, P %.3f); %d rejected for the trajectory",
                 r["index"], r["rotation"], r["label"], r.get("probability", float("nan")), len(rejected))
        alts = [a for a in good if a is not r][: self.config.top_k]
        return Plan(phase="place", robot=cfg.name, trajectory=traj,
                    gripper=(GripperCommand(t_open, "open", cfg.max_gripper_width),),
                    place=PlaceTarget(manip, X_WO, X_WG),
                    success_probability=float(np.clip(r.get("probability", r["label"]), 0.0, 1.0)),
                    alternatives=tuple(Alternative(pose_from_dict(a["X_WO"]), float(np.clip(a.get("probability", a["label"]), 0, 1)))
                                       for a in alts),
                    metadata={"candidate": int(r["index"]), "label": r["label"], "condition": condition,
                              "twins": {n: tw["source"] for n, tw in twins.items()},
                              "rollouts": sum(1 for x in cands["candidates"] if x["label"] is not None),
                              "timings": {**cands.get("timings", {}), **{k: round(v, 3) for k, v in self.timings.items()}}})

    def _descent_retreat(self, scene, X_WG, q_place, a_T, index: int) -> np.ndarray | None:
        """Pre-place → place → retreat configurations ``(2 steps + 1, n)``. Solved outwards
        from the release configuration (each IK seeded by its neighbour), so the arm
        stays on the release's IK branch; the approach is halved when the full height is
        out of reach."""
        tcfg = self.config.trajectory
        steps = tcfg.cartesian_steps
        for height in (tcfg.approach_distance, tcfg.approach_distance / 2):
            up = [lifted(X_WG, height * k / steps) for k in range(1, steps + 1)]
            back = [backed_off(X_WG, tcfg.retreat * k / steps, a_T) for k in range(1, steps + 1)]
            rng = self.rng(200 + index)
            q_up = solve_waypoints(scene, up, q_place, ik_config=self.ik_config(), rng=rng)
            q_back = solve_waypoints(scene, back, q_place, ik_config=self.ik_config(), rng=rng)
            log.debug("candidate %d: approach %.3f m: up %s, back %s", index, height, q_up is not None, q_back is not None)
            if q_up is not None and q_back is not None:
                return np.vstack([q_up[::-1], q_place[None], q_back])
        return None

    def _transfer(self, scene, checker, q0, q_pre, held, index: int) -> tuple[list, str | None]:
        """Via configurations between ``q0`` and pre-place ``q_pre`` (none when the
        straight joint-space move is free), or why every option collides."""
        tcfg = self.config.trajectory
        width = self._width()

        def free(path, label):
            return checker.check_segment(Segment(np.vstack(path), held=held, gripper_width=width, label=label),
                                         tcfg.joint_step)

        why = free([q0, q_pre], "to pre-place")
        if why is None:
            return [], None
        X_from = checker.set_state(q0, width, held)
        X_to = checker.set_state(q_pre, width, held)
        for k, vias in enumerate(via_sequences(X_from, X_to, tcfg.via_heights)):
            # solved backwards from pre-place so the last via shares its IK branch
            q_vias = solve_waypoints(scene, vias[::-1], q_pre, ik_config=self.ik_config(), rng=self.rng(300 + index))
            if q_vias is None:
                continue
            q_vias = list(q_vias[::-1])
            if free([q0, *q_vias, q_pre], "to pre-place via") is None:
                log.debug("candidate %d: to pre-place through %d via point(s) (option %d)", index, len(q_vias), k)
                return q_vias, None
        return [], why

    def _width(self) -> float:
        state = self.episode.robot_state
        return float(state.gripper_width) if state and state.gripper_width is not None else self.robot_config.min_gripper_width


def episode_arm_positions(episode, robot_config) -> np.ndarray:
    """The arm's joint positions (rad) in ``episode``'s robot state (home without one)."""
    state = episode.robot_state
    cfg = robot_config
    if state is None:
        return cfg.home_arm_positions
    missing = [j for j in cfg.arm_joints if j not in state.q]
    if missing:
        raise PlanningError(f"robot_state q lacks arm joints {missing}; robot '{cfg.name}' has {list(cfg.arm_joints)}")
    return np.array([state.q[j] for j in cfg.arm_joints])


def episode_robot_base(episode, robot_config) -> np.ndarray:
    """X_WB of the robot in ``episode`` (X_WG and q by forward kinematics); identity without a robot state."""
    state = episode.robot_state
    if state is None or state.X_WG is None:
        log.warning("no robot state with X_WG: robot base assumed at the world origin")
        return np.eye(4)
    from pydrake.multibody.plant import MultibodyPlant

    from drake_twin.sim.robot import add_robot

    plant = MultibodyPlant(0.0)
    handles = add_robot(plant, robot_config)
    plant.Finalize()
    ctx = plant.CreateDefaultContext()
    q = plant.GetPositions(ctx)
    q[handles.arm_position_indices(plant)] = episode_arm_positions(episode, robot_config)
    plant.SetPositions(ctx, q)
    X_BG = plant.CalcRelativeTransform(ctx, handles.base_frame, handles.tool_frame).GetAsMatrix4()
    return np.asarray(state.X_WG) @ invert(X_BG)


def episode_robot_mask(episode, robot_config):
    """``is_robot(p_W) -> bool`` for the segmenter: the robot's base column, wrist and
    fingers in ``episode``'s view (:func:`drake_twin.perception.held.robot_mask_fn`);
    None without a robot state with a tool pose."""
    state = episode.robot_state
    if state is None or state.X_WG is None:
        return None
    from drake_twin.perception.held import robot_mask_fn
    from drake_twin.twin.builder import TwinConfig, gripper_exclude_fn

    fingers = gripper_exclude_fn(state.X_WG, state.gripper_width, TwinConfig(), pad=robot_config.pad)
    return robot_mask_fn(episode_robot_base(episode, robot_config), state.X_WG, exclude_fn=fingers)
