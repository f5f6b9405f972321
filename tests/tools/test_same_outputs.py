"""tools/same_outputs.py: two output folders compared apart from how the runs went."""

from __future__ import annotations

import json
from pathlib import Path

from support import load_tool, refusal


def _tool():
    return load_tool("same_outputs")


def _job(seconds: float, best: float) -> dict[str, object]:
    return {
        "format": "shepherd2d-sweep-job",
        "spec": {"kind": "ga", "level": 0.5},
        "result": {
            "history": [{"generation": 1, "best": best, "seconds": seconds}],
            "seconds": 3 * seconds,
        },
    }


def _folder(root: Path, *, seconds: float, best: float = 0.75, csv: str = "a,b\n1,2\n") -> Path:
    (root / "jobs" / "ga").mkdir(parents=True)
    (root / "jobs" / "ga" / "run-0.json").write_text(json.dumps(_job(seconds, best)))
    sweep = {"config": {"runs": 2}, "wall_seconds": 10 * seconds, "command": f"x --out {root}"}
    sweep["jobs_run"], sweep["jobs_skipped"] = int(seconds), 0
    sweep["invocations"] = [{"wall_seconds": seconds, "finished": "2026-12-21T15:00:00Z"}]
    (root / "sweep.json").write_text(json.dumps(sweep))
    (root / "runs.csv").write_text(csv)
    (root / "best.pt").write_bytes(b"\x00\x01weights")
    return root


def test_folders_that_differ_only_in_their_timing_are_the_same(tmp_path, capsys):
    first = _folder(tmp_path / "a", seconds=1.5)
    second = _folder(tmp_path / "b", seconds=2.25)
    assert _tool().main([str(first), str(second)]) == 0
    assert capsys.readouterr().out.strip() == "4 files the same apart from timing, 0 not"
    assert _tool().main([str(first), str(_folder(tmp_path / "c", seconds=1.5, best=0.5))]) == 1


def test_a_changed_result_a_changed_byte_and_a_missing_file_are_each_named(tmp_path, capsys):
    first = _folder(tmp_path / "a", seconds=1.5)
    second = _folder(tmp_path / "b", seconds=1.5, best=0.7500000000000001, csv="a,b\n1,3\n")
    (second / "best.pt").unlink()
    (second / "extra.png").write_bytes(b"png")
    assert _tool().main([str(first), str(second)]) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines == [
        f"only in {first}: best.pt",
        f"only in {second}: extra.png",
        f"differs: {Path('jobs/ga/run-0.json')}",
        "differs: runs.csv",
        "1 files the same apart from timing, 4 not",
    ]


def test_timing_fields_are_removed_at_any_depth_and_nothing_else():
    data = {"seconds": 1, "a": [{"wall_seconds": 2, "b": {"command": "x", "c": 3}}], "d": 4}
    assert _tool().without_timing(data) == {"a": [{"b": {"c": 3}}], "d": 4}


def test_bad_folders_and_files_are_refused_in_one_line(tmp_path, capsys):
    tool = _tool()
    first = _folder(tmp_path / "a", seconds=1.0)
    [line] = refusal(tool, [str(first), str(tmp_path / "missing")], capsys)
    assert line == f"same_outputs: {tmp_path / 'missing'}: not a folder"
    second = _folder(tmp_path / "b", seconds=1.0)
    (second / "sweep.json").write_text("{not json")
    [line] = refusal(tool, [str(first), str(second)], capsys)
    assert line.startswith(f"same_outputs: {second / 'sweep.json'}: not readable JSON (")


def test_an_empty_folder_is_refused_not_the_same(tmp_path, capsys):
    first = _folder(tmp_path / "a", seconds=1.0)
    (tmp_path / "empty" / "sub").mkdir(parents=True)  # folders, but no file
    [line] = refusal(_tool(), [str(first), str(tmp_path / "empty")], capsys)
    assert line == f"same_outputs: {tmp_path / 'empty'}: holds no file to compare"


def test_an_unreadable_file_is_refused_in_one_line(tmp_path, capsys):
    import os

    first = _folder(tmp_path / "a", seconds=1.0)
    second = _folder(tmp_path / "b", seconds=1.0)
    (second / "best.pt").unlink()
    (second / "best.pt").mkdir()  # a folder where a file is: listed, never read as one
    (first / "best.pt").unlink()
    os.symlink(tmp_path / "nowhere", first / "runs.csv.bak")  # a dangling link
    (second / "runs.csv.bak").write_text("x")
    tool = _tool()
    if os.geteuid() != 0:  # root reads a file of mode 0
        (first / "runs.csv").chmod(0)
        [line] = refusal(tool, [str(first), str(second)], capsys)
        assert line.startswith(f"same_outputs: {first / 'runs.csv'}: cannot be read (")
        (first / "runs.csv").chmod(0o644)
    (second / "sweep.json").write_bytes(b"\xff\xfe not text")
    [line] = refusal(tool, [str(first), str(second)], capsys)
    assert line.startswith(f"same_outputs: {second / 'sweep.json'}: not readable JSON")


def test_timing_columns_of_a_csv_and_fields_of_a_checkpoint_are_ignored(tmp_path, capsys):
    tool = _tool()
    history = "generation,best,seconds\n1,0.5,{}\n2,0.75,{}\n"
    checkpoint = {"completed": 2, "history": {"last": {"best": 0.75, "seconds": 0.0}}}
    folders = []
    for name, seconds in (("a", (1.25, 2.5)), ("b", (3.0, 0.125))):
        folder = tmp_path / name
        folder.mkdir()
        (folder / "history.csv").write_text(history.format(*seconds))
        checkpoint["history"]["last"]["seconds"] = seconds[1]
        (folder / "checkpoint").write_text(json.dumps(checkpoint))  # JSON without .json
        folders.append(folder)
    assert tool.main([str(f) for f in folders]) == 0
    assert capsys.readouterr().out.strip() == "2 files the same apart from timing, 0 not"
    (folders[1] / "history.csv").write_text(history.format(3.0, 0.125).replace("0.75", "0.7"))
    assert tool.main([str(f) for f in folders]) == 1
    assert "differs: history.csv" in capsys.readouterr().out
    # a column of another name is compared, and so is a CSV's ragged row
    (folders[1] / "history.csv").write_text(history.format(1.25, 2.5) + "3\n")
    assert tool.main([str(f) for f in folders]) == 1
