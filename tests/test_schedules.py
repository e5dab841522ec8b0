"""SB3's and the zoo's learning-rate schedules are saved as plain JSON, so the model loads without unpickling
(sb3_r2/common/schedules.py); any other callable stays pickled and needs trust."""

from __future__ import annotations

import io
import json
import warnings
import zipfile

import gymnasium as gym
import pytest
import torch as th
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common import save_util
from stable_baselines3.common.utils import (
    ConstantSchedule,
    FloatSchedule,
    LinearSchedule,
    constant_fn,
    get_linear_fn,
    get_schedule_fn,
)

from sb3_r2 import R2Zero
from sb3_r2.common.schedules import SimpleLinearSchedule, schedule_from_spec, schedule_to_spec
from sb3_r2.common.serialization import FORMAT_KEY, UnsafeFileError, serialized_keys
from sb3_r2.experiments.cli import main

th.set_num_threads(1)

TINY = {
    "n_simulations": 2,
    "episodes_per_iteration": 4,
    "n_parallel_games": 4,
    "gradient_steps": 2,
    "batch_size": 8,
    "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
}
PROGRESS = (1.0, 0.9, 0.55, 0.3, 0.01, 0.0)


def _deprecated(factory, *args):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # SB3 deprecates these functions, but old scripts still call them
        return factory(*args)


def _zoo_lin(value: str):
    from rl_zoo3.exp_manager import ExperimentManager

    # the zoo's own parsing of a hyperparameter file's "lin_1e-3"
    return ExperimentManager._preprocess_schedules({"learning_rate": f"lin_{value}"})["learning_rate"]


SCHEDULES = {
    "LinearSchedule": lambda: LinearSchedule(1e-3, 1e-4, 1.0),
    "LinearSchedule(end_fraction=0.3)": lambda: LinearSchedule(2e-3, 0.0, 0.3),
    "ConstantSchedule": lambda: ConstantSchedule(3e-4),
    "FloatSchedule": lambda: FloatSchedule(LinearSchedule(1e-3, 1e-4, 0.5)),
    "get_linear_fn": lambda: _deprecated(get_linear_fn, 1e-3, 1e-5, 0.8),
    "constant_fn": lambda: _deprecated(constant_fn, 5e-4),
    "get_schedule_fn": lambda: _deprecated(get_schedule_fn, _deprecated(get_linear_fn, 1e-3, 0.0, 1.0)),
    "zoo lin_1e-3": lambda: _zoo_lin("1e-3"),
    "SimpleLinearSchedule": lambda: SimpleLinearSchedule(1e-3),
}


