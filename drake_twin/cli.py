"""The ``drake-twin`` command. Each sub-command parses its arguments and calls the
library; no logic lives here. Errors derived from DrakeTwinError become a one-line
message on stderr and a non-zero exit code, never a traceback."""

from __future__ import annotations

import argparse
import contextlib
import logging
import pathlib
import sys

from drake_twin.errors import DrakeTwinError

log = logging.getLogger("drake_twin")


def _cmd_world_render(args) -> int:
    from drake_twin.world.cli import render

    return render(args)


def _cmd_world_execute(args) -> int:
    from drake_twin.world.cli import execute

    return execute(args)


def _cmd_demo(args) -> int:
    from drake_twin.world.cli import demo

    return demo(args)


def _cmd_parse(args) -> int:
    import json

    from drake_twin.perception import parse_instruction

    spec = parse_instruction(args.sentence)
    print(json.dumps(spec.to_dict(), indent=2) if args.json else spec.describe())
    return 0


def _cmd_twin(args) -> int:
    from drake_twin.twin.cli import twin

    return twin(args)


def _cmd_perceive(args) -> int:
    import numpy as np

    from drake_twin.config import load_config
    from drake_twin.perception.pipeline import PerceptionConfig, load_perceive_input, perceive, write_perception

    config = load_config(PerceptionConfig, args.config)
    episode, up_W, robot_mask_fn = load_perceive_input(args.episode)
    if robot_mask_fn is None and episode.robot_state is not None and episode.robot_state.X_WG is not None:
        # an Episode with a robot state: keep the robot's base and gripper out of the segments, as plan() does
        from drake_twin.planning import episode_robot_mask
        from drake_twin.sim.robot import load_robot_config

        robot_mask_fn = episode_robot_mask(episode, load_robot_config(args.robot))
    perception = perceive(episode, args.instruction, config, rng=np.random.default_rng(args.seed), up_W=up_W,
                          robot_mask_fn=robot_mask_fn)
    write_perception(perception, args.out, config)
    print((args.out / "summary.txt").read_text(), end="")
    return 0


PLAN_EXIT_CODES = """exit codes:
  0    plan found: RUN_DIR/plan.json written
  2    bad configuration or command line (ConfigError: unknown key, wrong type, bad choice)
  3    bad input files (EpisodeError, PlanFormatError, ModelError, TwinError: missing or inconsistent)
  4    an adapter cannot be constructed (AdapterUnavailableError: package, weights or server missing)
  5    perception failed (InstructionParseError, GroundingError, PerceptionError: the instruction or
       the view cannot be understood)
  6    the VLM server failed or answered something unparseable (VLMError)
  7    no feasible plan (PlanningError: no reachable, successful or collision-free candidate)
  1    any other drake_twin error; 130 interrupted
With --json, stdout holds one JSON object (also on failure): status, exit_code, phase, plan,
run_dir, success_probability, target, timings (s) -- or error and message. Progress of the long
stages (e.g. "candidates 40/128") and the log go to stderr."""


def _plan_summary(result, args, wall_s: float) -> dict:
    """The --json answer of a successful ``plan``."""
    from drake_twin.geometry import pose_to_dict

    target = None
    if result.grasp is not None:
        g = result.grasp
        target = {"object": g.object, "X_WG": pose_to_dict(g.X_WG), "width": g.width}
    elif result.place is not None:
        target = {"object": result.place.object, "X_WO": pose_to_dict(result.place.X_WO),
                  "X_WG": pose_to_dict(result.place.X_WG)}
    return {"status": "ok", "exit_code": 0, "phase": result.phase, "plan": str(args.out / "plan.json"),
            "run_dir": str(args.out), "success_probability": result.success_probability, "target": target,
            "duration_s": float(result.trajectory.duration),
            "timings": {**result.metadata.get("timings", {}), "wall_s": round(wall_s, 3)}}


@contextlib.contextmanager
def _progress_to_stderr():
    """The planner's progress lines (``candidates 40/128``) as plain lines on stderr."""
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    progress = logging.getLogger("drake_twin.planning.progress")
    progress.addHandler(handler)
    progress.propagate = False
    try:
        yield
    finally:
        progress.removeHandler(handler)
        progress.propagate = True


