"""Every script of tools/ (but the documentation's own and record_outputs): a reader that
leaves early is no error, an output folder that cannot be written and a size no machine
holds are one stderr line and exit status 2, before anything runs."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from support import ROOT, load_tool, tool_path

ENV = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg", "SDL_VIDEODRIVER": "dummy"}
SWEEP = ROOT / "results" / "studies" / "protocol-v2-2026-12-21"
POLICIES = sorted(str(p) for p in (ROOT / "policies" / "trained").glob("noise-*.pt"))

PRINTING = {
    "study_table": [str(SWEEP)],
    "same_outputs": [str(SWEEP), str(SWEEP)],
    "collect_threshold": POLICIES,
}
"""Each script that prints, with arguments that make it print."""
CHECKED_TOOLS = {
    "collect_threshold",
    "learned_dog_targets",
    "ranking_reliability",
    "run_spread",
    "same_outputs",
    "soak",
    "study_table",
    "tree_rebuild_cost",
}
NOT_CHECKED = {"docs_hooks", "docs_browser_check", "record_outputs"}


def test_every_script_is_checked_here():
    """A new script of tools/ must be added here (and so be checked for these classes)."""
    scripts = {p.stem for p in (ROOT / "tools").glob("*.py")} - NOT_CHECKED
    assert scripts == CHECKED_TOOLS


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(PRINTING))
def test_a_reader_that_leaves_early_is_no_error(name):
    proc = subprocess.Popen(
        [sys.executable, str(tool_path(name)), *PRINTING[name]],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=ENV,
        cwd=ROOT,
    )
    assert proc.stdout is not None and proc.stderr is not None
    proc.stdout.close()  # as `| head -0` does, before the script prints its first line
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=300) == 0, err
    assert "Traceback" not in err and "Broken pipe" not in err and err == "", err


def _one_line(code: int, capsys, *words: str) -> str:
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "Traceback" not in err, err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


@pytest.mark.parametrize(
    ("name", "argv"),
    [
        ("run_spread", [str(SWEEP), "--out", "/proc/x"]),
        ("ranking_reliability", ["--out", "/proc/x"]),
        ("run_spread", [str(SWEEP), "--out", "{tmp}/file/x"]),
        ("ranking_reliability", ["--out", "{tmp}/file"]),
        ("learned_dog_targets", ["--out", "/proc/x", "--policy", "s=strombom"]),
        ("learned_dog_targets", ["--out", "{tmp}/file/x", "--policy", "s=strombom"]),
    ],
)
def test_an_output_folder_that_cannot_be_written_is_one_line(name, argv, tmp_path, capsys):
    (tmp_path / "file").write_text("not a folder")
    argv = [a.format(tmp=tmp_path) for a in argv]
    _one_line(load_tool(name).main(argv), capsys, "--out")
    assert (tmp_path / "file").read_text() == "not a folder"


@pytest.mark.parametrize(
    ("name", "argv", "words"),
    [
        ("soak", ["--episodes", "1000000"], ["--episodes 1000000", "GB"]),
        ("soak", ["--episodes", "200000"], ["--episodes 200000", "GB"]),
        ("tree_rebuild_cost", ["--episodes", "100000"], ["--episodes", "[1, 1000]"]),
        ("ranking_reliability", ["--population", "big=ga:random:10000:0.3", "--reference",
                                 "1000", "--out", "{tmp}/r"], ["--population big"]),
        ("run_spread", [str(SWEEP), "--draws", "1000000", "--out", "{tmp}/s"], ["--draws"]),
        ("learned_dog_targets", ["--episodes", "2001", "--out", "{tmp}/t"], ["--episodes"]),
        ("learned_dog_targets", ["--policy", "o=lookahead:horizon=5000,every=1", "--episodes",
                                 "2000", "--out", "{tmp}/t"], ["body-steps"]),
        ("learned_dog_targets", ["--policy", "x=nope", "--out", "{tmp}/t"], ["nope"]),
        ("learned_dog_targets", ["--conditions", "noise-0.7", "--out", "{tmp}/t"],
         ["--conditions: noise-0.7"]),
    ],
)  # fmt: skip
def test_a_size_no_machine_holds_is_one_line_before_anything_runs(
    name, argv, words, tmp_path, capsys, monkeypatch
):
    def built(*args, **kwargs):
        raise AssertionError("a world was built before the sizes were checked")

    monkeypatch.setattr("shepherd2d.world.World.__init__", built)
    argv = [a.format(tmp=tmp_path) for a in argv]
    try:
        code = load_tool(name).main(argv)
    except SystemExit as stop:  # a script's own refusal (argparse's, or its _fail)
        code = stop.code
    _one_line(code, capsys, *words)
    assert list(tmp_path.iterdir()) == []


def test_the_defaults_pass_the_checks():
    assert load_tool("soak").size_problem(1_000_000, 32) is None
    spread = load_tool("run_spread")
    runs = json.loads((SWEEP / "sweep.json").read_text())["config"]["runs"]
    assert runs * 20000 * max(spread.SIZES) <= spread.MAX_DRAW_CELLS  # the default --draws


POSITIONAL = {"study_table": [str(SWEEP)], "run_spread": [str(SWEEP)],
              "learned_dog_targets": ["--out", "x"],
              "same_outputs": [str(SWEEP), str(SWEEP)]}  # fmt: skip


@pytest.mark.parametrize("name", sorted(CHECKED_TOOLS - {"collect_threshold"}))
def test_a_bad_argument_is_one_line_not_a_usage_dump(name, capsys):
    try:
        code = load_tool(name).main([*POSITIONAL.get(name, []), "--frobnicate"])
    except SystemExit as stop:
        code = stop.code
    _one_line(code, capsys, "--frobnicate")


def test_collect_threshold_without_files_is_one_line(capsys):
    assert load_tool("collect_threshold").main([]) == 2
    assert capsys.readouterr().err.count("\n") == 1


def test_collect_threshold_refuses_a_file_whose_tensor_bytes_were_flipped(tmp_path, capsys):
    import shutil
    import zipfile

    path = tmp_path / "noise-0.5.pt"
    shutil.copy(POLICIES[5], path)
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo("archive/data/0")
    at = info.header_offset
    start = at + 30 + int.from_bytes(data[at + 26 : at + 28], "little")
    start += int.from_bytes(data[at + 28 : at + 30], "little")
    data[start + info.compress_size // 2] ^= 0x5A  # the file still unpickles, other weights
    path.write_bytes(bytes(data))
    _one_line(load_tool("collect_threshold").main([str(path)]), capsys, str(path), "CRC-32")
    assert capsys.readouterr().out == ""


def test_the_targets_table_counts_against_hand_computed_values(tmp_path, capsys):
    """Two policies on the same four seeds: the rows' rates, Wilson interval and z are the
    textbook formulas of the episodes' own outcomes."""
    import math

    from shepherd2d.runner import run_episodes

    tool = load_tool("learned_dog_targets")
    out = tmp_path / "t"
    argv = ["--out", str(out), "--episodes", "4", "--seed", "5", "--workers", "1",
            "--conditions", "noise-0.5", "--policy", "strombom=strombom",
            "--policy", "cadsheep=cadsheep"]  # fmt: skip
    assert tool.main(argv) == 0
    rows = json.loads((out / "targets.json").read_text())["rows"]
    scenario = tool.CONDITIONS["noise-0.5"].build()
    from policies import get_policy

    wins = {}
    for name in ("strombom", "cadsheep"):
        metrics, _ = run_episodes(scenario, get_policy(name), range(5, 9))
        wins[name] = sum(m.success for m in metrics)
        row = next(r for r in rows if r["policy"] == name)
        assert row["success"] == wins[name] / 4
        assert (
            row["median_steps"]
            == sorted(m.steps for m in metrics)[1:3][0] / 2
            + sorted(m.steps for m in metrics)[1:3][1] / 2
        )
        p, z = wins[name] / 4, 1.959964
        centre = (p + z * z / 8) / (1 + z * z / 4)
        half = z / (1 + z * z / 4) * math.sqrt(p * (1 - p) / 4 + z * z / 64)
        assert math.isclose(row["success_low"], centre - half, abs_tol=1e-12)
    pooled = (wins["strombom"] + wins["cadsheep"]) / 8
    strombom = next(r for r in rows if r["policy"] == "strombom")
    if 0 < pooled < 1:
        expected = (wins["strombom"] - wins["cadsheep"]) / 4 / math.sqrt(pooled * (1 - pooled) / 2)
        assert math.isclose(strombom["z_vs_cadsheep"], round(expected, 3))
    assert strombom["median_vs_strombom"] == 1.0
    assert "| noise-0.5 | strombom |" in capsys.readouterr().out
