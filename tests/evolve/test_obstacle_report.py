"""The obstacle study's report: one row per map, route, policy and noise; cells on / off."""

from __future__ import annotations

import csv
from pathlib import Path

from evolve.cli.obstacle_report import main

HEADER = "policy,noise,episodes,success_rate,median_steps_success\n"


def _sweep(folder: Path, rows: str) -> None:
    folder.mkdir(parents=True)
    (folder / "summary.csv").write_text(HEADER + rows)


def test_report_pairs_route_on_and_off(tmp_path, capsys):
    _sweep(tmp_path / "wall_gap-route-true", "strombom,0,50,1.0,1800\nnn,0,100,0.9,1900\n")
    _sweep(tmp_path / "wall_gap-route-false", "strombom,0,50,0.0,\nnn,0,100,0.1,3900\n")
    assert main([str(tmp_path)]) == 0
    table = capsys.readouterr().out
    row = next(line for line in table.splitlines() if line.startswith("| wall_gap"))
    assert "100 % / 0 %" in row and "90 % / 10 %" in row and "–" in row  # no cadsheep here
    with (tmp_path / "obstacles.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 4 and {r["route"] for r in rows} == {"true", "false"}
    assert (tmp_path / "fig_obstacles.png").stat().st_size > 0


def test_an_empty_folder_is_one_line_exit_2(tmp_path, capsys):
    assert main([str(tmp_path)]) == 2
    assert capsys.readouterr().err.count("\n") == 1
