"""R2Zero's search settings (search, max_considered_actions, gumbel_scale): validation, saving, solve, the CLI flags."""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th

import sb3_r2
from sb3_r2 import R2Zero
from sb3_r2.baselines import GUMBEL_DEFAULT_SIMULATIONS, SolveOptions, runner
from sb3_r2.envs.instances import load_instances
from sb3_r2.experiments import cli

th.set_num_threads(1)

MODELS = Path(sb3_r2.__file__).parent / "models"


def tiny(n_items: int = 4, **kwargs) -> R2Zero:
    env = gym.make("sb3_r2:BinPack2D-v0", n_items=n_items)
    settings = {
        "n_simulations": 4,
        "episodes_per_iteration": 4,
        "n_parallel_games": 4,
        "gradient_steps": 2,
        "batch_size": 8,
        "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
        "seed": 0,
        "device": "cpu",
    }
    return R2Zero("SetPolicy", env, **{**settings, **kwargs})


def test_defaults():
    model = tiny()
    assert (model.search, model.max_considered_actions, model.gumbel_scale) == ("puct", 16, 1.0)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        ({"search": "alphazero"}, "search must be one of 'puct', 'gumbel'"),
        ({"search": None}, "search must be"),
        ({"max_considered_actions": 0}, "max_considered_actions must be an integer >= 1"),
        ({"max_considered_actions": 2.5}, "max_considered_actions"),
        ({"max_considered_actions": True}, "max_considered_actions"),
        ({"gumbel_scale": -0.5}, "gumbel_scale must be a finite number >= 0"),
        ({"gumbel_scale": float("nan")}, "gumbel_scale"),
        ({"gumbel_scale": float("inf")}, "gumbel_scale"),
        ({"gumbel_scale": "1"}, "gumbel_scale"),
    ],
)
def test_bad_settings_are_one_value_error(kwargs, match):
    with pytest.raises(ValueError, match=match):
        tiny(**kwargs)


