"""The learned dog: its forward against an independent torch network, its file round trip
and every refusal of a file that lies, the shipped-level names, a world of the wrong size."""

from __future__ import annotations

import io
import itertools
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch

import policies.learned as learned
from policies import PolicyError, get_policy
from policies.learned import (
    LearnedPolicy,
    learned_bytes,
    load_learned,
    n_params,
    read_learned_file,
    save_learned,
)
from shepherd2d.observation import FLOCK_SHEEP, flock_features
from shepherd2d.runner import run_world
from shepherd2d.scenario import debie2021
from shepherd2d.world import World

INPUTS = 9 + 2 * FLOCK_SHEEP
WIDTHS = (INPUTS, 6, 3)


def random_params(seed: int, widths=WIDTHS, scale: float = 1.0) -> np.ndarray:
    return np.random.default_rng(seed).normal(0.0, scale, n_params(widths))


def torch_scores(params: np.ndarray, widths, x: np.ndarray) -> np.ndarray:
    """The same MLP built from torch layers: weights row-major (out, in), then biases,
    softsign between layers, linear output."""
    layers, at = [], 0
    for n_in, n_out in itertools.pairwise(widths):
        layer = torch.nn.Linear(n_in, n_out, dtype=torch.float64)
        with torch.no_grad():
            layer.weight.copy_(
                torch.from_numpy(params[at : at + n_in * n_out].reshape(n_out, n_in))
            )
            at += n_in * n_out
            layer.bias.copy_(torch.from_numpy(params[at : at + n_out]))
            at += n_out
        layers += [layer, torch.nn.Softsign()]
    net = torch.nn.Sequential(*layers[:-1])
    with torch.no_grad():
        return net(torch.from_numpy(x)).numpy()


def test_n_params_counts_weights_and_biases():
    assert n_params((19, 16, 3)) == 19 * 16 + 16 + 16 * 3 + 3 == 371


def test_scores_agree_with_a_torch_network_of_the_same_weights():
    params = random_params(1)
    x = np.random.default_rng(2).uniform(-1, 1, (7, 1, INPUTS))
    scores, choice = LearnedPolicy(params, WIDTHS).scores(x)
    expected = torch_scores(params, WIDTHS, x)
    np.testing.assert_allclose(scores, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(choice, expected.argmax(axis=2))


def test_several_networks_score_their_own_rows():
    """A generation in one world: row k through network index[k], as if alone."""
    a, b = random_params(3), random_params(4)
    x = np.random.default_rng(5).uniform(-1, 1, (4, 1, INPUTS))
    both = LearnedPolicy(np.stack([a, b]), WIDTHS, index=np.array([1, 0, 0, 1]))
    scores, _ = both.scores(x)
    alone_a, _ = LearnedPolicy(a, WIDTHS).scores(x)
    alone_b, _ = LearnedPolicy(b, WIDTHS).scores(x)
    np.testing.assert_array_equal(scores[[1, 2]], alone_a[[1, 2]])
    np.testing.assert_array_equal(scores[[0, 3]], alone_b[[0, 3]])
    with pytest.raises(PolicyError, match="index: row out of range"):
        LearnedPolicy(np.stack([a, b]), WIDTHS, index=np.array([0, 2]))
    with pytest.raises(PolicyError, match="index: needed"):
        LearnedPolicy(np.stack([a, b]), WIDTHS)


def test_a_decision_does_not_depend_on_the_batch_it_is_in():
    scenario = debie2021().replace(max_steps=60)
    policy = LearnedPolicy(random_params(6, scale=2.0), WIDTHS)
    alone, batched = World(scenario, [11]), World(scenario, [10, 11, 12])
    for _ in range(40):
        one, three = policy(alone.observe()), policy(batched.observe())
        np.testing.assert_array_equal(one.behaviour[0], three.behaviour[1])
        alone.step(one)
        batched.step(three)
    np.testing.assert_array_equal(alone.sheep[0], batched.sheep[1])


def test_the_dog_collects_the_sheep_it_perceives_furthest():
    world = World(debie2021(), [0, 1])
    obs = world.observe()
    decision = LearnedPolicy(random_params(7), WIDTHS)(obs)
    np.testing.assert_array_equal(decision.collect_index, obs.furthest)
    assert decision.behaviour.shape == (2, 1)


def test_a_file_round_trips_and_runs_as_learned_path(tmp_path: Path):
    params = random_params(8)
    path = tmp_path / "dog.pt"
    save_learned(path, params, WIDTHS, {"trained_by": "test"})
    read, widths, meta = read_learned_file(path)
    np.testing.assert_array_equal(read, params)
    assert widths.tolist() == list(WIDTHS) and meta["trained_by"] == "test"
    policy = get_policy(f"learned:{path}")
    x = np.random.default_rng(9).uniform(-1, 1, (3, 1, INPUTS))
    np.testing.assert_array_equal(policy.scores(x)[0], LearnedPolicy(params, WIDTHS).scores(x)[0])
    world = World(debie2021().replace(max_steps=30), [0])
    run_world(world, policy)
    assert world.t == 30


def rewritten(tmp_path: Path, **changes) -> Path:
    """A learned-policy file whose saved dict has ``changes`` applied."""
    buffer = io.BytesIO(learned_bytes(random_params(10), WIDTHS, {}))
    data = torch.load(buffer, weights_only=True)
    data.update(changes)
    path = tmp_path / "edited.pt"
    torch.save(data, path)
    return path


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"format": "shepherd2d-mlp"}, "not a learned-policy file"),
        ({"version": 2}, "version: expected 1"),
        ({"params": torch.zeros(5, dtype=torch.float64)}, "5 parameters"),
        ({"params": torch.full((n_params(WIDTHS),), float("nan"), dtype=torch.float64)}, "finite"),
        ({"params": torch.zeros(n_params(WIDTHS), dtype=torch.float32)}, "float64"),
        ({"widths": torch.tensor([INPUTS, 6, 4])}, "score 3 behaviours"),
        ({"widths": torch.tensor([INPUTS + 1, 6, 3])}, "parameters, widths"),
        (
            {"metadata": json.dumps({"observation": "paper", "flock_sheep": 5, "n_dogs": 1})},
            "observation: trained on 'paper'",
        ),
        (
            {"metadata": json.dumps({"observation": "flock", "flock_sheep": 5, "n_dogs": 2})},
            "the flock observation of 2 dog",
        ),
        (
            {"metadata": json.dumps({"observation": "flock", "flock_sheep": 5, "n_dogs": True})},
            "n_dogs",
        ),
    ],
)
def test_a_file_that_lies_is_refused_in_one_line_naming_it(tmp_path: Path, changes, message):
    path = rewritten(tmp_path, **changes)
    with pytest.raises(PolicyError, match=message) as info:
        load_learned(str(path))
    assert str(path) in str(info.value) and "\n" not in str(info.value)


