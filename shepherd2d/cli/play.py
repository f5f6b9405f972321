"""``python -m shepherd2d play``: one episode live in a window; drop rocks and walls in it."""

from __future__ import annotations

import argparse
from typing import Any

from ..fileio import OutputError, check_writable_file
from ..params import Range
from ..render.play import DEFAULT_SPEED, SPEEDS
from .common import (
    UsageError,
    add_scenario_args,
    number_text_reader,
    policy_forms,
    scenario_from_args,
    seed_value,
)
from .render import parse_size

MAX_PLAY_FPS = 240.0
PLAY_FPS = Range(1.0, MAX_PLAY_FPS)
"""Valid ``--fps`` of the window: a frame cap, so at least one frame a second (a window
that redraws less seldom looks hung) and at most 240 (the fastest displays)."""
MAX_FRAMES = 100_000_000
"""Most frames ``--frames`` and ``--screenshot-at`` may name (19 days at 60 fps)."""
FRAMES = Range(1, MAX_FRAMES)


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
        "--fps",
        type=number_text_reader(PLAY_FPS, whole=False),
        default=60.0,
        help=f"most frames per second, in {PLAY_FPS.text}",
    )
    p.add_argument(
        "--speed",
        type=number_text_reader(None, whole=False),
        default=DEFAULT_SPEED,
        help=f"steps per frame at the start: one of {', '.join(f'{s:g}' for s in SPEEDS)}",
    )
    p.add_argument(
        "--frames",
        type=number_text_reader(FRAMES, whole=True),
        default=None,
        help=f"quit after this many frames, in {FRAMES.text} (default: never)",
    )
    p.add_argument(
        "--screenshot-at",
        type=number_text_reader(FRAMES, whole=True),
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
    if args.speed not in SPEEDS:
        raise UsageError(
            f"--speed: must be one of {', '.join(f'{s:g}' for s in SPEEDS)}, got {args.speed:g}"
        )
    if (
        args.screenshot_at is not None
        and args.frames is not None
        and args.screenshot_at > args.frames
    ):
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
