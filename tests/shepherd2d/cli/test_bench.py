"""The benchmark package: it reads the world only through its public API, and its
command line documents every option with its default.  (The runs themselves are tested
in test_cli.py and test_physics_io.py.)"""

from __future__ import annotations

import argparse
import ast

import pytest
from support import ROOT

from shepherd2d.cli.bench import format_index_report, format_report

BENCH_SOURCES = sorted((ROOT / "shepherd2d" / "cli" / "bench").glob("*.py"))


def _private_members_of_world() -> set[str]:
    """Every ``_name`` World defines: its methods and the attributes it sets on itself."""
    tree = ast.parse((ROOT / "shepherd2d" / "world.py").read_text())
    world = next(n for n in tree.body if isinstance(n, ast.ClassDef) and n.name == "World")
    names = set()
    for node in ast.walk(world):
        if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
            names.add(node.name)
        elif (
            isinstance(node, ast.Attribute)
            and isinstance(node.value, ast.Name)
            and node.value.id == "self"
        ):
            names.add(node.attr)
    return {n for n in names if n.startswith("_") and not n.startswith("__")}


def test_the_scan_knows_worlds_private_members():
    assert {"_physics_step", "_disp", "_io", "_episodes", "_perceive"} <= (
        _private_members_of_world()
    )


@pytest.mark.parametrize("path", BENCH_SOURCES, ids=lambda p: p.name)
def test_the_benchmark_uses_no_private_member(path):
    """No ``x._name`` at all (World's private members, or anybody's), and no ``_name``
    imported from a module: what the benchmark times, it reaches through public API."""
    tree = ast.parse(path.read_text(), filename=str(path))
    world_private = _private_members_of_world()
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute):
            name = node.attr
        elif isinstance(node, ast.ImportFrom):
            found += [a.name for a in node.names if a.name.startswith("_")]
            continue
        else:
            continue
        if name.startswith("_") and not name.startswith("__"):
            kind = "World's private member" if name in world_private else "private"
            found.append(f"line {node.lineno}: {ast.unparse(node)} ({kind})")
    assert not found, "\n".join(found)
    assert "world._" not in path.read_text()


def test_every_bench_option_has_help_that_shows_its_default():
    from shepherd2d.cli import build_parser

    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    bench = sub.choices["bench"]
    options = [a for a in bench._actions if a.option_strings and a.dest != "help"]
    assert {a.dest for a in options} == {"json", "quick", "plot", "io", "index", "vector"}
    for action in options:
        assert action.help and "default" in action.help, action.option_strings


def test_the_index_and_vector_reports_keep_their_format():
    index = {"n_sheep": 10000, "physics_ms_per_step": {"tree": 3.14159, "hash_1m": 7.0}}
    assert format_index_report(index) == (
        "physics per step, one episode of N = 10000 (for_flock):\n"
        "  tree                                   3.14 ms\n"
        "  hash_1m                                7.00 ms"
    )
    vector = {
        "vector_env": {
            "num_envs": 64,
            "vector_env_us": 11.42,
            "sync_vector_env_us": 89.5,
            "speedup": 7.84,
        },
        "teams": {"m1_n150_us": 60.5, "m4_n150_us": 171.2, "m4_vs_m1": 2.83},
    }
    assert format_report(vector) == (
        "vector env, K = 64 (debie2021, random actions), per env-step: ShepherdVectorEnv "
        "11.4 us, SyncVectorEnv 89.5 us: 7.8 x\n"
        "coordinated team, N = 150, 8 episodes, per env-step: M = 1 60.5 us, M = 4 171.2 us "
        "(2.83 x)"
    )
