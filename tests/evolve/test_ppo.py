"""PPO beside the GA (evolve.ppo) and its actor files (policies.actor, ``sb3:PATH``).

Config and flag errors; a tiny training run that writes valid files; the loader's safety
(a pickled object is refused, every tensor checked) and its equivalence with the SB3
model (the same actions, and the same episodes when ``run_episodes`` drives it with the
decision interval and the rich observation it was trained with).  The new actions
(``--action parametric|velocity`` on ``--observation flock``): bad combinations refused
in one line, a tiny velocity run reproducible to the byte, each action form's saved actor
deciding as the model's deterministic action and acting as in the env, a velocity rung in
the ladder; the potential reward (``--reward potential``) against a hand computation.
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
        ({"action": "jump"}, "action"),
        ({"action": "velocity"}, "action"),  # the rich observation: no paddock axes
        ({"action": "parametric", "observation": "paper"}, "action"),
        ({"observation": "sonar"}, "observation"),
        ({"reward": "potent"}, "reward"),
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


@pytest.mark.slow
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


@pytest.mark.slow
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


# ---------------------------------------------------------------------- the new actions

BOX = {"observation": "flock", "reward": "potential"}
"""What a direct-control run trains on (a Box action needs the flock observation)."""


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["--action", "velocity"], ["--action", "velocity needs the flock observation"]),
        (["--action", "parametric", "--observation", "rich"], ["--action", "--observation flock"]),
        (["--action", "teleport"], ["--action", "teleport"]),
        (["--baselines", "--action", "velocity", "--observation", "flock"],
         ["--action: not used by --baselines"]),
        (["--reward", "bonus"], ["--reward", "bonus"]),
    ],
)  # fmt: skip
def test_bad_action_flags_are_one_line_exit_2_and_write_nothing(
    argv, words, capsys, tmp_path, monkeypatch
):
    monkeypatch.chdir(tmp_path)
    _one_line(ppo_main(argv), capsys.readouterr().err, *words)
    assert list(tmp_path.iterdir()) == []


def test_the_action_form_names_the_files_and_the_default_stays():
    assert PPOConfig().stem() == "ppo-noise-0.0" and PPOConfig().action == "select"
    assert PPOConfig(action="velocity", **BOX).stem() == "ppo-velocity-noise-0.0"
    heading = PPOConfig(action="parametric", noise_model="heading", noise=0.5, **BOX)
    assert heading.stem() == "ppo-parametric-heading-noise-0.5"
    assert PPOConfig(action="velocity", **BOX).env_kwargs()["reward"] == "paper"  # + shaping


def test_a_box_rollout_is_counted_with_its_action_entries():
    from evolve.core.config import BudgetError

    # 19 + 8 + 1 = 28 float32 a decision for velocity, 27 for the selector on the flock:
    # 9700 x 4000 decisions take 4.19 GB, and 4.35 GB with velocity's second entry
    fits = {"n_steps": 9700, "envs": 4000}
    PPOConfig(observation="flock", batch_size=512, **fits).check_costs()
    with pytest.raises(BudgetError):
        PPOConfig(action="velocity", observation="flock", batch_size=512, **fits)


@pytest.fixture(scope="module")
def velocity_run(tmp_path_factory):
    """A tiny direct-control run (velocity, flock, potential) and its folder."""
    out = tmp_path_factory.mktemp("ppo-velocity")
    config = PPOConfig(**{**TINY, **BOX, "action": "velocity"})
    return out, train(config, out), config


def test_a_tiny_velocity_run_writes_an_actor_that_says_what_it_is(velocity_run):
    out, report, config = velocity_run
    _, meta = read_actor_file(out / f"{config.stem()}.pt")
    assert (meta["action"], meta["observation"], meta["n_dogs"]) == ("velocity", "flock", 1)
    assert meta["reward"] == "potential" and meta["config"]["action"] == "velocity"
    assert meta["architecture"] == [19, 64, 64, 2]
    held = report["heldout"]  # evaluated from the saved file
    assert held["ppo"]["episodes"] == config.heldout


def _strip_seconds(text: str) -> str:
    rows = list(csv.DictReader(io.StringIO(text)))
    return json.dumps([{k: v for k, v in r.items() if k != "seconds"} for r in rows])


def test_a_seeded_velocity_run_is_reproducible_to_the_byte(velocity_run, tmp_path):
    out, report, config = velocity_run
    again = tmp_path / "again"
    again.mkdir()
    second = train(config, again)
    stem = config.stem()
    assert (again / f"{stem}.pt").read_bytes() == (out / f"{stem}.pt").read_bytes()
    first_curve = (out / f"{stem}.csv").read_text()
    assert _strip_seconds((again / f"{stem}.csv").read_text()) == _strip_seconds(first_curve)
    assert second["heldout"] == report["heldout"]
    assert second["training"]["env_steps"] == report["training"]["env_steps"]


def _model(action: str, tmp_path: Path) -> tuple:
    """An SB3 model of ``action`` on the flock observation (a few hundred steps of
    learning, then random actor weights large enough to spread its actions), its config
    and its saved actor."""
    from policies.actor import save_actor as save

    config = PPOConfig(**{**TINY, **BOX, "action": action})
    env = make_vec_env(config)
    model = make_model(config, env)
    model.learn(total_timesteps=128)
    gen = torch.Generator().manual_seed(1)
    with torch.no_grad():
        first = model.policy.mlp_extractor.policy_net[0]
        first.weight.copy_(torch.randn(first.weight.shape, generator=gen) * 5.0)
        head = model.policy.action_net
        head.weight.copy_(torch.randn(head.weight.shape, generator=gen) * 2.0)
    meta = {"observation": "flock", "action": action, "decision_interval": 3, "n_dogs": 1}
    path = tmp_path / f"{action}.pt"
    save(path, actor_layers(model), meta)
    return model, config, path


@pytest.mark.parametrize("action", ["select", "parametric", "velocity"])
def test_the_saved_actor_decides_as_the_model_s_deterministic_action(action, tmp_path):
    """On the states of real episodes: the file's policy sees the env's observation bit
    for bit, its action is the model's deterministic one (to float32 rounding), and its
    decision is the one the env makes of the model's action."""
    from shepherd2d.envs.core import mode_decision

    model, config, path = _model(action, tmp_path)
    policy = get_policy(f"sb3:{path}")
    env = ShepherdVectorEnv(16, **{**config.env_kwargs(), "max_steps": 300})
    obs, _ = env.reset(seed=3)
    seen_codes = set()
    for _ in range(40):
        seen = env.world.observe()
        assert np.array_equal(policy.inputs(seen)[:, 0], obs)
        theirs, _ = model.predict(obs, deterministic=True)
        ours = policy.choose(seen)[:, 0]
        if action == "select":
            assert np.array_equal(ours, theirs)
            given = np.asarray(theirs, dtype=np.int64)
        else:
            assert np.abs(ours - theirs).max() < 1e-5
            given = np.asarray(theirs, dtype=np.float64)
        mine = policy.decide(seen, ours[:, None])
        env_s = mode_decision(action, given[:, None], env.world)
        assert np.array_equal(mine.behaviour, env_s.behaviour)
        seen_codes |= set(mine.behaviour.ravel().tolist())
        for field in ("collect_index", "drive_angle", "velocity"):
            a, b = getattr(mine, field), getattr(env_s, field)
            if action == "select" and field == "collect_index":
                continue  # the env's None is the furthest, the actor's obs.furthest
            assert (a is None) == (b is None), field
            if a is not None:
                assert np.allclose(a, b, atol=1e-5, rtol=0), field
        obs, *_ = env.step(given.astype(np.float32) if action != "select" else given)
    if action == "parametric":
        assert len(seen_codes) >= 2  # the scores chose, not one behaviour throughout


