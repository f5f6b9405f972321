"""The command line: JSON and trace output, exit codes and one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np
import pytest

from shepherd2d.cli import main


def run_cli(capsys, *args: str) -> tuple[int, str, str]:
    code = main(list(args))
    out, err = capsys.readouterr()
    return code, out, err


def test_episode_json_and_trace(capsys, tmp_path):
    trace = tmp_path / "t.npz"
    code, out, _ = run_cli(
        capsys,
        "episode",
        "--scenario",
        "strombom2014",
        "--sheep",
        "10",
        "--seed",
        "3",
        "--episodes",
        "3",
        "--max-steps",
        "120",
        "--json",
        "--trace",
        str(trace),
    )
    assert code == 0
    report = json.loads(out)
    assert [e["seed"] for e in report["episodes"]] == [3, 4, 5]
    assert {
        "success",
        "steps",
        "final_gcm_goal",
        "mean_sheep_goal",
        "drive",
        "collect",
        "rest",
        "switches",
        "dog_path",
    } <= set(report["episodes"][0])
    steps = [e["steps"] for e in report["episodes"]]
    assert report["summary"]["median_steps"] == float(np.median(steps))
    assert report["summary"]["success_rate"] == np.mean([e["success"] for e in report["episodes"]])
    assert report["config"]["scenario"]["n_sheep"] == 10
    data = np.load(trace)
    t = report["episodes"][0]["steps"]
    assert data["sheep"].shape == (t + 1, 10, 2)
    assert data["dog"].shape == (t + 1, 1, 2)
    assert data["behaviour"].shape == (t, 1)


def test_episode_table(capsys):
    code, out, _ = run_cli(capsys, "episode", "--max-steps", "20", "--episodes", "2")
    assert code == 0
    assert "seed" in out.splitlines()[1] and "success 0% of 2" in out


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["episode", "--noise", "1.5"], "--noise"),
        (["episode", "--perception-noise", "-0.1"], "--perception-noise"),
        (["episode", "--scenario", "nowhere.toml"], "nowhere.toml"),
        (["episode", "--policy", "wolf"], "wolf"),
        (["episode", "--policy", "nn:/no/such/file.pt"], "file.pt"),
        (["episode", "--sheep", "0"], "--sheep"),
        (["episode", "--episodes", "0"], "--episodes"),
        (["episode", "--set", "r_s=-3"], "r_s"),
        (["episode", "--set", "bogus=1"], "bogus"),
        (["episode", "--trace", "/no/such/dir/t.npz", "--max-steps", "2"], "/no/such/dir"),
        (["episode", "--trace", "t.txt"], "t.txt"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(capsys, args, needle):
    code, _, err = run_cli(capsys, *args)
    assert code == 2
    assert err.count("\n") == 1 and needle in err and "Traceback" not in err


def test_bad_scenario_file_exit_2(capsys, tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text("[flock]\ncount = 'many'\n")
    code, _, err = run_cli(capsys, "episode", "--scenario", str(bad))
    assert code == 2 and str(bad) in err and "flock.count" in err


def test_trace_is_not_half_written_on_error(capsys, tmp_path):
    trace = tmp_path / "keep.npz"
    trace.write_bytes(b"precious")
    code, _, _ = run_cli(capsys, "episode", "--noise", "2", "--trace", str(trace))
    assert code == 2 and trace.read_bytes() == b"precious"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.npz"]


@pytest.mark.slow
def test_module_entry_point_exit_code():
    proc = subprocess.run(
        [sys.executable, "-m", "shepherd2d", "episode", "--noise", "7"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    proc = subprocess.run(
        [sys.executable, "-m", "shepherd2d", "frobnicate"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


@pytest.mark.slow
def test_bench_quick_json(capsys):
    code, out, _ = run_cli(capsys, "bench", "--quick", "--json")
    report = json.loads(out)
    assert code == 0
    assert report["paper_arena_n20"]["batched20_env_steps_per_s"] > 0
    assert report["physics_io"].startswith(("fast (pymunk ", "public API ("))
    assert set(report["cost_per_env_step_us"]) == {"10", "20", "50", "150", "500"}
    floor = report["floor"]
    assert floor["floor_us"] > 0 and floor["floor_direct_us"] > 0
    stages = ("observe", "policy", "displacements", "physics", "rest")
    assert sum(floor[f"{k}_us"] for k in stages) == pytest.approx(floor["whole_us"])
    assert floor["whole_x_floor"] == pytest.approx(floor["whole_us"] / floor["floor_us"])
    assert set(report["scaling"]) == {"20", "50", "150", "500", "2000", "5000", "10000"}
    assert report["scaling"]["10000"]["paddock_m"] > report["scaling"]["500"]["paddock_m"]
    assert report["render_10000"]["n_sheep"] == 10_000
    assert report["render_10000"]["frames_per_s_640"] > 0
    maps = report["obstacles"]
    assert set(maps) == {"wall_gap", "l_wall", "corridor", "u_trap", "broken_t", "rocks"}
    for row in maps.values():
        assert row["cost_vs_obstacle_free"] > 0 and row["drop_ms"] > 0 and row["replan_ms"] > 0
    vec = report["vector_env"]
    assert vec["num_envs"] == 64
    assert vec["speedup"] == pytest.approx(vec["sync_vector_env_us"] / vec["vector_env_us"])
    assert report["teams"]["m4_n150_us"] > 0 and report["teams"]["m1_n150_us"] > 0
    snap = report["snapshots"]
    if snap["supported"]:
        together = (snap["snapshot_us"] + snap["restore_us"]) / snap["env_step_us"]
        assert snap["snapshot_plus_restore_in_env_steps"] == pytest.approx(together)


@pytest.mark.slow
def test_bench_vector_only(capsys):
    code, out, _ = run_cli(capsys, "bench", "--vector", "--quick", "--json")
    report = json.loads(out)
    assert code == 0 and set(report) == {"vector_env", "teams"}
    assert report["vector_env"]["vector_env_us"] > 0


def test_atomic_write_keeps_old_file_on_failure_and_normal_mode(tmp_path):
    import os

    from shepherd2d.fileio import atomic_path, write_text_atomic

    target = tmp_path / "out.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old" and sorted(tmp_path.iterdir()) == [target]
    write_text_atomic(target, "new")
    umask = os.umask(0)
    os.umask(umask)
    assert target.read_text() == "new" and (target.stat().st_mode & 0o777) == 0o666 & ~umask


def test_bench_plot_refuses_a_bad_path_before_any_work(capsys, tmp_path):
    code, _, err = run_cli(capsys, "bench", "--quick", "--plot", str(tmp_path / "x.jpg"))
    assert code == 2 and "x.jpg" in err and "Traceback" not in err
    code, _, err = run_cli(capsys, "bench", "--plot", str(tmp_path / "no" / "such" / "x.png"))
    assert code == 2 and "does not exist" in err


def test_scaling_plot_draws_the_reports_sizes(tmp_path):
    from shepherd2d.cli.bench import plot_scaling

    rows = {
        str(n): {"paddock_m": 500.0, "ms_per_step": n / 1000, "us_per_sheep_step": 1.0}
        for n in (20, 500, 10000)
    }
    out = tmp_path / "s.png"
    plot_scaling({"scaling": rows, "machine": "test"}, out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and sorted(tmp_path.iterdir()) == [out]
