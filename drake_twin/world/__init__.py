"""drake_twin.world: the stand-in for reality (see docs/architecture.md).

Scenarios (true objects, physics, cameras, noise, success condition) →
a Drake world (builder) → Episodes with sensor noise (observe) → plans executed
with the world's own physics and scored on ground truth (execute, score), with the
state between phases in a session folder (session). Planning code never imports it.
"""

from drake_twin.world.builder import World, base_camera_pose, build_world
from drake_twin.world.execute import ExecutionReport, execute_plan, settle
from drake_twin.world.kinematics import solve_ik, tool_pose
from drake_twin.world.observe import RenderedView, add_color_noise, add_depth_noise, depth_sigma, render_camera
from drake_twin.world.scenario import Scenario, list_scenarios, load_scenario, sample_object_poses
from drake_twin.world.score import score, true_bodies
from drake_twin.world.session import WorldSession, load_session, start_session
from drake_twin.world.trial import STAGES, TrialResult, run_trial
from drake_twin.world.gap import TwinGap, measure_gap
from drake_twin.world.truth import TrueObject, resolve_objects

__all__ = [
    "Scenario", "load_scenario", "list_scenarios", "sample_object_poses",
    "TrueObject", "resolve_objects",
    "World", "build_world", "base_camera_pose",
    "RenderedView", "render_camera", "depth_sigma", "add_depth_noise", "add_color_noise",
    "WorldSession", "start_session", "load_session",
    "ExecutionReport", "execute_plan", "settle",
    "score", "true_bodies", "solve_ik", "tool_pose",
    "STAGES", "TrialResult", "run_trial", "TwinGap", "measure_gap",
]