@pytest.mark.parametrize("action", ["parametric", "velocity"])
def test_run_by_episode_a_box_actor_acts_as_in_the_env(action, tmp_path):
    """The env driven by the actor's own actions (decision interval 3) and
    ``run_episodes`` driven by the loaded file: the same episodes, metric for metric."""
    _, config, path = _model(action, tmp_path)
    policy = get_policy(f"sb3:{path}")
    kwargs = {**config.env_kwargs(), "max_steps": 90}
    env = ShepherdVectorEnv(5, **kwargs)
    _, info = env.reset(seed=8)
    seeds = [int(s) for s in info["seed"]]
    done = np.zeros(5, dtype=bool)
    finished: list = [None] * 5
    while not done.all():
        actions = policy.choose(env.world.observe())[:, 0]
        _, _, term, trunc, info = env.step(actions)
        for i in np.flatnonzero(~done & (term | trunc)):
            finished[i] = info["metrics"][i]
        done |= term | trunc
    metrics, _ = run_episodes(env.scenario, get_policy(f"sb3:{path}"), seeds)
    assert [m.to_dict() for m in metrics] == finished
    # the actor's actions varied: the dogs went their own ways, or chose differently
    assert len({(m.drive, m.collect, m.rest, m.dog_path) for m in metrics}) > 1