@pytest.fixture
def no_unpickling(monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("something was unpickled")

    monkeypatch.setattr(save_util.cloudpickle, "loads", refuse)


def _env():
    return gym.make("sb3_r2:BinPack2D-v0", n_items=4)


def _saved(tmp_path, learning_rate) -> tuple[R2Zero, str]:
    model = R2Zero("SetPolicy", _env(), seed=0, device="cpu", learning_rate=learning_rate, **TINY)
    model.learn(8)
    path = str(tmp_path / "m.zip")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "... is pickled" warning
        model.save(path)
    return model, path


@pytest.mark.parametrize("name", sorted(SCHEDULES))
def test_a_schedule_saves_as_json_and_loads_without_trust(name, tmp_path, no_unpickling):
    model, path = _saved(tmp_path, SCHEDULES[name]())
    raw = json.loads(zipfile.ZipFile(path).read("data"))
    assert "learning_rate" in raw[FORMAT_KEY]
    loaded = R2Zero.load(path, env=_env(), device="cpu")
    for p in PROGRESS:  # the very same rates, to the last bit
        assert loaded.learning_rate(p) == model.learning_rate(p), p
        assert loaded.lr_schedule(p) == model.lr_schedule(p), p
    loaded.learn(8, reset_num_timesteps=False)  # trains on, the optimiser at the schedule's rate
    assert loaded.policy.optimizer.param_groups[0]["lr"] == loaded.lr_schedule(loaded._current_progress_remaining)


def test_warm_start_keeps_the_schedule(tmp_path, no_unpickling):
    _, path = _saved(tmp_path, LinearSchedule(1e-3, 1e-4, 0.5))
    model = R2Zero.warm_start(path, gym.make("sb3_r2:BinPack2D-v0", n_items=6), device="cpu")
    assert isinstance(model.learning_rate, LinearSchedule)
    assert model.learning_rate(0.75) == LinearSchedule(1e-3, 1e-4, 0.5)(0.75)


def test_the_zoo_schedule_is_the_zoos_class_again(tmp_path, no_unpickling):
    _, path = _saved(tmp_path, _zoo_lin("1e-3"))
    loaded = R2Zero.load(path, device="cpu")
    assert type(loaded.learning_rate).__module__ == "rl_zoo3.utils"
    assert loaded.learning_rate(0.25) == 0.25 * 1e-3


def test_cli_solve_loads_a_model_with_a_schedule(tmp_path, capsys):
    _, path = _saved(tmp_path, LinearSchedule(1e-3, 1e-4, 1.0))
    inst = tmp_path / "inst.json"
    assert main(["generate", "--dim", "2", "--n-items", "4", "--count", "1", "--out", str(inst)]) == 0
    out = tmp_path / "o.json"
    argv = ["solve", "--method", "r2", "--model", path, "--instances", str(inst), "--simulations", "2", "--quiet"]
    assert main([*argv, "--out", str(out)]) == 0, capsys.readouterr().err
    assert out.is_file()


class Halved(LinearSchedule):
    """A subclass computes what it likes: it is not described as its base class."""

    def __call__(self, progress_remaining: float) -> float:
        return super().__call__(progress_remaining) / 2


@pytest.mark.parametrize("schedule", [lambda p: 1e-3 * p, Halved(1e-3, 0.0, 1.0), ConstantSchedule("1e-3")])
def test_any_other_callable_stays_pickled_and_needs_trust(schedule, tmp_path):
    assert schedule_to_spec(schedule) is None
    model = R2Zero("SetPolicy", _env(), seed=0, device="cpu", learning_rate=schedule, **TINY)
    with pytest.warns(UserWarning, match="'learning_rate'.*trust_pickle"):
        model.save(tmp_path / "m.zip")
    assert "learning_rate" in serialized_keys(json.loads(zipfile.ZipFile(tmp_path / "m.zip").read("data")))
    with pytest.raises(UnsafeFileError, match="'learning_rate'"):
        R2Zero.load(tmp_path / "m.zip", device="cpu")


@pytest.mark.parametrize(
    ("spec", "match"),
    [
        ({"type": "os.system"}, "unknown schedule type"),
        ({"type": "LinearSchedule", "start": 1e-3, "end": 0.0}, "without 'end_fraction'"),
        ({"type": "LinearSchedule", "start": 1e-3, "end": 0.0, "end_fraction": 0.0}, "end_fraction"),
        ({"type": "ConstantSchedule", "val": "1e-3"}, "bad val"),
        ({"type": "ConstantSchedule", "val": True}, "bad val"),
        ({"type": "ConstantSchedule", "val": 1e-3, "code": "x"}, "unknown keys"),
        ({"type": "FloatSchedule"}, "without 'schedule'"),
        ({"type": "FloatSchedule", "schedule": 5}, "not a schedule description"),
        ("LinearSchedule", "not a schedule description"),
    ],
)
def test_a_tampered_schedule_is_one_line(spec, match, tmp_path):
    with pytest.raises(ValueError, match=match):
        schedule_from_spec(spec)
    _, path = _saved(tmp_path, LinearSchedule(1e-3, 1e-4, 1.0))
    blob = io.BytesIO()
    with zipfile.ZipFile(path) as zin, zipfile.ZipFile(blob, "w") as zout:
        for name in zin.namelist():
            data = zin.read(name)
            if name == "data":
                raw = json.loads(data)
                raw[FORMAT_KEY]["learning_rate"] = spec
                data = json.dumps(raw).encode()
            zout.writestr(name, data)
    with pytest.raises(ValueError, match=match) as err:
        R2Zero.load(io.BytesIO(blob.getvalue()), device="cpu")
    assert "\n" not in str(err.value) and not isinstance(err.value, UnsafeFileError)


def test_a_deep_nesting_is_refused():
    spec = {"type": "ConstantSchedule", "val": 1.0}
    for _ in range(10):
        spec = {"type": "FloatSchedule", "schedule": spec}
    with pytest.raises(ValueError, match="not a schedule description"):
        schedule_from_spec(spec)


finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)


@settings(max_examples=200, deadline=None)
@given(start=finite, end=finite, end_fraction=st.floats(1e-6, 1.0), progress=st.lists(st.floats(0.0, 1.0), max_size=8))
def test_linear_schedules_round_trip_exactly(start, end, end_fraction, progress):
    for schedule in (
        LinearSchedule(start, end, end_fraction),
        FloatSchedule(LinearSchedule(start, end, end_fraction)),
        _deprecated(get_linear_fn, start, end, end_fraction),
        ConstantSchedule(start),
        SimpleLinearSchedule(start),
    ):
        spec = schedule_to_spec(schedule)
        assert spec is not None and json.loads(json.dumps(spec)) == spec
        rebuilt = schedule_from_spec(spec)
        for p in progress:
            assert rebuilt(p) == schedule(p)