def _cmd_plan(args) -> int:
    import dataclasses
    import json
    import time

    from drake_twin.config import load_config
    from drake_twin.episode import load_episode
    from drake_twin.planning.planner import PlanConfig, plan

    start = time.perf_counter()
    try:
        config = load_config(PlanConfig, args.config)
        episode = load_episode(args.episode)
        if args.instruction is not None:
            if not args.instruction.strip():
                from drake_twin.errors import ConfigError

                raise ConfigError("--instruction is empty: give a sentence, e.g. \"put the banana into the basket\"")
            episode = dataclasses.replace(episode, instruction=args.instruction.strip())
        with _progress_to_stderr():
            result = plan(episode, config, out_dir=args.out, seed=args.seed, phase=args.phase,
                          previous_run=args.previous)
    except DrakeTwinError as exc:
        if not args.json:
            raise
        print(f"drake-twin: error: {exc}", file=sys.stderr)
        print(json.dumps({"status": "error", "exit_code": exc.exit_code, "error": type(exc).__name__,
                          "message": str(exc), "run_dir": str(args.out)}))
        return exc.exit_code
    if args.json:
        print(json.dumps(_plan_summary(result, args, time.perf_counter() - start)))
        return 0
    p = result.success_probability
    print(f"{result.phase} plan: {args.out / 'plan.json'} ({result.trajectory.duration:.1f} s"
          + ("" if p is None else f", predicted success {p:.2f}") + ")")
    return 0


