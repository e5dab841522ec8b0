"""R2ZeroConfig: the one list of R2Zero's hyperparameters, their defaults and checks, and what is built from it."""

from __future__ import annotations

import argparse
import inspect

import pytest

from sb3_r2.experiments.train import add_arguments, config_from_args
from sb3_r2.r2zero import R2Zero
from sb3_r2.r2zero.config import DEFAULTS, R2ZeroConfig, check_setting


def test_r2zero_takes_every_setting_with_the_config_default():
    params = inspect.signature(R2Zero.__init__).parameters
    assert {name: params[name].default for name in R2ZeroConfig.names()} == DEFAULTS.as_dict()


def test_train_flags_are_generated_from_the_config():
    p = argparse.ArgumentParser()
    add_arguments(p)
    args = p.parse_args(["--total-timesteps", "1", "--save", "m.zip"])
    assert config_from_args(args) == DEFAULTS.as_dict()
    args = p.parse_args(["--total-timesteps", "1", "--save", "m.zip", "--simulations", "7", "--search", "gumbel"])
    assert config_from_args(args)["n_simulations"] == 7 and config_from_args(args)["search"] == "gumbel"


@pytest.mark.parametrize(
    ("name", "value", "message"),
    [
        ("percentile", 100, "percentile must be a number in (0, 100)"),
        ("percentile", True, "percentile must be a number in (0, 100)"),
        ("n_simulations", 0, "n_simulations must be an integer >= 1"),
        ("gradient_steps", -1, "gradient_steps must be an integer >= 0"),
        ("batch_size", 2.0, "batch_size must be an integer >= 1"),
        ("c_puct", 0, "c_puct must be a positive number"),
        ("dirichlet_fraction", 1.5, "dirichlet_fraction must be in [0, 1]"),
        ("temperature", -1, "temperature must be >= 0"),
        ("search", "beam", "search must be one of 'puct', 'gumbel'"),
        ("max_considered_actions", 0, "max_considered_actions must be an integer >= 1"),
        ("gumbel_scale", -0.5, "gumbel_scale must be a finite number >= 0"),
        ("gumbel_scale", float("inf"), "gumbel_scale must be a finite number >= 0"),
        ("n_threads", 0, "n_threads must be an integer >= 1"),
    ],
)
def test_one_check_per_setting_in_the_config_and_in_r2zero(name, value, message):
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)").replace("[", r"\[")):
        check_setting(name, value)
    with pytest.raises(ValueError, match=message.split(" must")[0]):
        R2Zero("SetPolicy", None, device="cpu", _init_setup_model=False, **{name: value})


def test_r2zero_stores_the_search_settings():
    model = R2Zero("SetPolicy", None, device="cpu", _init_setup_model=False, search="gumbel", max_considered_actions=4)
    assert (model.search, model.max_considered_actions, model.gumbel_scale) == ("gumbel", 4, 1.0)
    assert check_setting("percentile", None) is None and check_setting("n_threads", None) is None


def test_the_settings_are_read_only_properties_of_the_model_config():
    model = R2Zero("SetPolicy", "sb3_r2:BinPack2D-v0", n_simulations=7, c_puct=2, n_threads=None, device="cpu")
    assert isinstance(model.config, R2ZeroConfig)
    for name in R2ZeroConfig.names():
        assert getattr(model, name) == getattr(model.config, name), name
        assert name == "learning_rate" or name not in vars(model), name  # one copy: the config's
    assert model.n_simulations == 7 and model.c_puct == 2.0 and isinstance(model.c_puct, float)
    with pytest.raises(AttributeError):
        model.n_simulations = 8
    model.config.n_simulations = 9  # a copy: the model's settings do not change
    assert model.n_simulations == 7


@pytest.mark.parametrize("overrides", [{}, {"n_workers": 2, "n_threads": None}])
def test_saving_writes_each_setting_as_its_own_key_and_loading_reads_them(tmp_path, overrides):
    import json
    import zipfile

    model = R2Zero("SetPolicy", "sb3_r2:BinPack2D-v0", n_simulations=7, percentile=None, gumbel_scale=0.5, device="cpu")
    model.save(tmp_path / "m.zip")
    with zipfile.ZipFile(tmp_path / "m.zip") as z:
        data = json.loads(z.read("data"))
    assert "_config" not in data
    assert {name: data[name] for name in R2ZeroConfig.names()} == model.config.as_dict()
    loaded = R2Zero.load(tmp_path / "m.zip", device="cpu", **overrides)
    assert loaded.config.as_dict() == {**model.config.as_dict(), **overrides}
    assert loaded.reward_buffer.percentile is None  # the model was built from the loaded settings
    loaded.save(tmp_path / "again.zip")
    with zipfile.ZipFile(tmp_path / "again.zip") as z:
        again = json.loads(z.read("data"))
    assert set(again) == set(data)
    assert {k: again[k] for k in R2ZeroConfig.names()} == {k: data[k] for k in R2ZeroConfig.names()} | overrides