def test_a_velocity_rung_runs_in_the_ladder(velocity_run, tmp_path, capsys):
    """``evolve-learners`` takes the actor by its policy spec alone; its cells are counted
    by the up-front checks like any rung's."""
    from evolve.cli.learners import main as ladder_main

    out = velocity_run[0]
    rung = f"v=sb3:{out}/ppo-velocity-noise-{{noise}}.pt"
    argv = ["--learner", rung, "--noise-levels", "0", "--readings", "displacement",
            "--episodes", "2", "--max-steps", "30", "--workers", "1", "--no-figure"]  # fmt: skip
    assert ladder_main([*argv, "--out", str(tmp_path / "ladder")]) == 0, capsys.readouterr().err
    rows = list(csv.DictReader((tmp_path / "ladder" / "learners.csv").open()))
    assert [(r["learner"], float(r["noise"])) for r in rows] == [("v", 0.0)]
    capsys.readouterr()
    code = ladder_main([*argv, "--dogs", "2", "--out", str(tmp_path / "two")])
    _one_line(code, capsys.readouterr().err, "flock observation of one dog", "2 dogs")
    assert not (tmp_path / "two").exists()  # refused before anything was written


# ---------------------------------------------------------------------- the potential reward


def hand_potential(world) -> np.ndarray:
    """Phi of every episode, by hand: -10 (|GCM - goal| + max(0, max_i |s_i - GCM| - f_N))
    / diagonal from the true sheep (open ground: the route is the straight line)."""
    sc = world.scenario
    out = []
    for sheep in world.sheep:
        gcm = sheep.mean(axis=0)
        far = max(float(np.hypot(*(s - gcm))) for s in sheep)
        route = float(np.hypot(*(gcm - np.asarray(sc.goal))))
        out.append(-10.0 * (route + max(0.0, far - sc.f_n)) / sc.diagonal)
    return np.array(out)


def _paired(gamma: float, **kwargs):
    from gymnasium.vector import AutoresetMode

    from evolve.core.shaping import PotentialShapedVectorEnv

    mode = kwargs.pop("autoreset_mode", AutoresetMode.NEXT_STEP)
    paper = ShepherdVectorEnv(3, autoreset_mode=mode, **kwargs)
    shaped = PotentialShapedVectorEnv(3, autoreset_mode=mode, gamma=gamma, **kwargs)
    return paper, shaped