def test_flipped_tensor_bytes_and_code_are_refused(tmp_path: Path):
    path = tmp_path / "dog.pt"
    save_learned(path, random_params(11), WIDTHS, {})
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = next(i for i in archive.infolist() if i.filename.endswith("data/0"))
    head = info.header_offset  # the local header's own name and extra lengths
    name_len = int.from_bytes(raw[head + 26 : head + 28], "little")
    extra_len = int.from_bytes(raw[head + 28 : head + 30], "little")
    offset = head + 30 + name_len + extra_len
    raw[offset + 3] ^= 0xFF
    flipped = tmp_path / "flipped.pt"
    flipped.write_bytes(bytes(raw))
    with pytest.raises(PolicyError, match="CRC-32"):
        load_learned(str(flipped))
    evil = tmp_path / "evil.pt"
    torch.save({"format": learned.FILE_FORMAT, "x": Path("/")}, evil)  # not a plain tensor dict
    with pytest.raises(PolicyError):
        load_learned(str(evil))
    (tmp_path / "text.pt").write_text("not a zip")
    with pytest.raises(PolicyError):
        load_learned(str(tmp_path / "text.pt"))
    with pytest.raises(PolicyError, match="no such learned-policy file"):
        load_learned(str(tmp_path / "missing.pt"))


def test_a_writer_refuses_what_it_could_not_read_back(tmp_path: Path):
    with pytest.raises(PolicyError, match="finite"):
        save_learned(tmp_path / "x.pt", np.full(n_params(WIDTHS), 1e301), WIDTHS, {})
    assert not (tmp_path / "x.pt").exists()


def test_a_level_not_shipped_is_refused_listing_the_shipped_ones(tmp_path, monkeypatch):
    monkeypatch.setattr(learned, "trained_dir", lambda: tmp_path)
    with pytest.raises(PolicyError, match=r"shipped: none"):
        load_learned("0.5")
    save_learned(tmp_path / "learned-noise-0.5.pt", random_params(12), WIDTHS, {})
    assert learned.shipped_learned_levels() == ["0.5"]
    assert load_learned("0.5").name == "learned:0.5"
    with pytest.raises(PolicyError, match=r"no shipped learned dog for that level \(shipped: "
                       r"learned:0.5"):  # fmt: skip
        load_learned("0.7")
    with pytest.raises(PolicyError, match="give a shipped level"):
        load_learned("")


def test_a_level_of_another_reading_is_spelled_reading_level(tmp_path, monkeypatch):
    monkeypatch.setattr(learned, "trained_dir", lambda: tmp_path)
    for name in ("learned-noise-1.0.pt", "learned-heading-noise-0.5.pt", "learned-noise-0.5.pt"):
        save_learned(tmp_path / name, random_params(12), WIDTHS, {})
    (tmp_path / "learned-noise-x.pt").write_bytes(b"")  # not a level: not listed
    assert learned.shipped_learned_levels() == ["0.5", "1.0", "heading-0.5"]
    assert learned.resolve_learned_path("heading-0.5") == tmp_path / "learned-heading-noise-0.5.pt"
    assert load_learned("heading-0.5").name == "learned:heading-0.5"
    with pytest.raises(PolicyError, match=r"learned:heading-1.0: no shipped learned dog"):
        load_learned("heading-1.0")


def test_a_world_of_another_team_size_is_refused():
    obs = World(debie2021().replace(n_dogs=2, dog_start=((0.0, 0.0), (10.0, 0.0))), [0]).observe()
    with pytest.raises(PolicyError, match="trained for 1 dog"):
        LearnedPolicy(random_params(13), WIDTHS)(obs)
    with pytest.raises(PolicyError, match=f"expects {INPUTS} flock features"):
        LearnedPolicy(random_params(13), WIDTHS).scores(flock_features(obs))
