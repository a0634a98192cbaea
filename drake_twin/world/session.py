"""A world session: the true state between the phases of one trial.

``world render`` starts a session (scenario + seed → true object poses, robot at
home) and writes its state to ``SESSION/session.yaml``; ``world execute`` reloads it,
executes a plan and saves the new state. Ground truth (label images, true poses)
goes to ``SESSION/gt/<episode>/``, never into the Episode folder the planner reads.

``session.yaml``::

    format: drake_twin.world_session/1
    scenario: {...}            # the full scenario, so the session is self-contained
    seed: 0
    step: 0                    # executions so far
    phase: observed | holding | done
    X_WO: {name: {xyz, wxyz}}  # true object poses
    q: {joint: rad}            # arm joints
    gripper_width: 0.08
    held: {object: name, X_GO: {xyz, wxyz}} | null
    history: [...]             # one entry per execution (phase, success, reason)
"""

from __future__ import annotations

import logging
import pathlib
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from drake_twin.config import from_dict, to_dict
from drake_twin.episode import Episode, RobotState, write_episode
from drake_twin.errors import ConfigError, ScenarioError
from drake_twin.geometry import pose_from_dict, pose_to_dict
from drake_twin.runtime.files import atomic_write_bytes, atomic_write_yaml
from drake_twin.world.builder import World, build_world
from drake_twin.world.observe import RenderedView, render_camera
from drake_twin.world.scenario import Scenario, load_scenario, sample_object_poses

log = logging.getLogger(__name__)

__all__ = ["WorldSession", "start_session", "load_session", "SESSION_FORMAT"]

SESSION_FORMAT = "drake_twin.world_session/1"


@dataclass
class WorldSession:
    """The world of one trial: its built diagram and true state."""

    world: World
    seed: int
    phase: str = "observed"
    step: int = 0
    held: tuple[str, np.ndarray] | None = None  # (object, X_GO)
    history: list[dict[str, Any]] = field(default_factory=list)
    path: pathlib.Path | None = None

    @property
    def scenario(self) -> Scenario:
        return self.world.scenario

    def rng(self, *stream: int) -> np.random.Generator:
        """A generator for one use, reproducible from the seed, the step and ``stream``."""
        return np.random.default_rng([self.seed, self.step, *stream])

    def sync_held(self) -> None:
        """Move a held object with the tool frame."""
        if self.held is not None and self.world.robot is not None:
            from drake_twin.world.kinematics import tool_pose

            name, X_GO = self.held
            self.world.set_object_poses({name: tool_pose(self.world) @ X_GO})

    # -- observation -------------------------------------------------------------------------
    def observe(self, out: str | pathlib.Path, *, noise: bool = True) -> Episode:
        """Render the base (and wrist) camera into Episode folder ``out``; ground truth
        goes to the session folder when it has one."""
        out = pathlib.Path(out)
        self.sync_held()
        base = render_camera(self.world, "base", rng=self.rng(0) if noise else None)
        wrist = None
        if self.world.robot is not None and self.scenario.cameras.wrist is not None:
            wrist = render_camera(self.world, "wrist", rng=self.rng(1) if noise else None)
        robot_state = None
        if self.world.robot is not None:
            from drake_twin.world import kinematics as kin

            robot_state = RobotState(q=kin.arm_positions(self.world), X_WG=kin.tool_pose(self.world),
                                     gripper_width=kin.gripper_width(self.world), robot=self.scenario.robot.config)
        episode = Episode(view=base.view, instruction=self.scenario.instruction, robot_state=robot_state,
                          gripper_view=None if wrist is None else wrist.view)
        write_episode(episode, out)
        if self.path is not None:
            self._write_ground_truth(self.path / "gt" / out.name, base, wrist)
        episode.path = out
        return episode

    def _write_ground_truth(self, folder: pathlib.Path, base: RenderedView, wrist: RenderedView | None) -> None:
        import cv2

        for sub, view in (("base", base), ("wrist", wrist)):
            if view is None:
                continue
            ok, png = cv2.imencode(".png", np.clip(view.labels, 0, 65535).astype(np.uint16))
            atomic_write_bytes(folder / sub / "labels.png", png.tobytes())
            present = sorted(set(np.unique(view.labels).tolist()) & set(view.label_names))
            atomic_write_yaml(folder / sub / "labels.yaml", {
                "labels": {int(k): view.label_names[k] for k in present},
                "X_WC": pose_to_dict(view.view.X_WC),
            })
        atomic_write_yaml(folder / "objects.yaml", {n: pose_to_dict(X) for n, X in self.world.object_poses().items()})

    # -- persistence -------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "format": SESSION_FORMAT,
            "scenario": to_dict(self.scenario),
            "seed": self.seed,
            "step": self.step,
            "phase": self.phase,
            "X_WO": {n: pose_to_dict(X) for n, X in self.world.object_poses().items()},
            "held": None if self.held is None else {"object": self.held[0], "X_GO": pose_to_dict(self.held[1])},
            "history": self.history,
        }
        if self.world.robot is not None:
            from drake_twin.world import kinematics as kin

            data["q"] = kin.arm_positions(self.world)
            data["gripper_width"] = kin.gripper_width(self.world)
        return data

    def save(self, path: str | pathlib.Path | None = None) -> pathlib.Path:
        self.path = pathlib.Path(path) if path is not None else self.path
        if self.path is None:
            raise ScenarioError("this world session has no folder to save to")
        atomic_write_yaml(self.path / "session.yaml", self.to_dict())
        return self.path


