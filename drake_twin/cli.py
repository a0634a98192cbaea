"""The ``drake-twin`` command. Each sub-command parses its arguments and calls the
library; no logic lives here. Errors derived from DrakeTwinError become a one-line
message on stderr and a non-zero exit code, never a traceback."""

from __future__ import annotations

import argparse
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
    perception = perceive(episode, args.instruction, config, rng=np.random.default_rng(args.seed), up_W=up_W,
                          robot_mask_fn=robot_mask_fn)
    write_perception(perception, args.out, config)
    print((args.out / "summary.txt").read_text(), end="")
    return 0


def _cmd_plan(args) -> int:
    from drake_twin.config import load_config
    from drake_twin.episode import load_episode
    from drake_twin.planning.planner import PlanConfig, plan

    config = load_config(PlanConfig, args.config)
    result = plan(load_episode(args.episode), config, out_dir=args.out, seed=args.seed, phase=args.phase)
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
    parser = argparse.ArgumentParser(prog="drake-twin", description=__doc__.splitlines()[0])
    parser.add_argument("-v", "--verbose", action="store_true", help="log debug messages")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True

    demo = sub.add_parser("demo", help="run the built-in demo scene end to end")
    demo.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/demo"), help="run folder")
    demo.add_argument("--scenario", default="cube_in_box", help="built-in scenario name or YAML path")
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
    perceive.set_defaults(func=_cmd_perceive)

    rev = sub.add_parser("review", help="show a run folder in Meshcat (cloud, twins, candidates, plan animation)")
    rev.add_argument("run", type=pathlib.Path, help="run folder written by the planner")
    rev.add_argument("--html", type=pathlib.Path, default=None, help="also write a self-contained static HTML page")
    rev.add_argument("--port", type=int, default=None, help="Meshcat port (default: first free from 7000)")
    rev.add_argument("--no-wait", action="store_true", help="exit at once instead of serving Meshcat until Ctrl-C")
    rev.add_argument("--wait", action="store_true", help="with --html: serve Meshcat until Ctrl-C as well")
    rev.set_defaults(func=_cmd_review)

    pl = sub.add_parser("plan", help="plan the next phase (grasp or place) for an Episode; writes a run folder")
    pl.add_argument("episode", type=pathlib.Path, help="Episode folder")
    pl.add_argument("--out", type=pathlib.Path, required=True, help="run folder (resumed when it exists)")
    pl.add_argument("--config", type=pathlib.Path, default=None, help="planning config YAML (drake_twin.planning.PlanConfig)")
    pl.add_argument("--phase", choices=("auto", "grasp", "place"), default=None, help="default: the config's (auto)")
    pl.add_argument("--seed", type=int, default=None, help="overrides the config's random_seed")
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
