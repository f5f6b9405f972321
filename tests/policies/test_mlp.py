"""The neural policy: batched reproducible inference, policy files, loading safety."""

from __future__ import annotations

import io
import json
import pickle
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import policies.mlp as mlp
import policies.policy_file as policy_file
from policies import PolicyError, get_policy
from policies.mlp import (
    ARCHITECTURE,
    N_PARAMS,
    BatchedMLP,
    NeuralPolicy,
    flatten,
    init_params,
    unflatten,
)
from policies.policy_file import load_policy, policy_bytes, read_policy_file, save_policy
from policies.torch_net import QNetwork
from shepherd2d import __version__
from shepherd2d.cli import main as shepherd_main
from shepherd2d.runner import run_world
from shepherd2d.scenario import debie2021
from shepherd2d.world import World

SCENARIO = debie2021().replace(actuation_noise=0.6, max_steps=150)


def sharp_params(seed: int) -> np.ndarray:
    """Initial weights (their first layer is sensitive to the small inputs)."""
    return init_params(seed)


def switching_params() -> np.ndarray:
    """A hand-made network: collect while the straggler is beyond 0.03 of the diagonal.

    Hidden unit 0 of each layer carries s(40 (x1 - 0.03)); Q_collect - Q_drive has its sign.
    """
    named = {k: np.zeros_like(v) for k, v in unflatten(np.zeros(N_PARAMS)).items()}
    named["fc1.weight"][0, 1] = 40.0
    named["fc1.bias"][0] = -1.2
    named["fc2.weight"][0, 0] = 1.0
    named["fc3.weight"][1, 0] = 1.0  # collect
    named["fc3.weight"][0, 0] = -1.0  # drive
    return flatten(named)


def test_parameter_count_and_layout():
    assert ARCHITECTURE == (2, 12, 6, 3)
    assert N_PARAMS == 2 * 12 + 12 + 12 * 6 + 6 + 6 * 3 + 3 == 135
    theta = np.arange(N_PARAMS, dtype=float)
    named = unflatten(theta)
    assert named["fc1.weight"].shape == (12, 2) and named["fc3.bias"].shape == (3,)
    assert np.array_equal(flatten(named), theta)


def test_compiled_forward_matches_numpy_reference_and_torch_module_bitwise():
    params = np.stack([sharp_params(s) for s in range(5)])
    rng = np.random.default_rng(3)
    x = rng.random((9, 2, 2)) * np.array([0.7, 0.2])
    index = np.array([0, 1, 2, 3, 4, 4, 3, 2, 1])
    ref = BatchedMLP(params, index).q_values(x)
    q = np.empty((9, 2, 3))
    choice = np.empty((9, 2), dtype=np.int64)
    mlp._forward(x, params, index, q, choice)
    assert np.array_equal(q, ref)
    assert np.array_equal(choice, ref.argmax(axis=-1))
    for k in range(9):
        net = QNetwork.from_params(params[index[k]])
        assert np.array_equal(net.to_params(), params[index[k]])
        out = net(torch.from_numpy(x[k])).detach().numpy()
        assert np.array_equal(out, ref[k])


def test_q_values_of_an_episode_do_not_depend_on_its_batch():
    params = np.stack([sharp_params(s) for s in range(40)])
    x = np.random.default_rng(0).random((200, 1, 2)) * 0.5
    index = np.arange(200) % 40
    big = np.empty((200, 1, 3))
    mlp._forward(x, params, index, big, np.empty((200, 1), dtype=np.int64))
    for k in (0, 7, 63, 199):
        alone = np.empty((1, 1, 3))
        mlp._forward(
            x[k : k + 1],
            params[index[k] : index[k] + 1],
            np.zeros(1, np.int64),
            alone,
            np.empty((1, 1), dtype=np.int64),
        )
        assert np.array_equal(alone[0], big[k])


def _run_recording(world: World, policy: NeuralPolicy) -> list[np.ndarray]:
    decisions = []

    def recording(obs):
        d = policy(obs)
        decisions.append(d.behaviour.copy())
        return d

    run_world(world, recording)
    return decisions


def test_same_episode_alone_or_in_a_batch_gives_identical_decisions_and_metrics():
    params = np.stack([switching_params(), sharp_params(1), sharp_params(2)])
    seeds = [11, 12, 13, 11, 12, 13, 14]
    index = np.array([0, 0, 0, 1, 2, 2, 0])
    world = World(SCENARIO, seeds)
    batched = _run_recording(world, NeuralPolicy(params, index))
    metrics = world.metrics()
    for k in (0, 3, 5):
        solo_world = World(SCENARIO, [seeds[k]])
        solo = _run_recording(solo_world, NeuralPolicy(params[index[k]]))
        assert solo_world.metrics()[0] == metrics[k]
        steps = metrics[k].steps
        assert [d[0] for d in solo] == [d[k] for d in batched[:steps]]


