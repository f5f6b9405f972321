"""``python -m shepherd2d render``: one seeded episode (or two side by side) to a video."""

from __future__ import annotations

import argparse
import contextlib
import re
import signal
import threading
from collections.abc import Iterator
from typing import Any

from ..params import Range
from ..render import MAX_SIDE, check_fps, check_output, check_size, render_episode
from ..render.episode import gif_problem, video_frames
from ..render.video import MAX_FPS, MAX_GIF_FPS, MAX_HOLD, MIN_FPS, ffmpeg_problem
from ..scenario import MAX_STEPS, body_steps
from .common import (
    UsageError,
    add_scenario_args,
    check_budget,
    number_text_reader,
    policy_forms,
    policy_load,
    scenario_from_args,
    scenario_values,
    seed_value,
    split_policy_names,
)

FPS = Range(MIN_FPS, MAX_FPS)
"""Valid ``--fps`` (a GIF's is further capped at ``MAX_GIF_FPS``)."""
EVERY = Range(1, MAX_STEPS)
"""Valid ``--every``: a larger K than the step budget draws the first and last frames."""
HOLD = Range(0.0, MAX_HOLD)
"""Valid ``--hold`` (seconds)."""

EPILOG = """After writing the video it prints a line per policy: success (yes if every
sheep reached the goal radius within the step budget), steps taken, gcm->goal
(distance from the flock's global centre of mass to the goal at the end),
sheep->goal (mean distance from each sheep to the goal at the end), the steps
spent driving, collecting and resting, the behaviour switches, and dog path
(distance the dogs travelled); distances in metres."""
"""Spells out the short names of the lines ``render`` prints."""


def parse_size(text: str) -> tuple[int, int]:
    """``"640x640"`` -> ``(640, 640)``; :class:`UsageError` naming ``--size`` otherwise."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if match is None:
        raise UsageError(f"--size: expected WIDTHxHEIGHT such as 640x640, got {text!r}")
    try:
        return check_size((int(match[1]), int(match[2])))
    except ValueError as exc:
        raise UsageError(f"--size {text}: {str(exc).removeprefix('size: ')}") from None


def add_parser(subparsers: Any) -> None:
    """Add ``render`` to the CLI's sub-commands."""
    p = subparsers.add_parser(
        "render",
        help="render one seeded episode to .mp4 or .gif",
        description="Render one seeded episode (or two policies side by side on the same "
        "seed) to a video, and print each policy's outcome.",
        epilog=EPILOG,
    )
    add_scenario_args(p)
    p.add_argument(
        "--policy",
        default=None,
        help=f"the dogs' policy: {policy_forms()} (default: strombom, unless --compare)",
    )
    p.add_argument(
        "--compare",
        default=None,
        metavar="A,B",
        help="two policies (in the forms of --policy) on the same seed, side by side, "
        "instead of --policy (default: none)",
    )
    p.add_argument("--seed", type=seed_value, default=0, help="episode seed, a whole number >= 0")
    p.add_argument("--out", required=True, help="output video: NAME.mp4 or NAME.gif (required)")
    p.add_argument(
        "--fps",
        type=number_text_reader(FPS, whole=False),
        default=30.0,
        help=f"frames per second of the video, in {FPS.text} (a GIF at most {MAX_GIF_FPS:g})",
    )
    p.add_argument(
        "--size",
        default="640x640",
        metavar="WIDTHxHEIGHT",
        help="pixels of one panel, each a multiple of 16",
    )
    p.add_argument(
        "--every",
        type=number_text_reader(EVERY, whole=True),
        default=1,
        metavar="K",
        help=f"draw a frame every K steps, K in {EVERY.text}",
    )
    p.add_argument(
        "--hold",
        type=number_text_reader(HOLD, whole=False),
        default=0.0,
        help=f"seconds to hold the last frame at the end, in {HOLD.text}",
    )
    p.add_argument(
        "--route", action="store_true", help="also draw the flock's route to the goal, faintly"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")
    p.set_defaults(func=render_command)


@contextlib.contextmanager
def _sigterm_as_exit() -> Iterator[None]:
    """Turn SIGTERM into SystemExit so the temporary video file is removed on the way out."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum: int, _frame: Any) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def render_command(args: argparse.Namespace) -> int:
    """``python -m shepherd2d render``: validate everything, then simulate and write."""
    from policies import get_policy

    suffix = check_output(args.out)
    if suffix == ".mp4":  # before anything is simulated: an MP4 needs ffmpeg
        problem = ffmpeg_problem()
        if problem is not None:
            raise UsageError(f"--out {args.out}: {problem} (a .gif needs none)")
    size = parse_size(args.size)
    try:
        fps = check_fps(args.fps, suffix)
    except ValueError as exc:
        raise UsageError(f"--{exc}") from None
    if args.compare is not None:
        if args.policy is not None:
            raise UsageError("--compare: give either --policy or --compare A,B, not both")
        names = [n.strip() for n in split_policy_names(args.compare)]
        if len(names) != 2 or not all(names):
            raise UsageError(f"--compare: expected two policies A,B, got {args.compare!r}")
    else:
        names = [args.policy or "strombom"]
    if len(names) > 1:
        try:
            check_size((size[0] * len(names), size[1]))
        except ValueError:
            raise UsageError(
                f"--size {args.size}: side by side the video would be "
                f"{size[0] * len(names)} px wide, more than {MAX_SIDE}"
            ) from None
    scenario = scenario_from_args(args)
    policies = [get_policy(n) for n in names]  # the renderer takes objects, not names
    check_budget(
        (1, scenario),
        round(
            body_steps(1, scenario.max_steps, scenario.n_sheep, scenario.n_dogs)
            * sum(policy_load(n, p, 1, scenario) for n, p in zip(names, policies, strict=True))
        ),
        batch_flags="--sheep",
        work_flags=f"{scenario_values(scenario)} --policy {','.join(names)}",
    )
    if suffix == ".gif":
        frames = video_frames(scenario.max_steps, args.every, args.hold, fps)
        problem = gif_problem(frames, (size[0] * len(names), size[1]))
        if problem is not None:
            raise UsageError(f"--out {args.out} --every {args.every}: {problem}")
    with _sigterm_as_exit():
        metrics = render_episode(
            scenario,
            policies[0],
            args.seed,
            args.out,
            fps=fps,
            size=size,
            every=args.every,
            compare=policies[1] if len(policies) > 1 else None,
            progress=not args.no_progress,
            hold=args.hold,
            route=args.route,
        )
    print(
        f"{scenario.name}: N={scenario.n_sheep}, actuation noise {scenario.actuation_noise:g}, "
        f"perception noise {scenario.perception_noise:g}, seed {args.seed} -> {args.out}"
    )
    for name, m in zip(names, metrics, strict=True):
        print(
            f"{name}: success {'yes' if m.success else 'no'}, steps {m.steps}, "
            f"gcm->goal {m.final_gcm_goal:.1f} m, sheep->goal {m.mean_sheep_goal:.1f} m, "
            f"drive {m.drive}, collect {m.collect}, rest {m.rest}, switches {m.switches}, "
            f"dog path {m.dog_path:.1f} m"
        )
    return 0