def _cmd_review(args) -> int:
    import time

    from pydrake.geometry import Meshcat

    from drake_twin.viz import review

    meshcat = Meshcat(args.port) if args.port is not None else Meshcat()
    scene = review(args.run, meshcat=meshcat, html=args.html)
    if args.html is not None:
        print(f"review page written to {args.html}")
    if args.no_wait or (args.html is not None and not args.wait):
        return 0
    print(f"Meshcat review of {args.run}: {meshcat.web_url()}  (Ctrl-C to stop)", flush=True)
    try:
        while scene is not None:
            time.sleep(1.0)
    except KeyboardInterrupt:
        pass
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="drake-twin",
        description="Plan zero-shot pick-and-place from one RGB-D view and one sentence, with digital twins simulated in Drake.",
    )
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    demo = sub.add_parser("demo", help="run a task end to end in the simulated world (render, plan, execute, score)",
                          description="world render -> grasp plan -> world execute -> place plan (from the held-object "
                                      "Episode) -> world execute -> ground-truth success; prints a short report. "
                                      "OUT gets the Episodes, plan_grasp/ and plan_place/ run folders (each with "
                                      "review.html), world_session/ (outcome pictures), trial.json and summary.yaml. "
                                      "Exit 0 when the task succeeded, 1 when it failed, 3 for an unknown task.")
    demo.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/demo"), help="run folder")
    demo.add_argument("--task", "--scenario", dest="scenario", default="cube_in_box", metavar="NAME",
                      help="built-in scenario (task) name or scenario YAML path; an unknown name lists the built-in ones")
    demo.add_argument("--seed", type=int, default=0)
    demo.add_argument("--config", type=pathlib.Path, default=None,
                      help="planning config YAML (default: the planner's, with 48 placement candidates)")
    demo.add_argument("--observe-only", action="store_true", help="only render the Episode and the scene HTML")
    demo.set_defaults(func=_cmd_demo)

    parse = sub.add_parser("parse", help="parse an instruction sentence into a TaskSpec (offline rules)")
    parse.add_argument("sentence", help='e.g. "put the banana into the basket"')
    parse.add_argument("--json", action="store_true", help="print the TaskSpec as JSON")
    parse.set_defaults(func=_cmd_parse)

    twin = sub.add_parser("twin", help="build the digital twin (SDF + summary) of objects of an Episode")
    twin.add_argument("episode", type=pathlib.Path, help="Episode folder")
    twin.add_argument("--mask", type=pathlib.Path, default=None, help="PNG mask of one object (non-zero = object)")
    twin.add_argument("--label", default=None, help="the object's words, e.g. 'yellow cube' (with --mask)")
    twin.add_argument("--role", default=None, help="manipulated (grasped when the gripper holds it), target, ...")
    twin.add_argument("--perception", type=pathlib.Path, default=None,
                      help="perception output folder (masks/<role>_<name>.png) instead of --mask")
    twin.add_argument("--out", type=pathlib.Path, required=True, help="folder for the SDFs and twin.json files")
    twin.add_argument("--config", type=pathlib.Path, default=None, help="TwinConfig YAML")
    twin.add_argument("--seed", type=int, default=0)
    twin.set_defaults(func=_cmd_twin)

    perceive = sub.add_parser("perceive", help="TaskSpec, grounded masks/clouds and ranked grasps for an Episode")
    perceive.add_argument("episode", help="Episode folder, or a real capture: m2t2:00, 6dof:blue_mug, graspnet:example")
    perceive.add_argument("instruction", nargs="?", default=None, help="default: the Episode's instruction.txt")
    perceive.add_argument("--out", type=pathlib.Path, required=True, help="output folder (written atomically)")
    perceive.add_argument("--config", type=pathlib.Path, default=None, help="PerceptionConfig YAML")
    perceive.add_argument("--seed", type=int, default=0)
    perceive.add_argument("--robot", default="kinova_gen3_lite",
                          help="robot model whose base and gripper are kept out of the segments (Episodes with a robot state)")
    perceive.set_defaults(func=_cmd_perceive)

    rev = sub.add_parser("review", help="show a run folder in Meshcat (cloud, twins, candidates, plan animation)")
    rev.add_argument("run", type=pathlib.Path, help="run folder written by the planner")
    rev.add_argument("--html", type=pathlib.Path, default=None, help="also write a self-contained static HTML page")
    rev.add_argument("--port", type=int, default=None, help="Meshcat port (default: first free from 7000)")
    rev.add_argument("--no-wait", action="store_true", help="exit at once instead of serving Meshcat until Ctrl-C")
    rev.add_argument("--wait", action="store_true", help="with --html: serve Meshcat until Ctrl-C as well")
    rev.set_defaults(func=_cmd_review)

    pl = sub.add_parser("plan", help="plan the next phase (grasp or place) for an Episode; writes a run folder",
                        description="The headless planner: plan one phase for EPISODE_DIR into RUN_DIR.",
                        epilog=PLAN_EXIT_CODES, formatter_class=argparse.RawDescriptionHelpFormatter)
    pl.add_argument("episode", type=pathlib.Path, metavar="EPISODE_DIR", help="Episode folder")
    pl.add_argument("--out", type=pathlib.Path, required=True, metavar="RUN_DIR", help="run folder (resumed when it exists)")
    pl.add_argument("--instruction", default=None, help="the task sentence (default: the Episode's instruction.txt)")
    pl.add_argument("--config", type=pathlib.Path, default=None, metavar="FILE",
                    help="planning config YAML (drake_twin.planning.PlanConfig)")
    pl.add_argument("--phase", choices=("auto", "grasp", "place"), default=None,
                    help="default: the config's (auto: place when the gripper holds something)")
    pl.add_argument("--seed", type=int, default=None, metavar="N", help="overrides the config's random_seed")
    pl.add_argument("--json", action="store_true", help="print one machine-readable JSON object on stdout")
    pl.add_argument("--previous", type=pathlib.Path, default=None, metavar="RUN_DIR",
                    help="the grasp phase's run folder: the place phase predicts the held twin from its grasp "
                         "and reuses its target twins")
    pl.set_defaults(func=_cmd_plan)

    world = sub.add_parser("world", help="the simulated reality: render Episodes, execute plans")
    wsub = world.add_subparsers(dest="world_command", metavar="WORLD_COMMAND")
    wsub.required = True
    render = wsub.add_parser("render", help="render an Episode folder from a scenario")
    render.add_argument("scenario", help="scenario YAML path or built-in scenario name")
    render.add_argument("--seed", type=int, default=0)
    render.add_argument("--out", type=pathlib.Path, required=True, help="Episode folder to write")
    render.add_argument("--html", type=pathlib.Path, default=None, help="also write a Meshcat static HTML of the scene")
    render.add_argument("--session", type=pathlib.Path, default=None,
                        help="world session folder for the true state (default: OUT/../world_session)")
    render.set_defaults(func=_cmd_world_render)
    execute = wsub.add_parser("execute", help="execute a plan.json in the world and report ground-truth success")
    execute.add_argument("session", help="world session folder (from 'world render') or scenario")
    execute.add_argument("plan", type=pathlib.Path, help="plan.json")
    execute.add_argument("--seed", type=int, default=0)
    execute.add_argument("--out", type=pathlib.Path, default=None, help="Episode folder for the next observation")
    execute.set_defaults(func=_cmd_world_execute)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(levelname)s %(name)s: %(message)s",
    )
    try:
        return int(args.func(args) or 0)
    except DrakeTwinError as exc:
        print(f"drake-twin: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("drake-twin: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