@pytest.mark.parametrize(
    "scenario",
    [
        {"max_steps": 24, "decision_interval": 3},  # truncated after 8 decisions
        {"max_steps": 24, "decision_interval": 3, "spawn": [[2.0, 2.0], [16.0, 16.0]]},  # success
    ],
)
def test_the_potential_reward_telescopes_to_discounted_phi_differences(scenario):
    """Per decision ``r = r_paper + gamma Phi(s') - Phi(s)``, Phi by hand, 0 at success;
    over the episode the discounted shaped return is the paper's plus ``gamma^T Phi(s_T)
    - Phi(s_0)``."""
    gamma = 0.9
    paper, shaped = _paired(gamma, **scenario)
    paper.reset(seed=5)
    shaped.reset(seed=5)
    rng = np.random.default_rng(0)
    phi0 = hand_potential(shaped.world)
    before = phi0.copy()
    done = np.zeros(3, dtype=bool)
    returns = {"paper": np.zeros(3), "shaped": np.zeros(3)}
    end_phi = np.zeros(3)
    t = 0
    while not done.all():
        actions = rng.integers(0, 3, size=3)
        _, r_paper, term, trunc, _ = paper.step(actions)
        _, r_shaped, term2, trunc2, _ = shaped.step(actions)
        assert np.array_equal(term, term2) and np.array_equal(trunc, trunc2)
        after = np.where(term, 0.0, hand_potential(shaped.world))
        live = ~done
        expected = r_paper + gamma * after - before
        assert np.allclose(r_shaped[live], expected[live], rtol=0, atol=1e-12)
        returns["paper"][live] += gamma**t * r_paper[live]
        returns["shaped"][live] += gamma**t * r_shaped[live]
        ended = live & (term | trunc)
        end_phi[ended] = (gamma ** (t + 1) * after)[ended]
        done |= ended
        before = after
        t += 1
    telescoped = returns["paper"] + end_phi - phi0
    assert np.allclose(returns["shaped"], telescoped, rtol=0, atol=1e-12)
    if "spawn" in scenario:
        assert (end_phi == 0.0).all() and t == 1  # the flock starts home: success at once
    else:
        assert (end_phi < 0.0).all() and t == 8


def test_the_potential_of_a_restarted_episode_is_its_new_start():
    """SB3's autoreset (SAME_STEP): an episode restarted in the step it ended scores its
    next step from the new start's Phi -- by hand, and the same rewards as the NEXT_STEP
    env's less its restart steps (every episode is cut at 4 decisions, so a restart step
    restarts them all: reward 0, the actions ignored)."""
    from gymnasium.vector import AutoresetMode

    gamma, kwargs = 0.95, {"max_steps": 12, "decision_interval": 3}
    _, same = _paired(gamma, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs)
    paper, nxt = _paired(gamma, autoreset_mode=AutoresetMode.NEXT_STEP, **kwargs)
    for env in (same, paper, nxt):
        env.reset(seed=2)
    before = hand_potential(nxt.world)
    rng = np.random.default_rng(4)
    restart = np.zeros(3, dtype=bool)
    for _ in range(10):  # 2.5 episodes of 4 decisions each
        actions = rng.integers(0, 3, size=3)
        _, r_same, *_ = same.step(actions)
        if restart.any():  # the NEXT_STEP env spends a step on the restart
            assert restart.all()
            paper.step(actions)
            _, r_restart, *_ = nxt.step(actions)
            assert (r_restart == 0.0).all()
            before = hand_potential(nxt.world)  # the new episodes' start
        _, r_paper, *_ = paper.step(actions)
        _, r_next, term, trunc, _ = nxt.step(actions)
        after = np.where(term, 0.0, hand_potential(nxt.world))
        assert np.allclose(r_next, r_paper + gamma * after - before, rtol=0, atol=1e-12)
        assert np.array_equal(r_same, r_next)
        before, restart = after, term | trunc
    assert np.array_equal(hand_potential(same.world), hand_potential(nxt.world))
