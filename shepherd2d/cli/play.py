"""``python -m shepherd2d play``: one episode live in a window; drop rocks and walls in it."""

from __future__ import annotations

import argparse
import math
from typing import Any

from ..fileio import OutputError, check_writable_file
from ..render.play import DEFAULT_SPEED, SPEEDS
from .common import UsageError, add_scenario_args, policy_forms, scenario_from_args, seed_value
from .render import parse_size

MAX_PLAY_FPS = 240.0


def add_parser(subparsers: Any) -> None:
    """Add ``play`` to the CLI's sub-commands."""
    p = subparsers.add_parser(
        "play",
        help="watch an episode live in a window; drop rocks and walls with the mouse",
        description=(
            "Run one episode live in a window. Left click drops a rock (w: a wall), right "
            "click removes an obstacle, space pauses, the left and right arrow keys change "
            "the speed, n and N lower and raise the actuation noise, r starts the next seed, "
            "s saves a PNG screenshot, q quits."
        ),
    )
    add_scenario_args(p)
    p.add_argument("--policy", default="strombom", help=f"the dogs' policy: {policy_forms()}")
    p.add_argument("--seed", type=seed_value, default=0, help="episode seed, a whole number >= 0")
    p.add_argument(
        "--size",
        default="640x640",
        metavar="WIDTHxHEIGHT",
        help="pixels of the frame, each a multiple of 16",
    )
    p.add_argument(
        "--fps", type=float, default=60.0, help=f"most frames per second, at most {MAX_PLAY_FPS:g}"
    )
    p.add_argument(
        "--speed",
        type=float,
        default=DEFAULT_SPEED,
        help=f"steps per frame at the start: one of {', '.join(f'{s:g}' for s in SPEEDS)}",
    )
    p.add_argument(
        "--frames", type=int, default=None, help="quit after this many frames (default: never)"
    )
    p.add_argument(
        "--screenshot-at",
        type=int,
        default=None,
        metavar="FRAME",
        help="save a screenshot (as the s key does) after this frame (default: none)",
    )
    p.set_defaults(func=play_command)


def play_command(args: argparse.Namespace) -> int:
    """Validate everything, then open the window and run the loop."""
    from policies import get_policy

    from ..render.play import PlayLoop, open_window, run

    size = parse_size(args.size)
    if not (math.isfinite(args.fps) and 0 < args.fps <= MAX_PLAY_FPS):
        raise UsageError(f"--fps: must lie in (0, {MAX_PLAY_FPS:g}], got {args.fps:g}")
    if args.speed not in SPEEDS:
        raise UsageError(
            f"--speed: must be one of {', '.join(f'{s:g}' for s in SPEEDS)}, got {args.speed:g}"
        )
    if args.frames is not None and args.frames < 1:
        raise UsageError(f"--frames: must be at least 1, got {args.frames}")
    if args.screenshot_at is not None:
        if args.screenshot_at < 1:
            raise UsageError(f"--screenshot-at: must be at least 1, got {args.screenshot_at}")
        if args.frames is not None and args.screenshot_at > args.frames:
            raise UsageError(
                f"--screenshot-at: frame {args.screenshot_at} comes after --frames {args.frames}"
            )
    scenario = scenario_from_args(args)
    policy = get_policy(args.policy)
    loop = PlayLoop(scenario, policy, args.seed, size=size, speed=args.speed)
    if args.screenshot_at is not None:  # its folder is checked before the window opens
        try:
            check_writable_file(loop.screenshot_path())
        except OutputError as exc:
            raise OutputError(f"--screenshot-at: {exc}") from None
    try:
        loop.screen = open_window(loop.window_size, f"shepherd2d play: {scenario.name}")
    except RuntimeError as exc:
        raise UsageError(f"play: {exc}") from None
    try:
        frames = run(loop, fps=args.fps, frames=args.frames, screenshot_at=args.screenshot_at)
    finally:
        import pygame

        pygame.display.quit()
    if args.screenshot_at is not None and loop.screenshot_error is not None:
        # the screenshot asked for on the command line was not written (a full disk)
        raise OutputError(f"--screenshot-at: {loop.screenshot_error}")
    world = loop.world
    outcome = loop.result_text() if world.done else f"stopped at step {int(world.steps[0])}"
    print(f"{scenario.name}: seed {loop.seed}, policy {args.policy}, {frames} frames: {outcome}")
    return 0
