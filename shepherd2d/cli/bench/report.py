"""The benchmark's text: one block per section, in the order the sections run."""

from __future__ import annotations

from typing import Any

from .stages import STAGES
from .timing import BATCH


def format_report(report: dict[str, Any]) -> str:
    """The sections ``report`` holds, as text (the whole run's, or ``--vector``'s)."""
    lines: list[str] = []
    if "paper_arena_n20" in report:
        lines += [
            f"machine: {report['machine']}",
            f"physics I/O: {report['physics_io']}",
            "paper arena (debie2021, N = 20, Strombom):",
        ]
        for key, value in report["paper_arena_n20"].items():
            lines.append(f"  {key:<32} {value:>10,.0f}")
        lines.append(f"one batched step of N = 20, per env-step ({BATCH} episodes):")
        for key, value in report["breakdown_n20_batched_us_per_env_step"].items():
            lines.append(f"  {key:<32} {value:>10.2f}")
        lines.append("cost per env-step, batched, whole step (policy + kernels + physics):")
        for n, row in report["cost_per_env_step_us"].items():
            lines.append(
                f"  N = {n:<4} ({row['episodes']:>2} episodes)            {row['us']:>10.1f} us"
            )
    if "snapshots" in report:
        snap = report["snapshots"]
        if snap["supported"]:
            lines.append(
                f"exact snapshot + restore of one N = 20 episode (step {snap['at_step']} of "
                f"{snap['episodes']} batched, {snap['cached_contacts']} contacts cached): "
                f"snapshot {snap['snapshot_us']:.1f} us + restore {snap['restore_us']:.1f} us "
                f"= {snap['snapshot_plus_restore_in_env_steps']:.1f} batched env-steps (the "
                f"cheaper of {snap['env_step_start_us']:.1f} us from the start and "
                f"{snap['env_step_here_us']:.1f} us from there)"
            )
        else:
            lines.append(f"exact snapshots: not available ({snap['reason']})")
    if "lookahead" in report:
        la = report["lookahead"]
        if la["supported"]:
            lines.append(
                f"lookahead oracle ({la['policy']}; reads the true state, not a deployable "
                f"dog), {la['episodes']} episodes of N = 20, first {la['steps']} steps, per "
                f"env-step: {la['lookahead_us']:.0f} us = {la['lookahead_in_env_steps']:.1f} "
                f"batched env-steps under Strombom ({la['strombom_us']:.1f} us; "
                f"{la['scratch_steps_per_decision']:.0f} scratch steps per decision, scratch "
                f"world built in {la['bind_ms']:.0f} ms)"
            )
        else:
            lines.append(f"lookahead oracle: not available ({la['reason']})")
    if "floor" in report:
        floor = report["floor"]
        lines.append(
            f"whole batched step vs the bare pymunk floor ({floor['case']}), per env-step:"
        )
        lines.append(f"  {'bare pymunk loop (floor)':<32} {floor['floor_us']:>10.2f} us")
        lines.append(
            f"  {'  the same, direct C calls':<32} {floor['floor_direct_us']:>10.2f} us "
            f"(whole step {floor['whole_x_floor_direct']:.2f} x this)"
        )
        for key in ("whole", *STAGES):
            times = floor[key + "_x_floor"]
            lines.append(f"  {key:<32} {floor[key + '_us']:>10.2f} us {times:>6.2f} x floor")
    if "scaling" in report:
        lines.append("one episode, debie2021().for_flock(N), Strombom:")
        for n, row in report["scaling"].items():
            lines.append(
                f"  N = {n:<6} (L = {row['paddock_m']:>6.0f} m) {row['ms_per_step']:>9.3f} ms/step "
                f"{row['us_per_sheep_step']:>6.2f} us/sheep-step"
            )
        lines.append(
            f"  per sheep-step, N = 10000 / N = 500: {report['scaling_ratio_10000_vs_500']:.2f} x"
        )
    if "obstacles" in report:
        section = report["obstacles"]
        lines.append(
            "obstacles (batched, Strombom): cost per env-step / the same scenario without "
            "its obstacles (route on, route off), that cost, re-plan time, and the time to "
            f"drop an obstacle into a world of {BATCH} episodes:"
        )
        for name, row in section.items():
            if isinstance(row, dict):
                lines.append(
                    f"  {name:<12} {row['cost_vs_obstacle_free']:>6.2f} x "
                    f"{row['cost_route_off_vs_obstacle_free']:>6.2f} x "
                    f"{row['obstacle_free_us']:>7.1f} us "
                    f"{row['replan_ms']:>8.1f} ms {row['drop_ms']:>8.1f} ms"
                )
    if "build" in report:
        lines.append(
            "world build with N random rocks (debie2021; the scenario's checks, then one "
            "episode's world: planner geometry, visibility graph, route, space):"
        )
        for count, row in report["build"].items():
            lines.append(
                f"  {count:>5} rocks   checks {row['validate_s']:>7.3f} s   "
                f"world {row['world_s']:>7.3f} s"
            )
    if "vector_env" in report:
        v = report["vector_env"]
        lines.append(
            f"vector env, K = {v['num_envs']} (debie2021, random actions), per env-step: "
            f"ShepherdVectorEnv {v['vector_env_us']:.1f} us, SyncVectorEnv "
            f"{v['sync_vector_env_us']:.1f} us: {v['speedup']:.1f} x"
        )
    if "teams" in report:
        t = report["teams"]
        lines.append(
            f"coordinated team, N = 150, 8 episodes, per env-step: M = 1 {t['m1_n150_us']:.1f} "
            f"us, M = 4 {t['m4_n150_us']:.1f} us ({t['m4_vs_m1']:.2f} x)"
        )
    for section in ("render", "render_10000"):
        if section in report:
            lines.append(f"{section}:")
            for key, value in report[section].items():
                lines.append(
                    f"  {key:<32} {value:>10,.1f}"
                    if isinstance(value, float)
                    else f"  {key:<32} {value!s:>10}"
                )
    return "\n".join(lines)


def format_io_report(report: dict[str, Any]) -> str:
    """``bench --io``'s text: the path in use and, where all may run, their rates."""
    lines = [f"physics I/O: {report['physics_io']}"]
    if "ratio" in report:
        lines += [
            f"batched debie2021 (Strombom), {report['episodes']} episodes x "
            f"{report['steps']} steps, env-steps/s:",
            f"  {'compiled step (the default)':<32} {report['compiled_env_steps_per_s']:>10,.0f}",
            f"  {'fast path, Python loop':<32} {report['fast_env_steps_per_s']:>10,.0f}",
            f"  {'public pymunk.batch API':<32} {report['public_env_steps_per_s']:>10,.0f}",
            f"  {'fast / public':<32} {report['ratio']:>10.2f}",
            f"  {'compiled / Python loop':<32} {report['compiled_ratio']:>10.2f}",
        ]
    return "\n".join(lines)


def format_index_report(report: dict[str, Any]) -> str:
    """``bench --index``'s text: the physics stage per step with each spatial index."""
    lines = [f"physics per step, one episode of N = {report['n_sheep']} (for_flock):"]
    for name, ms in report["physics_ms_per_step"].items():
        lines.append(f"  {name:<32} {ms:>10.2f} ms")
    return "\n".join(lines)
