"""PPO beside the GA (evolve.ppo) and its actor files (policies.actor, ``sb3:PATH``).

Config and flag errors; a tiny training run that writes valid files; the loader's safety
(a pickled object is refused, every tensor checked) and its equivalence with the SB3
model (the same actions, and the same episodes when ``run_episodes`` drives it with the
decision interval and the rich observation it was trained with).
"""

from __future__ import annotations

import csv
import io
import json
import pickle
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")
torch = pytest.importorskip("torch")

from evolve.cli.ppo import main as ppo_main  # noqa: E402
from evolve.core.config import ConfigError  # noqa: E402
from evolve.core.ppo import (  # noqa: E402
    CURVE_COLUMNS,
    PPOConfig,
    actor_layers,
    make_model,
    make_vec_env,
    sb3_actions,
    train,
)
from policies import PolicyError, get_policy  # noqa: E402
from policies.actor import (  # noqa: E402
    ACTOR_FORMAT,
    ActorPolicy,
    actor_logits,
    read_actor_file,
    save_actor,
)
from shepherd2d import ShepherdVectorEnv  # noqa: E402
from shepherd2d.runner import run_episodes  # noqa: E402

TINY = {
    "steps": 3000,
    "envs": 4,
    "n_steps": 32,
    "batch_size": 64,
    "max_steps": 150,
    "heldout": 4,
    "decision_interval": 3,
}


@pytest.fixture(scope="module")
def trained(tmp_path_factory):
    """A tiny run's folder, report and the SB3 model it trained (rich, shaped, k=3)."""
    out = tmp_path_factory.mktemp("ppo")
    config = PPOConfig(**TINY)
    report = train(config, out)
    env = make_vec_env(config)
    model = make_model(config, env)
    model.learn(total_timesteps=256)
    # A few hundred steps of learning leave the logits nearly equal and one behaviour
    # always chosen; random actor weights make the equivalence tests choose among all.
    gen = torch.Generator().manual_seed(0)
    with torch.no_grad():
        first = model.policy.mlp_extractor.policy_net[0]
        first.weight.copy_(torch.randn(first.weight.shape, generator=gen) * 20.0)
        first.bias.copy_(torch.randn(first.bias.shape, generator=gen) * 5.0)
        head = model.policy.action_net
        head.weight.copy_(torch.randn(head.weight.shape, generator=gen))
        head.bias.zero_()
    return out, report, model, config


def _one_line(code: int, err: str, *words: str) -> str:
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1, err
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


# ---------------------------------------------------------------------- settings


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"noise": 1.5}, "noise"),
        ({"steps": 0}, "steps"),
        ({"reward": "dense"}, "reward"),
        ({"observation": "full"}, "observation"),
        ({"decision_interval": 0}, "decision_interval"),
        ({"batch_size": 10_000, "envs": 4, "n_steps": 8}, "batch_size"),
    ],
)
def test_bad_settings_name_the_field(changes, field):
    with pytest.raises(ConfigError) as info:
        PPOConfig(**changes)
    assert info.value.field == field


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--noise", "2"], ["--noise"]),
        (["--steps", "many"], ["--steps"]),
        (["--reward", "dense"], ["--reward"]),
        (["--decision-interval", "0"], ["--decision-interval"]),
        (["--batch-size", "100000", "--envs", "2"], ["--batch-size"]),
        (["--out", "/no/such/folder/x"], ["--out", "does not exist"]),
        (["--frobnicate"], ["--frobnicate"]),
    ],
)
def test_bad_flags_are_one_line_and_exit_2(argv, words, capsys):
    code = ppo_main(argv)
    _one_line(code, capsys.readouterr().err, *words)


# ---------------------------------------------------------------------- a tiny run


def test_a_tiny_run_writes_valid_files(trained):
    out, report, _, config = trained
    stem = config.stem()
    assert sorted(p.name for p in out.iterdir()) == [f"{stem}.{s}" for s in ("csv", "json", "pt")]
    rows = list(csv.DictReader(io.StringIO((out / f"{stem}.csv").read_text())))
    assert rows and list(rows[0]) == list(CURVE_COLUMNS)
    steps = [int(r["env_steps"]) for r in rows]
    assert steps == sorted(steps) and steps[-1] == report["training"]["env_steps"]
    on_disk = json.loads((out / f"{stem}.json").read_text())
    assert on_disk["training"]["env_steps"] >= config.steps
    # world steps: about decision_interval per decision (fewer where an episode ended)
    t = on_disk["training"]
    assert t["decisions"] < t["env_steps"] <= config.decision_interval * t["decisions"]
    held = on_disk["heldout"]
    assert held["ppo"]["episodes"] == held["strombom"]["episodes"] == config.heldout
    layers, meta = read_actor_file(out / f"{stem}.pt")
    assert meta["observation"] == "rich" and meta["decision_interval"] == 3
    assert meta["reward"] == "shaped" and meta["architecture"] == [8, 64, 64, 3]
    assert [w.shape for w, _ in layers] == [(64, 8), (64, 64), (3, 64)]