def _rewrite_data(path: Path, edit) -> None:
    """Rewrite the JSON ``data`` entry of a saved model zip with ``edit(data)``."""
    with zipfile.ZipFile(path) as z:
        entries = {name: z.read(name) for name in z.namelist()}
    data = json.loads(entries["data"])
    edit(data)
    entries["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as z:
        for name, blob in entries.items():
            z.writestr(name, blob)


def test_settings_are_saved_and_loaded(tmp_path):
    model = tiny(search="gumbel", max_considered_actions=4, gumbel_scale=0.5)
    model.save(tmp_path / "m.zip")
    data = json.loads(zipfile.ZipFile(tmp_path / "m.zip").read("data"))
    assert (data["search"], data["max_considered_actions"], data["gumbel_scale"]) == ("gumbel", 4, 0.5)
    loaded = R2Zero.load(tmp_path / "m.zip", device="cpu")
    assert (loaded.search, loaded.max_considered_actions, loaded.gumbel_scale) == ("gumbel", 4, 0.5)
    warm = R2Zero.warm_start(tmp_path / "m.zip", gym.make("sb3_r2:BinPack2D-v0", n_items=6), device="cpu")
    assert (warm.search, warm.max_considered_actions) == ("gumbel", 4)
    assert R2Zero.warm_start(tmp_path / "m.zip", gym.make("sb3_r2:BinPack2D-v0", n_items=6), search="puct").search == "puct"


def test_a_model_saved_before_the_settings_loads_as_puct(tmp_path):
    path = tmp_path / "old.zip"
    tiny().save(path)

    def drop(data):
        for key in ("search", "max_considered_actions", "gumbel_scale"):
            del data[key]

    _rewrite_data(path, drop)
    model = R2Zero.load(path, device="cpu")
    assert (model.search, model.max_considered_actions, model.gumbel_scale) == ("puct", 16, 1.0)


@pytest.mark.parametrize("name", ["binpack2d_10", "binpack3d_10", "supervised2d_10", "supervised3d_10"])
def test_the_shipped_models_load_as_puct(name):
    model = R2Zero.load(MODELS / f"{name}.zip", device="cpu")
    assert (model.search, model.max_considered_actions, model.gumbel_scale) == ("puct", 16, 1.0)


@pytest.mark.parametrize(
    "key,value", [("search", "mcts"), ("max_considered_actions", 0), ("gumbel_scale", -1.0), ("search", 3)]
)
def test_a_bad_saved_setting_is_refused_in_one_line(tmp_path, key, value):
    path = tmp_path / "bad.zip"
    tiny().save(path)
    _rewrite_data(path, lambda data: data.__setitem__(key, value))
    with pytest.raises(ValueError, match=f"bad setting.*{key}") as e:
        R2Zero.load(path, device="cpu")
    assert "\n" not in str(e.value)


def test_solve_checks_its_search_arguments():
    model = tiny(5)
    items = np.array([[2, 3], [3, 1], [1, 1], [4, 2], [2, 2]])
    with pytest.raises(ValueError, match="search must be"):
        model.solve(items, n_simulations=4, search="bfs")
    with pytest.raises(ValueError, match="max_considered_actions"):
        model.solve(items, n_simulations=4, max_considered_actions=0)
    default = model.solve(items, n_simulations=6)
    puct = model.solve(items, n_simulations=6, search="puct", max_considered_actions=2)  # m: unused by PUCT
    assert default["actions"] == puct["actions"] and default["reward"] == puct["reward"]


# ---------------------------------------------------------------- command line


def _solve_args(*flags: str) -> list[str]:
    return ["solve", "--instances", "unused.json", "--out", "unused-out.json", *flags]


@pytest.mark.parametrize(
    "flags,needle",
    [
        (["--method", "lego", "--search", "gumbel"], "--search applies to --method r2 only"),
        (["--method", "mcts", "--search", "puct"], "not mcts"),
        (["--method", "r2-net", "--max-considered-actions", "4"], "--max-considered-actions applies to --method r2 only"),
        (["--method", "r2", "--search", "puct", "--max-considered-actions", "4"], "applies to --search gumbel"),
    ],
)
def test_solve_refuses_search_flags_where_they_do_nothing(flags, needle, one_line_error):
    assert cli.main(_solve_args(*flags)) == 2
    one_line_error(needle)


@pytest.mark.parametrize(
    "flags", [["--method", "r2", "--search", "alphazero"], ["--method", "r2", "--max-considered-actions", "0"]]
)
def test_solve_rejects_bad_search_values(flags, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(_solve_args(*flags))
    assert e.value.code == 2 and "Traceback" not in capsys.readouterr().err


@pytest.mark.parametrize(
    "flags,expected",
    [
        ([], (56, None, None)),  # the mixed search's 3D default, polished at fewer simulations
        (["--search", "puct"], (56, "puct", None)),
        (["--polish-iters", "0"], (64, None, None)),  # unpolished: the mixed search's own count
        (["--rollout-mix", "0"], (300, None, None)),  # the paper's search
        (["--rollout-mix", "0", "--search", "gumbel"], (GUMBEL_DEFAULT_SIMULATIONS, "gumbel", None)),
        (["--search", "gumbel", "--simulations", "7", "--max-considered-actions", "3"], (7, "gumbel", 3)),
        (["--simulations", "9"], (9, None, None)),
    ],
)
def test_solve_options_from_the_flags(flags, expected):
    from sb3_r2.baselines import method_defaults

    args = cli.build_parser().parse_args(_solve_args("--method", "r2", *flags))
    given = cli.options_from_args(args)
    assert given.simulations == (None if "--simulations" not in flags else int(flags[flags.index("--simulations") + 1]))
    opts = method_defaults("r2", given, dim=3)  # unset settings are filled where the method runs
    assert (opts.simulations, opts.search, opts.max_considered_actions) == expected


def test_the_header_of_a_puct_run_is_unchanged(tmp_path, instances_file, monkeypatch):
    """Unset search options stay out of the partial file's header: a run resumes across the upgrade."""
    seen = []
    real = runner.open_appended_solutions

    def spy(part, dim, run):
        seen.append(run)
        return real(part, dim, run)

    monkeypatch.setattr(runner, "open_appended_solutions", spy)
    runner.solve_to_file(tmp_path / "a.json", load_instances(instances_file), "lego", SolveOptions())
    runner.solve_to_file(tmp_path / "b.json", load_instances(instances_file), "lego", SolveOptions(search="gumbel"))
    assert "search" not in seen[0]["options"] and "max_considered_actions" not in seen[0]["options"]
    assert seen[1]["options"]["search"] == "gumbel"


@pytest.mark.parametrize(
    "flags", [["--search", "bfs"], ["--max-considered-actions", "0"], ["--gumbel-scale", "-1"], ["--gumbel-scale", "nan"]]
)
def test_train_rejects_bad_search_flags(flags, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["train", "--total-timesteps", "4", "--save", "unused.zip", *flags])
    assert e.value.code == 2 and "Traceback" not in capsys.readouterr().err


def test_train_passes_the_search_settings(tmp_path):
    path = tmp_path / "m.zip"
    flags = ["--n-items", "3", "--simulations", "2", "--episodes-per-iteration", "2", "--n-parallel-games", "2"]
    flags += ["--gradient-steps", "1", "--embed-dim", "8", "--head-dim", "8", "--verbose", "0", "--checkpoint-every", "0"]
    flags += ["--search", "puct", "--max-considered-actions", "5", "--gumbel-scale", "0.25"]
    assert cli.main(["train", "--total-timesteps", "6", "--save", str(path), *flags]) == 0
    model = R2Zero.load(path, device="cpu")
    assert (model.search, model.max_considered_actions, model.gumbel_scale) == ("puct", 5, 0.25)