def test_decision_is_argmax_and_collects_the_furthest_sheep():
    world = World(SCENARIO, [5, 6])
    policy = NeuralPolicy(switching_params())
    obs = world.observe()
    decision = policy(obs)
    q = policy.q_values(obs)
    assert np.array_equal(decision.behaviour, q.argmax(axis=-1))
    assert np.array_equal(decision.collect_index, obs.furthest)
    expected = np.where(obs.features[..., 1] > 0.03, 1, 0)
    assert np.array_equal(decision.behaviour, expected)


def test_policy_is_picklable_for_workers():
    policy = NeuralPolicy(np.stack([sharp_params(1), sharp_params(2)]), np.array([1, 0, 1]))
    clone = pickle.loads(pickle.dumps(policy))
    world = World(SCENARIO, [1, 2, 3])
    obs = world.observe()
    assert np.array_equal(clone(obs).behaviour, policy(obs).behaviour)


def _meta() -> dict:
    return {
        "noise": {"actuation": 0.6, "perception": 0.0},
        "seed": 3,
        "fitness": 1.25,
        "scenario": SCENARIO.to_dict(),
    }


def test_policy_file_round_trip(tmp_path: Path):
    theta = sharp_params(7)
    path = tmp_path / "p.pt"
    save_policy(path, theta, _meta())
    params, meta = read_policy_file(path)
    assert np.array_equal(params, theta)
    assert meta["architecture"] == [2, 12, 6, 3]
    assert meta["activation"] == "softsign"
    assert meta["fitness"] == 1.25 and meta["seed"] == 3
    assert meta["noise"]["actuation"] == 0.6
    assert meta["scenario"] == json.loads(json.dumps(SCENARIO.to_dict()))
    assert meta["shepherd2d_version"] == __version__
    policy = load_policy(path)
    assert policy.name == f"nn:{path}"
    world = World(SCENARIO, [1, 2])
    obs = world.observe()
    assert np.array_equal(policy(obs).behaviour, NeuralPolicy(theta)(obs).behaviour)
    via_registry = get_policy(f"nn:{path}")
    assert np.array_equal(via_registry.params, policy.params)
    assert [p.name for p in tmp_path.iterdir()] == ["p.pt"]  # no temporary left behind


def test_policy_bytes_are_deterministic():
    assert policy_bytes(sharp_params(1), _meta()) == policy_bytes(sharp_params(1), _meta())


class _Evil:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (Path.touch, (self.marker,))


@pytest.mark.filterwarnings("ignore:Detected pickle protocol")
def test_file_carrying_code_is_refused_and_the_code_does_not_run(tmp_path: Path):
    marker = tmp_path / "pwned"
    zipped = tmp_path / "evil.pt"
    torch.save({"format": "shepherd2d-policy", "state_dict": _Evil(marker)}, zipped)
    raw = tmp_path / "evil.pkl"
    raw.write_bytes(pickle.dumps({"metadata": _Evil(marker)}))
    for path in (zipped, raw):
        with pytest.raises(PolicyError) as info:
            load_policy(path)
        message = str(info.value)
        assert str(path) in message and "\n" not in message
        assert not marker.exists()
    with pytest.raises(PolicyError, match="refused"):
        load_policy(zipped)


@pytest.mark.parametrize("damage", ["missing", "empty", "truncated", "junk", "folder"])
def test_corrupt_or_missing_file_raises_policy_error(tmp_path: Path, damage: str):
    good = tmp_path / "good.pt"
    save_policy(good, sharp_params(0), _meta())
    path = tmp_path / "bad.pt"
    data = good.read_bytes()
    if damage == "empty":
        path.write_bytes(b"")
    elif damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "junk":
        path.write_bytes(b"not a policy at all\x00\x01")
    elif damage == "folder":
        path.mkdir()
    with pytest.raises(PolicyError) as info:
        load_policy(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def _rewrite(path: Path, edit) -> None:
    payload = torch.load(path, weights_only=True)
    edit(payload)
    torch.save(payload, path)


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda p: p["state_dict"].__setitem__("fc2.weight", torch.zeros(6, 10)), "shape"),
        (lambda p: p["state_dict"].pop("fc3.bias"), "missing tensor"),
        (lambda p: p["state_dict"].__setitem__("fc4.weight", torch.zeros(1)), "unexpected"),
        (
            lambda p: p.__setitem__(
                "metadata", json.dumps({"architecture": [2, 16, 3], "activation": "softsign"})
            ),
            "architecture",
        ),
        (
            lambda p: p.__setitem__(
                "metadata", json.dumps({"architecture": [2, 12, 6, 3], "activation": "tanh"})
            ),
            "activation",
        ),
        (lambda p: p.__setitem__("metadata", "{not json"), "metadata"),
        (lambda p: p.__setitem__("format", "something else"), "not a shepherd2d policy"),
        (lambda p: p["state_dict"]["fc1.bias"].__setitem__(0, float("nan")), "non-finite"),
    ],
)
def test_mismatched_file_raises_policy_error(tmp_path: Path, edit, words: str):
    path = tmp_path / "p.pt"
    save_policy(path, sharp_params(0), _meta())
    _rewrite(path, edit)
    with pytest.raises(PolicyError) as info:
        load_policy(path)
    assert words in str(info.value) and str(path) in str(info.value)