def start_session(scenario: Scenario | str | pathlib.Path, seed: int, *, path: str | pathlib.Path | None = None) -> WorldSession:
    """A new trial: build the world, sample the true poses for ``seed``, robot at home."""
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario)
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        raise ScenarioError(f"seed must be an integer, got {seed!r} ({type(seed).__name__})")
    world = build_world(scenario)
    poses = sample_object_poses(scenario, {k: o.vertices_O for k, o in world.objects.items()}, int(seed))
    world.set_object_poses(poses)
    session = WorldSession(world=world, seed=int(seed), path=None if path is None else pathlib.Path(path))
    return session


def load_session(path: str | pathlib.Path) -> WorldSession:
    """Rebuild a session from ``path/session.yaml``."""
    path = pathlib.Path(path)
    state_file = path / "session.yaml" if path.is_dir() else path
    if not state_file.is_file():
        raise ScenarioError(f"world session '{path}' has no session.yaml (start one with 'drake-twin world render')")
    try:
        data = yaml.safe_load(state_file.read_text())
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{state_file}: not valid YAML ({exc})") from None
    if not isinstance(data, dict) or data.get("format") != SESSION_FORMAT:
        raise ScenarioError(f"{state_file}: not a world session (format must be {SESSION_FORMAT!r})")
    try:
        scenario = load_scenario(data["scenario"])
        world = build_world(scenario)
        world.set_object_poses({n: pose_from_dict(p, where=f"X_WO.{n}") for n, p in data["X_WO"].items()})
        if world.robot is not None:
            from drake_twin.world import kinematics as kin

            kin.set_arm_positions(world, data["q"])
            kin.set_gripper_width(world, data["gripper_width"])
        held = data.get("held")
        session = WorldSession(
            world=world, seed=int(data["seed"]), phase=str(data["phase"]), step=int(data["step"]),
            held=None if not held else (held["object"], pose_from_dict(held["X_GO"], where="held.X_GO")),
            history=list(data.get("history") or []), path=state_file.parent)
    except (KeyError, TypeError, ValueError, ConfigError) as exc:
        raise ScenarioError(f"{state_file}: malformed session state ({type(exc).__name__}: {exc})") from None
    return session
