"""The report tools and files under malformed input (issue 19).

``evolve.sensitivity``, ``evolve.remeasure`` and ``evolve.obstacle_report`` read folders
other commands wrote; each is fed a few malformed inputs of every kind (an empty file, a
truncated CSV, wrong columns, binary garbage, a folder where a file is expected, JSON
missing keys) and must answer each with one stderr line and exit status 2, having
written nothing.  Policy files bound what they parse; obstacles check ``appear_at`` by
the scenario files' rule; the sweep's ``--quick`` never silently replaces a given
option; every evolve command's bad options are one line.
"""

from __future__ import annotations

import io
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from support import ROOT

from evolve.cli.obstacle_report import main as obstacles_main
from evolve.cli.remeasure import main as remeasure_main
from evolve.cli.sensitivity import main as sensitivity_main
from policies import PolicyError
from policies.policy_file import read_policy_file, trained_dir

SHIPPED_SWEEP = ROOT / "results" / "diagnostics" / "sensitivity-2026-12-14" / "heading-2000"


def one_line(code: int, captured, *words: str) -> str:
    """The single stderr line of a refusal (exit 2, nothing on stdout)."""
    assert code == 2, captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert "Traceback" not in captured.err and captured.out == ""
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` and its bytes (to show nothing was written)."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


# Malformed files of every kind: (name, how to break a file into it).
BINARY = bytes(range(256)) * 4


def _empty(path: Path) -> None:
    path.write_bytes(b"")


def _binary(path: Path) -> None:
    path.write_bytes(BINARY)


def _folder(path: Path) -> None:
    path.unlink()
    path.mkdir()


def _missing(path: Path) -> None:
    path.unlink()


def _truncated(path: Path) -> None:
    lines = path.read_text().splitlines(True)
    path.write_text("".join(lines[:3]) + lines[3][: len(lines[3]) // 3])


def _header_only(path: Path) -> None:
    path.write_text(path.read_text().splitlines(True)[0])


def _wrong_columns(path: Path) -> None:
    lines = path.read_text().splitlines(True)
    path.write_text("a,b,c\n" + "".join(lines[1:]))


def _not_a_number(path: Path) -> None:
    lines = path.read_text().splitlines(True)
    head = lines[0].strip().split(",")
    cells = lines[1].strip().split(",")
    cells[head.index("noise")] = "abc"
    path.write_text(lines[0] + ",".join(cells) + "\n" + "".join(lines[2:]))


FILE_BREAKS = {
    "empty": _empty,
    "binary": _binary,
    "folder": _folder,
    "missing": _missing,
}
CSV_BREAKS = {
    **FILE_BREAKS,
    "truncated": _truncated,
    "header-only": _header_only,
    "wrong-columns": _wrong_columns,
    "not-a-number": _not_a_number,
}


# ---------------------------------------------------------------------- evolve.sensitivity


@pytest.fixture
def sweep_folder(tmp_path: Path) -> Path:
    """A copy of a shipped finished sweep, with the files the verdicts read."""
    folder = tmp_path / "sweep"
    folder.mkdir()
    for name in ("claims.json", "results.csv", "sweep.json"):
        shutil.copy(SHIPPED_SWEEP / name, folder / name)
    shutil.copytree(SHIPPED_SWEEP / "best", folder / "best")
    return folder


def test_a_whole_sweep_folder_gives_its_verdicts(sweep_folder: Path, capsys):
    assert sensitivity_main([str(sweep_folder)]) == 0
    rows = capsys.readouterr().out.splitlines()
    assert rows[0].startswith("reading,budget,claim") and len(rows) == 6


@pytest.mark.parametrize("kind", CSV_BREAKS)
def test_a_malformed_results_csv_is_one_line(kind, sweep_folder: Path, capsys):
    CSV_BREAKS[kind](sweep_folder / "results.csv")
    code = sensitivity_main([str(sweep_folder)])
    one_line(code, capsys.readouterr(), "not a finished sweep", "results.csv")


def _json_without(key: str):
    def breaks(path: Path) -> None:
        data = json.loads(path.read_text())
        del data[key]
        path.write_text(json.dumps(data))

    return breaks


def _json_retyped(key: str, value):
    def breaks(path: Path) -> None:
        data = json.loads(path.read_text())
        data[key] = value
        path.write_text(json.dumps(data))

    return breaks


def _claims_a_without_levels(path: Path) -> None:
    data = json.loads(path.read_text())
    data["a_success"] = {"levels_nn_ge_95pct": 1, "n_levels": 0}  # a division by zero
    path.write_text(json.dumps(data))


@pytest.mark.parametrize(
    ("name", "breaks"),
    [
        *(("claims.json", f) for f in FILE_BREAKS.values()),
        *(("sweep.json", f) for f in FILE_BREAKS.values()),
        ("claims.json", _json_without("e_plateau")),
        ("claims.json", _json_retyped("a_success", 5)),
        ("claims.json", _json_retyped("d_rest_frequency", {"x": 1})),
        ("claims.json", _claims_a_without_levels),
        ("sweep.json", _json_without("config")),
        ("sweep.json", _json_retyped("config", {"runs": "three"})),
    ],
)
def test_malformed_sweep_json_is_one_line(name, breaks, sweep_folder: Path, capsys):
    breaks(sweep_folder / name)
    code = sensitivity_main([str(sweep_folder)])
    one_line(code, capsys.readouterr(), "not a finished sweep", name)


def test_a_sweep_without_networks_or_with_a_broken_one_is_one_line(sweep_folder: Path, capsys):
    first = sorted((sweep_folder / "best").glob("*.pt"))[0]
    first.write_bytes(BINARY)
    one_line(sensitivity_main([str(sweep_folder)]), capsys.readouterr(), first.name)
    shutil.rmtree(sweep_folder / "best")
    one_line(sensitivity_main([str(sweep_folder)]), capsys.readouterr(), "best")


def test_a_bad_folder_among_good_ones_prints_no_rows(sweep_folder: Path, tmp_path, capsys):
    code = sensitivity_main([str(sweep_folder), str(tmp_path / "nowhere")])
    one_line(code, capsys.readouterr(), "nowhere", "not a finished sweep")


# ---------------------------------------------------------------------- evolve.remeasure


@pytest.fixture
def policy_dir(tmp_path: Path) -> Path:
    folder = tmp_path / "trained"
    folder.mkdir()
    shutil.copy(Path(str(trained_dir())) / "noise-0.5.pt", folder / "noise-0.5.pt")
    return folder


@pytest.mark.parametrize(
    ("name", "make", "words"),
    [
        ("noise-abc.pt", lambda p: p.write_bytes(b"x"), ["noise-abc.pt", "no noise level"]),
        ("noise-.pt", lambda p: p.write_bytes(b"x"), ["noise-.pt", "no noise level"]),
        ("noise-0.7.pt", lambda p: p.mkdir(), ["noise-0.7.pt", "not a file"]),
        ("noise-0.7.pt", lambda p: p.write_bytes(b""), ["noise-0.7.pt"]),
        ("noise-0.7.pt", lambda p: p.write_bytes(BINARY), ["noise-0.7.pt"]),
        (
            "noise-0.0.pt",  # an evolve best.pt: no sweep record
            lambda p: shutil.copy(Path(str(trained_dir())) / "dogs-2.pt", p),
            ["noise-0.0.pt", "held-out success"],
        ),
    ],
    ids=["not-a-level", "empty-level", "folder", "empty", "binary", "evolve-best"],
)
def test_a_bad_policy_file_is_refused_before_any_episode(
    name, make, words, policy_dir: Path, capsys, monkeypatch
):
    import evolve.cli.remeasure

    def never(*args, **kwargs):
        raise AssertionError("an episode ran")

    monkeypatch.setattr(evolve.cli.remeasure, "remeasure", never)
    make(policy_dir / name)
    code = remeasure_main(["--dir", str(policy_dir), "--episodes", "1"])
    one_line(code, capsys.readouterr(), *words)


def test_a_policy_whose_scenario_cannot_be_rebuilt_is_one_line(policy_dir: Path, capsys):
    import torch

    from policies.policy_file import FILE_FORMAT

    payload = torch.load(policy_dir / "noise-0.5.pt", weights_only=True)
    meta = json.loads(payload["metadata"])
    meta["scenario"]["name"] = "no-such-preset"
    payload["metadata"] = json.dumps(meta)
    assert payload["format"] == FILE_FORMAT
    torch.save(payload, policy_dir / "noise-0.6.pt")
    code = remeasure_main(["--dir", str(policy_dir), "--episodes", "1"])
    one_line(code, capsys.readouterr(), "noise-0.6.pt", "scenario")


@pytest.mark.parametrize(
    "argv",
    [
        ["--episodes", "abc"],
        ["--episodes", "0"],
        ["--episodes", "1e9"],
        ["--seed", "-1"],
        ["--seed", "x"],
        ["--nope"],
        ["--dir"],
    ],
)
def test_bad_remeasure_options_are_one_line(argv, capsys):
    one_line(remeasure_main(argv), capsys.readouterr())


def test_remeasure_needs_a_folder_of_policies(tmp_path: Path, capsys):
    one_line(remeasure_main(["--dir", str(tmp_path / "none")]), capsys.readouterr(), "--dir")
    one_line(remeasure_main(["--dir", str(tmp_path)]), capsys.readouterr(), "no noise-*.pt")


# ---------------------------------------------------------------------- evolve.obstacle_report

HEADER = "policy,noise,episodes,success_rate,median_steps_success\n"


@pytest.fixture
def study(tmp_path: Path) -> Path:
    for name, rows in (
        ("wall-route-true", "strombom,0,50,1.0,1800\nnn,0,100,0.9,1900\ncadsheep,0,5,0.4,\n"),
        ("wall-route-false", "strombom,0,50,0.0,\nnn,0,100,0.1,3900\ncadsheep,0,5,0.2,99\n"),
    ):
        (tmp_path / name).mkdir()
        (tmp_path / name / "summary.csv").write_text(HEADER + rows)
    (tmp_path / "obstacles.csv").write_text("an earlier report\n")
    return tmp_path


def _cell(column: str, value: str):
    def breaks(path: Path) -> None:
        lines = path.read_text().splitlines(True)
        head = lines[0].strip().split(",")
        cells = lines[1].rstrip("\n").split(",")
        cells[head.index(column)] = value
        path.write_text(lines[0] + ",".join(cells) + "\n" + "".join(lines[2:]))

    return breaks


@pytest.mark.parametrize(
    "breaks",
    [
        *CSV_BREAKS.values(),
        _cell("success_rate", "1.5"),
        _cell("success_rate", "nan"),
        _cell("episodes", "many"),
        _cell("median_steps_success", "x"),
        _cell("policy", ""),
    ],
    ids=[*CSV_BREAKS, "rate>1", "rate-nan", "episodes", "median", "no-policy"],
)
def test_a_malformed_summary_writes_nothing(breaks, study: Path, capsys):
    breaks(study / "wall-route-false" / "summary.csv")
    before = tree(study)
    one_line(obstacles_main([str(study)]), capsys.readouterr(), "wall-route-false")
    assert tree(study) == before


def test_a_sweep_folder_with_a_bad_route_name_writes_nothing(study: Path, capsys):
    (study / "wall-route-maybe").mkdir()
    shutil.copy(study / "wall-route-true" / "summary.csv", study / "wall-route-maybe")
    before = tree(study)
    one_line(obstacles_main([str(study)]), capsys.readouterr(), "wall-route-maybe")
    assert tree(study) == before


def test_a_good_study_still_writes_both_files(study: Path, capsys):
    assert obstacles_main([str(study)]) == 0
    assert "| wall |" in capsys.readouterr().out
    assert (study / "obstacles.csv").read_text().startswith("map,route,policy")
    assert (study / "fig_obstacles.png").read_bytes()[:4] == b"\x89PNG"


def test_obstacle_report_usage_is_one_line(capsys, tmp_path: Path):
    one_line(obstacles_main([]), capsys.readouterr(), "usage")
    one_line(obstacles_main([str(tmp_path), "x"]), capsys.readouterr(), "usage")
    (tmp_path / "f").write_text("x")
    one_line(obstacles_main([str(tmp_path / "f")]), capsys.readouterr(), "usage")


# ---------------------------------------------------------------------- policy files


def _payload() -> dict:
    import torch

    from policies.mlp import N_PARAMS
    from policies.policy_file import policy_bytes

    return torch.load(io.BytesIO(policy_bytes(np.zeros(N_PARAMS), {})), weights_only=True)


def _saved(tmp_path: Path, payload: dict) -> Path:
    import torch

    path = tmp_path / "p.pt"
    torch.save(payload, path)
    return path


@pytest.mark.parametrize("depth", [65, 200_000])
def test_deeply_nested_metadata_is_refused(depth, tmp_path: Path):
    payload = _payload()
    payload["metadata"] = '{"a": ' + "[" * depth + "]" * depth + "}"
    with pytest.raises(PolicyError, match=r"nests .* levels deep"):
        read_policy_file(_saved(tmp_path, payload))


def test_nesting_inside_strings_does_not_count(tmp_path: Path):
    from policies.policy_file import json_depth

    assert json_depth('{"a": "[[[[\\"[[[", "b": [1, {"c": 2}]}') == 3
    payload = _payload()
    meta = json.loads(payload["metadata"])
    meta["note"] = "[" * 1000
    payload["metadata"] = json.dumps(meta)
    _, read = read_policy_file(_saved(tmp_path, payload))
    assert read["note"] == "[" * 1000


def test_huge_metadata_is_refused(tmp_path: Path):
    payload = _payload()
    payload["metadata"] = json.dumps({"pad": "x" * 1_100_000})
    with pytest.raises(PolicyError, match="characters, more than"):
        read_policy_file(_saved(tmp_path, payload))


@pytest.mark.filterwarnings("ignore:Sparse CSR tensor support")
@pytest.mark.parametrize("convert", ["to_sparse", "to_sparse_csr", "int", "complex"])
def test_tensors_that_are_not_dense_floats_are_refused(convert, tmp_path: Path):
    import torch

    payload = _payload()
    tensors = dict(payload["state_dict"])
    name = next(iter(tensors))
    t = tensors[name]
    tensors[name] = {
        "to_sparse": lambda: t.to_sparse(),
        "to_sparse_csr": lambda: t.to_sparse_csr(),
        "int": lambda: t.to(torch.int64),
        "complex": lambda: t.to(torch.complex64),
    }[convert]()
    payload["state_dict"] = tensors
    with pytest.raises(PolicyError, match=name):
        read_policy_file(_saved(tmp_path, payload))


def test_a_bad_policy_file_on_the_command_line_is_one_line(tmp_path: Path, capsys):
    from shepherd2d.cli import main as cli_main

    payload = _payload()
    payload["metadata"] = "[" * 200_000 + "]" * 200_000
    path = _saved(tmp_path, payload)
    code = cli_main(["episode", "--max-steps", "5", "--no-progress", "--policy", f"nn:{path}"])
    one_line(code, capsys.readouterr(), "p.pt", "levels deep")


# ---------------------------------------------------------------------- appear_at


@pytest.mark.parametrize("value", ["x", 1.5, 30.0, -1, True, None, [3]])
def test_appear_at_is_checked_by_one_rule_for_the_api(value):
    from shepherd2d.obstacles import CircleObstacle, PolygonObstacle

    with pytest.raises(ValueError, match=r"^appear_at: "):
        CircleObstacle((100.0, 100.0), 5.0, appear_at=value)
    square = ((90.0, 90.0), (110.0, 90.0), (110.0, 110.0), (90.0, 110.0))
    with pytest.raises(ValueError, match=r"^appear_at: "):
        PolygonObstacle(square, appear_at=value)


def test_appear_at_keeps_whole_numbers_as_ints():
    from shepherd2d.obstacles import CircleObstacle

    assert CircleObstacle((100.0, 100.0), 5.0, appear_at=np.int64(7)).appear_at == 7
    assert type(CircleObstacle((100.0, 100.0), 5.0, appear_at=np.int64(7)).appear_at) is int


@pytest.mark.parametrize(
    ("kind", "value", "words"),
    [
        ("circle", "1.5", ["expected an integer"]),
        ("circle", "-3", ["must be >= 0"]),
        ("polygon", "-3", ["must be >= 0"]),
    ],
)
def test_a_scenario_file_refuses_the_same_steps(kind, value, words):
    from shepherd2d.scenario import ScenarioError, parse_scenario

    shape = (
        "center = [100.0, 100.0]\nradius = 5.0\n"
        if kind == "circle"
        else "points = [[90.0, 90.0], [110.0, 90.0], [110.0, 110.0], [90.0, 110.0]]\n"
    )
    text = f'preset = "debie2021"\n[[obstacles]]\nkind = "{kind}"\n{shape}appear_at = {value}\n'
    with pytest.raises(ScenarioError) as caught:
        parse_scenario(text, source="drop.toml")
    message = str(caught.value)
    assert message.startswith("drop.toml: obstacles[0].appear_at: ")
    assert all(w in message for w in words)


# ---------------------------------------------------------------------- --quick and parsers


def test_quick_honours_a_given_option_and_refuses_a_bad_one(tmp_path: Path, capsys):
    from evolve.cli.sweep import QUICK, build_parser, config_from_args
    from evolve.cli.sweep import main as sweep_main

    cfg = config_from_args(build_parser().parse_args(["--quick", "--runs", "3"]))
    assert cfg.runs == 3 and cfg.ga.population == QUICK["population"]
    default = build_parser().get_default("runs")
    cfg = config_from_args(build_parser().parse_args(["--quick", "--runs", str(default)]))
    assert cfg.runs == default  # given, though equal to the default: honoured
    code = sweep_main(["--quick", "--runs", "0", "--out", str(tmp_path / "o")])
    one_line(code, capsys.readouterr(), "--runs", "0")
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("module", "argv"),
    [
        ("evolve.cli.evolve", ["--population", "abc"]),
        ("evolve.cli.sweep", ["--runs", "abc"]),
        ("evolve.cli.sensitivity", []),
        ("evolve.cli.sensitivity", ["--nope", "x"]),
        ("evolve.cli.remeasure", ["--episodes", "abc"]),
        ("evolve.cli.bench", ["--workers", "abc"]),
        ("evolve.cli.bench", ["--nope"]),
        ("evolve.cli.obstacle_report", ["--nope"]),
        ("evolve.cli.ppo", ["--steps", "abc"]),
        ("evolve.cli.ppo", ["--nope"]),
    ],
)
def test_every_evolve_commands_bad_options_are_one_line(module, argv, capsys):
    import importlib

    main = importlib.import_module(module).main
    one_line(main(argv), capsys.readouterr())


# ---------------------------------------------------------------------- fuzzing

FUZZ = settings(
    max_examples=60,
    derandomize=True,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture],
)
cells = st.one_of(
    st.sampled_from(["", "0", "1", "0.5", "nan", "inf", "-1", "1e309", "abc", '"', "\x00"]),
    st.text(max_size=6),
)
csv_texts = st.one_of(
    st.binary(max_size=200).map(lambda b: b.decode("latin-1")),
    st.lists(st.lists(cells, max_size=7), max_size=5).map(
        lambda rows: "\n".join(",".join(r) for r in rows)
    ),
    st.lists(st.lists(cells, min_size=5, max_size=5), max_size=4).map(
        lambda rows: HEADER + "\n".join(",".join(r) for r in rows)
    ),
)


def _outcome(code: int, captured) -> None:
    """A tool either succeeds or refuses in one line (nothing on stdout); never a crash."""
    assert "Traceback" not in captured.err
    if code != 0:
        one_line(code, captured)


@FUZZ
@given(text=csv_texts)
def test_obstacle_report_never_crashes_and_writes_only_when_it_succeeds(
    text, tmp_path_factory, capsys
):
    study = tmp_path_factory.mktemp("fuzz")
    (study / "m-route-true").mkdir()
    (study / "m-route-true" / "summary.csv").write_text(HEADER + "nn,0,10,0.5,100\n")
    (study / "m-route-false").mkdir()
    (study / "m-route-false" / "summary.csv").write_bytes(text.encode("utf-8", "surrogatepass"))
    before = tree(study)
    capsys.readouterr()
    code = obstacles_main([str(study)])
    _outcome(code, capsys.readouterr())
    if code != 0:
        assert tree(study) == before


@FUZZ
@given(results=csv_texts, claims=st.one_of(st.none(), st.text(max_size=40)))
def test_sensitivity_never_crashes(results, claims, tmp_path_factory, capsys):
    folder = tmp_path_factory.mktemp("fuzz")
    for name in ("claims.json", "sweep.json"):
        shutil.copy(SHIPPED_SWEEP / name, folder / name)
    shutil.copytree(SHIPPED_SWEEP / "best", folder / "best")
    (folder / "results.csv").write_bytes(results.encode("utf-8", "surrogatepass"))
    if claims is not None:
        (folder / "claims.json").write_bytes(claims.encode("utf-8", "surrogatepass"))
    capsys.readouterr()
    _outcome(sensitivity_main([str(folder)]), capsys.readouterr())