def test_zip_without_a_pickle_is_refused(tmp_path: Path):
    path = tmp_path / "z.pt"
    with zipfile.ZipFile(path, "w") as z:
        z.writestr("archive/other.txt", "hello")
    with pytest.raises(PolicyError):
        load_policy(path)


def test_noise_alias_names_the_shipped_file_or_says_it_is_missing(tmp_path, monkeypatch):
    folder = tmp_path / "trained"
    folder.mkdir()
    monkeypatch.setattr(policy_file, "trained_dir", lambda: folder)
    with pytest.raises(PolicyError) as info:
        get_policy("nn:0.6")
    assert "noise-0.6.pt" in str(info.value)
    save_policy(folder / "noise-0.6.pt", sharp_params(4), _meta())
    policy = get_policy("nn:0.6")
    assert np.array_equal(policy.params[0], sharp_params(4))
    assert policy_file.resolve_policy_path("0.6") == folder / "noise-0.6.pt"


def test_the_shipped_levels_are_read_from_the_files_present():
    shipped = policy_file.shipped_levels()
    assert shipped == [f"{0.1 * i:.1f}" for i in range(11)]
    for level in shipped:
        assert (Path(str(policy_file.trained_dir())) / f"noise-{level}.pt").is_file()


@pytest.mark.parametrize(
    "spec", ["0.6", "noise-0.6", "noise-0.6.pt", "policies/trained/noise-0.6.pt"]
)
def test_exact_shipped_names_resolve_from_any_folder(spec, tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # not the project root: relative paths fall back to the package
    expected = Path(str(policy_file.trained_dir())) / "noise-0.6.pt"
    assert policy_file.resolve_policy_path(spec) == expected
    assert get_policy(f"nn:{spec}").metadata["noise"]["actuation"] == 0.6


@pytest.mark.parametrize("spec", ["0.61", "0.60", ".6", "1", "6e-1", "noise-0.65", "-0.1", "2.0"])
def test_a_number_that_is_not_a_shipped_level_is_refused(spec):
    with pytest.raises(PolicyError) as info:
        policy_file.resolve_policy_path(spec)
    message = str(info.value)
    assert message.startswith(f"nn:{spec}:") and "\n" not in message
    assert "nn:0.0, nn:0.1" in message and "nn:1.0" in message  # what ships, from the files


def test_a_relative_path_is_looked_up_in_the_current_folder_first(tmp_path: Path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    save_policy(tmp_path / "noise-0.6.pt", sharp_params(7), _meta())
    assert policy_file.resolve_policy_path("noise-0.6.pt") == Path("noise-0.6.pt")
    assert np.array_equal(load_policy("noise-0.6.pt").params[0], sharp_params(7))
    assert policy_file.resolve_policy_path("0.6") != Path("noise-0.6.pt")  # numbers: shipped
    with pytest.raises(PolicyError) as info:
        load_policy("missing/best.pt")
    assert "no such policy file" in str(info.value) and "missing/best.pt" in str(info.value)


@pytest.mark.parametrize("spec", ["nn:0.61", "nn:0.60", "nn:nowhere/best.pt"])
def test_episode_command_refuses_an_unknown_policy_in_one_line(spec, capsys):
    code = shepherd_main(["episode", "--policy", spec, "--episodes", "1", "--max-steps", "10"])
    err = capsys.readouterr().err
    assert code == 2
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert spec.removeprefix("nn:") in err


def test_shepherd2d_episode_command_runs_a_policy_file(tmp_path: Path, capsys):
    path = tmp_path / "best.pt"
    save_policy(path, switching_params(), _meta())
    code = shepherd_main(
        [
            "episode",
            "--policy",
            f"nn:{path}",
            "--noise",
            "0.6",
            "--episodes",
            "2",
            "--max-steps",
            "120",
            "--json",
        ]
    )
    assert code == 0
    report = json.loads(capsys.readouterr().out)
    assert report["config"]["policy"] == f"nn:{path}"
    assert len(report["episodes"]) == 2
    world = World(SCENARIO.replace(max_steps=120), [0, 1])
    run_world(world, NeuralPolicy(switching_params()))
    assert [m.to_dict() for m in world.metrics()] == report["episodes"]


def test_shepherd2d_episode_command_exits_2_on_a_bad_policy_file(tmp_path: Path, capsys):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"junk")
    assert shepherd_main(["episode", "--policy", f"nn:{bad}", "--max-steps", "10"]) == 2
    err = capsys.readouterr().err
    assert str(bad) in err and len(err.strip().splitlines()) == 1


def test_policy_file_is_small_and_plain(tmp_path: Path):
    path = tmp_path / "p.pt"
    save_policy(path, sharp_params(0), _meta())
    payload = torch.load(path, weights_only=True)
    assert set(payload) == {"format", "format_version", "metadata", "state_dict"}
    assert all(
        isinstance(t, torch.Tensor) and t.dtype == torch.float64
        for t in payload["state_dict"].values()
    )
    assert isinstance(payload["metadata"], str)
    buffer = io.BytesIO(path.read_bytes())
    assert zipfile.is_zipfile(buffer)


def test_garbage_and_truncated_files_are_corrupt_not_code(tmp_path, capsys):
    from shepherd2d.cli import main

    garbage = tmp_path / "garbage.pt"
    garbage.write_text("not a policy at all")
    code = main(["episode", "--policy", f"nn:{garbage}", "--max-steps", "2"])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1
    assert "corrupt" in err and "refused" not in err


def test_torch_is_imported_only_for_policy_files():
    import subprocess
    import sys

    code = (
        "import sys, numpy as np; from policies import get_policy; "
        "from policies.mlp import NeuralPolicy, init_params; "
        "NeuralPolicy(init_params(0)); get_policy('strombom'); "
        "assert 'torch' not in sys.modules"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr


def flip_tensor_bytes(path: Path, record: str = "archive/data/0") -> None:
    """Flip bytes in the middle of a tensor record of a zip written by ``torch.save``: the
    file still unpickles (``torch.load`` reads the bytes without their CRC), with other
    weights."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(record)
    # the record's data follows its local header, whose name and extra field have the
    # lengths the header itself gives (the extra may differ from the central directory's)
    start = info.header_offset + 30 + int.from_bytes(data[info.header_offset + 26 :][:2], "little")
    start += int.from_bytes(data[info.header_offset + 28 :][:2], "little")
    middle = start + info.compress_size // 2
    data[middle] ^= 0x5A
    data[middle + 1] ^= 0x33
    path.write_bytes(bytes(data))


def test_flipped_bytes_inside_a_tensor_are_refused_by_their_crc(tmp_path: Path):
    path = tmp_path / "p.pt"
    save_policy(path, sharp_params(3), _meta())
    flip_tensor_bytes(path)
    flipped = torch.load(path, weights_only=True)["state_dict"]  # torch itself reads it...
    assert not np.array_equal(flatten(flipped), sharp_params(3))  # ...as other weights
    with pytest.raises(PolicyError, match="CRC-32") as info:
        load_policy(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("edit", "words"),
    [
        (lambda p: p["state_dict"]["fc1.weight"].__setitem__((0, 0), 1e308), "beyond"),
        (lambda p: _meta_edit(p, generation="x"), "'generation'"),
        (lambda p: _meta_edit(p, fitness=float("1e308")), "'fitness'"),
        (lambda p: _meta_edit(p, noise={"actuation": 2.0, "perception": 0.0}), "'noise'"),
        (lambda p: _meta_edit(p, chain=[-1]), "'chain'"),
        (lambda p: _meta_edit(p, inputs=["x"]), "'inputs'"),
        (lambda p: _meta_edit(p, validation={"episodes": 5}), "'validation'"),
    ],
)
def test_every_field_a_writer_writes_is_checked_on_reading(tmp_path: Path, edit, words: str):
    path = tmp_path / "p.pt"
    save_policy(path, sharp_params(0), {**_meta(), "generation": 3, "fitness": 1.2})
    _rewrite(path, edit)
    with pytest.raises(PolicyError, match=words) as info:
        load_policy(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def _meta_edit(payload: dict, **changes) -> None:
    payload["metadata"] = json.dumps({**json.loads(payload["metadata"]), **changes})


def test_the_writer_refuses_weights_no_network_can_compute_with(tmp_path: Path):
    params = sharp_params(0)
    params[5] = 1e301
    with pytest.raises(ValueError, match="within"):
        policy_bytes(params, _meta())
    with pytest.raises(ValueError, match="within"):
        NeuralPolicy(params)


def test_a_file_larger_than_any_policy_is_refused_unread(tmp_path: Path, monkeypatch):
    path = tmp_path / "p.pt"
    save_policy(path, sharp_params(0), _meta())
    monkeypatch.setattr(policy_file, "MAX_FILE_BYTES", 1000)
    with pytest.raises(PolicyError, match="bytes, more than"):
        load_policy(path)