def test_the_file_is_the_one_the_command_line_runs(trained, capsys):
    from shepherd2d.cli import main as cli_main

    out, _, _, config = trained
    path = out / f"{config.stem()}.pt"
    argv = ["episode", "--policy", f"sb3:{path}", "--episodes", "4", "--seed", "1000000000"]
    argv += ["--max-steps", "150", "--json", "--no-progress"]
    assert cli_main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    assert "sb3:" in json.dumps(printed)


@pytest.mark.slow
def test_training_is_seeded(tmp_path):
    config = PPOConfig(**{**TINY, "heldout": 0})
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    train(config, tmp_path / "a")
    train(config, tmp_path / "b")
    a, _ = read_actor_file(tmp_path / "a" / f"{config.stem()}.pt")
    b, _ = read_actor_file(tmp_path / "b" / f"{config.stem()}.pt")
    assert all(np.array_equal(x, y) for (x, _), (y, _) in zip(a, b, strict=True))


def test_training_leaves_nothing_in_the_temporary_directory(tmp_path, monkeypatch):
    """SB3's default logger makes a folder SB3-<date> in the temporary directory on every
    run; the training makes none (torch's own caches are torch's business)."""
    import tempfile

    scratch = tmp_path / "tmp"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    (tmp_path / "out").mkdir()
    train(PPOConfig(**{**TINY, "heldout": 0}), tmp_path / "out")
    assert [p.name for p in scratch.iterdir() if p.name.startswith("SB3-")] == []


# ---------------------------------------------------------------------- equivalence


def test_the_loaded_actor_chooses_as_the_sb3_model(trained, tmp_path):
    model = trained[2]
    path = tmp_path / "actor.pt"
    save_actor(path, actor_layers(model), {"observation": "rich", "decision_interval": 3})
    layers, _ = read_actor_file(path)
    env = ShepherdVectorEnv(16, observation="rich", max_steps=300)
    obs, _ = env.reset(seed=0)
    seen = []
    rng = np.random.default_rng(0)
    for _ in range(150):
        seen.append(obs)
        obs, *_ = env.step(rng.integers(0, 3, size=16))
    x = np.concatenate(seen)
    action, logits = sb3_actions(model, x)
    ours = actor_logits(layers, x)
    assert np.abs(ours - logits).max() < 1e-5  # float64 vs SB3's float32
    assert np.array_equal(ours.argmax(axis=1), action)


def test_run_by_episode_it_acts_as_in_the_env(trained):
    """The env (rich observation, decision interval 3) driven by the SB3 model, and
    ``run_episodes`` driven by the loaded file: the same episodes."""
    model = trained[2]
    env = ShepherdVectorEnv(6, observation="rich", decision_interval=3, max_steps=150)
    obs, info = env.reset(seed=21)
    seeds = [int(s) for s in info["seed"]]
    done = np.zeros(6, dtype=bool)
    steps = np.zeros(6, dtype=np.int64)
    success = np.zeros(6, dtype=bool)
    while not done.all():
        action, _ = model.predict(obs, deterministic=True)
        obs, _, term, trunc, info = env.step(np.asarray(action, dtype=np.int64))
        ended = ~done & (term | trunc)
        steps[ended], success[ended] = info["steps"][ended], term[ended]
        done |= ended
    policy = ActorPolicy(
        [(w.astype(np.float64), b.astype(np.float64)) for w, b in actor_layers(model)],
        {"observation": "rich", "decision_interval": 3},
    )
    metrics, _ = run_episodes(env.scenario, policy, seeds)
    assert [m.steps for m in metrics] == steps.tolist()
    assert [m.success for m in metrics] == success.tolist()
    chosen = [sum(getattr(m, b) for m in metrics) for b in ("drive", "collect", "rest")]
    assert sum(c > 0 for c in chosen) >= 2, chosen  # it chose, not one behaviour throughout


def test_decision_interval_holds_the_choice_by_hand():
    """A 2-input actor that collects when d_gcm_goal is above 0.3: held for 4 steps."""
    w0 = np.array([[1.0, 0.0]])
    layers = [(w0, np.array([-0.3])), (np.array([[-1.0], [1.0], [-5.0]]), np.zeros(3))]
    policy = ActorPolicy(layers, {"observation": "paper", "decision_interval": 4})
    from shepherd2d.world import World

    world = World(ShepherdVectorEnv(1).scenario, [0])
    chosen, due = [], []
    for _ in range(12):
        seen = world.observe()
        chosen.append(int(policy(seen).behaviour[0, 0]))
        due.append(int(policy.choose(seen)[0, 0]))
        world.step(np.array([[chosen[-1]]]))
    for t in range(12):
        assert chosen[t] == due[t - t % 4]


# ---------------------------------------------------------------------- safety


class Evil:
    def __reduce__(self):
        return (print, ("ran code from the file",))


def _payload(**changes):
    tensors = {
        "layer0.weight": torch.zeros(4, 2),
        "layer0.bias": torch.zeros(4),
        "layer1.weight": torch.zeros(3, 4),
        "layer1.bias": torch.zeros(3),
    }
    meta = {
        "architecture": [2, 4, 3],
        "activation": "softsign",
        "observation": "paper",
        "decision_interval": 1,
    }
    meta.update(changes.pop("meta", {}))
    tensors.update(changes.pop("tensors", {}))
    payload = {
        "format": ACTOR_FORMAT,
        "format_version": 1,
        "metadata": json.dumps(meta),
        "state_dict": tensors,
    }
    payload.update(changes)
    return payload


def test_a_good_hand_made_file_loads(tmp_path):
    path = tmp_path / "ok.pt"
    torch.save(_payload(), path)
    policy = get_policy(f"sb3:{path}")
    assert isinstance(policy, ActorPolicy) and policy.decision_interval == 1


@pytest.mark.parametrize(
    ("changes", "message"),
    [
        ({"tensors": {"layer0.weight": torch.zeros(4, 3)}}, "has shape (4, 3), expected (4, 2)"),
        (
            {"tensors": {"layer0.bias": torch.zeros(4, dtype=torch.float64)}},
            "expected torch.float32",
        ),
        ({"tensors": {"layer1.bias": torch.tensor([0.0, float("nan"), 0.0])}}, "non-finite"),
        ({"tensors": {"layer9.bias": torch.zeros(3)}}, "unexpected tensor 'layer9.bias'"),
        ({"meta": {"architecture": [2, 4, 5]}}, "5 outputs, expected 3"),
        ({"meta": {"architecture": [2, 4096, 3]}}, "architecture"),
        ({"meta": {"observation": "rich"}}, "2 inputs, but observation 'rich' has 8"),
        ({"meta": {"decision_interval": 0}}, "decision_interval 0"),
        ({"meta": {"activation": "tanh"}}, "activation 'tanh'"),
        ({"format": "shepherd2d-policy"}, "not a shepherd2d actor file"),
        ({"metadata": "[" * 100 + "]" * 100}, "nests 100 levels"),
    ],
)
def test_bad_files_are_refused_in_one_line(tmp_path, changes, message):
    path = tmp_path / "bad.pt"
    torch.save(_payload(**changes), path)
    with pytest.raises(PolicyError) as info:
        read_actor_file(path)
    assert message in str(info.value) and "\n" not in str(info.value)


def test_a_file_with_a_pickled_object_is_refused_without_running_it(tmp_path, capfd):
    path = tmp_path / "evil.pt"
    torch.save(_payload(tensors={"layer0.bias": Evil()}), path)
    with pytest.raises(PolicyError, match="refused: the file holds Python objects"):
        read_actor_file(path)
    plain = tmp_path / "plain.pkl"
    plain.write_bytes(pickle.dumps({"x": Evil()}))
    with pytest.raises(PolicyError, match="refused"):
        read_actor_file(plain)
    assert "ran code" not in capfd.readouterr().out


def test_an_sb3_zip_is_refused_and_the_cli_says_so_in_one_line(tmp_path, capsys):
    from shepherd2d.cli import main as cli_main

    path = tmp_path / "model.zip"
    path.write_bytes(b"PK\x03\x04 not an actor file")
    code = cli_main(["episode", "--policy", f"sb3:{path}", "--no-progress"])
    _one_line(code, capsys.readouterr().err, str(path), "corrupt")


def test_the_rich_actor_refuses_several_dogs():
    layers = [(np.zeros((3, 8)), np.zeros(3))]
    policy = ActorPolicy(layers, {"observation": "rich", "decision_interval": 1})
    from shepherd2d.world import World

    world = World(ShepherdVectorEnv(1).scenario.with_dogs(2), [0])
    with pytest.raises(PolicyError, match="rich observation of one dog; this world has 2"):
        policy(world.observe())


def test_the_noise_reading_reaches_the_env_and_the_file_names() -> None:
    from evolve.core.ppo import PPOConfig

    heading = PPOConfig(noise=0.5, noise_model="heading")
    assert heading.env_kwargs()["scenario"].model.noise_model == "heading"
    assert heading.stem() == "ppo-heading-noise-0.5"
    plain = PPOConfig(noise=0.5)
    assert plain.env_kwargs()["scenario"].model.noise_model == "displacement"
    assert plain.stem() == "ppo-noise-0.5"  # the shipped files' names


def test_an_unknown_noise_reading_is_one_line(tmp_path: Path) -> None:
    import subprocess
    import sys

    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "evolve.ppo",
            "--noise-model",
            "sideways",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--noise-model" in proc.stderr
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------------- files, folders, sizes


def test_an_actor_with_flipped_tensor_bytes_is_refused_by_its_crc(trained, tmp_path):
    import shutil

    out, _, _, config = trained
    path = tmp_path / "flipped.pt"
    shutil.copy(out / f"{config.stem()}.pt", path)
    flip_tensor_bytes(path, "archive/data/1")
    with pytest.raises(PolicyError, match="CRC-32") as info:
        read_actor_file(path)
    assert str(path) in str(info.value) and "\n" not in str(info.value)


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--baselines", "--out", "{tmp}/b"], ["--baselines and --out"]),
        (["--baselines", "--bench"], ["--baselines and --bench"]),
        (["--baselines", "--steps", "5000"], ["--steps: not used by --baselines"]),
        (["--baselines", "--envs", "8"], ["--envs: not used by --baselines"]),
        (["--bench", "--heldout", "10"], ["--heldout: not used by --bench"]),
        (["--bench", "--overwrite"], ["--overwrite"]),
        (["--envs", "100000"], ["--envs", "GB"]),
        (["--heldout", "100000"], ["--heldout", "GB"]),
        (["--n-steps", "100000", "--envs", "1000"], ["--n-steps x --envs", "rollout"]),
    ],
)
def test_options_one_overrides_or_sizes_no_machine_holds_are_refused_first(
    argv, words, capsys, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    code = ppo_main([a.format(tmp=tmp_path) for a in argv])
    _one_line(code, capsys.readouterr().err, *words)
    assert list(tmp_path.iterdir()) == []  # no folder made, nothing written


def test_a_run_writes_to_its_default_folder_and_never_over_a_finished_one(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.chdir(tmp_path)
    argv = ["--steps", "30", "--envs", "2", "--n-steps", "4", "--batch-size", "8",
            "--heldout", "1", "--max-steps", "20", "--seed", "3"]  # fmt: skip
    assert ppo_main(argv) == 0, capsys.readouterr().err
    folder = tmp_path / "runs" / "ppo-noise-0.0-seed-3"
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["ppo-noise-0.0.csv", "ppo-noise-0.0.json", "ppo-noise-0.0.pt"]
    assert f"wrote {Path('runs') / 'ppo-noise-0.0-seed-3'}/" in capsys.readouterr().out
    before = {n: (folder / n).read_bytes() for n in names}
    relative = str(Path("runs") / "ppo-noise-0.0-seed-3")
    _one_line(ppo_main(argv), capsys.readouterr().err, relative, "holds a run", "--overwrite")
    assert {n: (folder / n).read_bytes() for n in names} == before
    (folder / "ppo-noise-0.0.json").unlink()  # an unfinished run: no metrics
    _one_line(ppo_main(argv), capsys.readouterr().err, "unfinished", "--overwrite")
    assert ppo_main([*argv, "--overwrite"]) == 0
    assert sorted(p.name for p in folder.iterdir()) == names


def test_without_a_terminal_progress_is_a_plain_line_per_rollout(tmp_path, capsys):
    argv = ["--steps", "30", "--envs", "2", "--n-steps", "4", "--batch-size", "8",
            "--heldout", "0", "--max-steps", "20", "--out", str(tmp_path / "o")]  # fmt: skip
    assert ppo_main(argv) == 0
    err = capsys.readouterr().err
    assert "\r" not in err and err.count("env-steps") == len(err.strip().splitlines()) >= 1


def test_bench_without_out_says_it_keeps_nothing(tmp_path, monkeypatch, capsys):
    import evolve.cli.ppo as cli

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(cli, "train", lambda config, out, **kw: {"training": {}, "seen": out})
    monkeypatch.setattr(cli, "format_report", lambda report: f"out {report['seen']}")
    assert ppo_main(["--bench"]) == 0
    captured = capsys.readouterr()
    assert "nothing is kept" in captured.err and captured.out.strip() == "out None"
    assert list(tmp_path.iterdir()) == []


def flip_tensor_bytes(path: Path, record: str) -> None:
    """Flip two bytes in the middle of a tensor record of a ``torch.save`` zip (the file
    still unpickles: ``torch.load`` reads the bytes without their CRC)."""
    import zipfile

    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.getinfo(record)
    at = info.header_offset
    start = at + 30 + int.from_bytes(data[at + 26 : at + 28], "little")
    start += int.from_bytes(data[at + 28 : at + 30], "little")
    middle = start + info.compress_size // 2
    data[middle] ^= 0x5A
    data[middle + 1] ^= 0x33
    path.write_bytes(bytes(data))
