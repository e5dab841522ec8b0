"""Model and replay files load without running code (issue 19, item 1), and a broken zip is one clear line."""

from __future__ import annotations

import base64
import io
import json
import pathlib
import pickle
import warnings
import zipfile

import cloudpickle
import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from hypothesis import given, settings
from hypothesis import strategies as st
from stable_baselines3.common import save_util

from sb3_r2 import R2Zero
from sb3_r2.baselines import SolveOptions, search_methods, supervised
from sb3_r2.common.checkpoint import TrainingCheckpoint
from sb3_r2.common.files import atomic_write
from sb3_r2.common.serialization import (
    FORMAT_KEY,
    UnsafeFileError,
    serialized_keys,
    space_from_spec,
    space_to_spec,
)
from sb3_r2.experiments import budgeted_training as sizes
from sb3_r2.experiments.cli import main
from sb3_r2.r2zero import inference
from sb3_r2.r2zero.r2zero import GameReplay

th.set_num_threads(1)

TINY = {
    "n_simulations": 2,
    "episodes_per_iteration": 4,
    "n_parallel_games": 4,
    "gradient_steps": 2,
    "batch_size": 8,
    "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
}
SHIPPED = pathlib.Path(inference.default_model_path(2)).parent


class Touch:
    """Unpickling this creates ``marker``: the proof that a load path ran code from the file."""

    def __init__(self, marker: pathlib.Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return pathlib.Path.touch, (self.marker,)


def _env(n: int = 4, dim: int = 2):
    return gym.make(f"sb3_r2:BinPack{dim}D-v0", n_items=n)


def _rewrite(src: pathlib.Path, dst: pathlib.Path, edit_data=None, drop=(), replace=None) -> pathlib.Path:
    """Copy a model zip, editing its ``data`` JSON, dropping entries or replacing their bytes."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w") as zout:
        for name in zin.namelist():
            if name in drop:
                continue
            blob = zin.read(name)
            if name == "data" and edit_data is not None:
                data = json.loads(blob)
                edit_data(data)
                blob = json.dumps(data).encode()
            if replace and name in replace:
                blob = replace[name]
            zout.writestr(name, blob)
    return dst


def _pickled(obj) -> dict:
    return {":type:": str(type(obj)), ":serialized:": base64.b64encode(cloudpickle.dumps(obj)).decode()}


@pytest.fixture(scope="module")
def saved(tmp_path_factory) -> pathlib.Path:
    """A tiny 2D model, trained for two iterations (so its buffers are not empty), saved."""
    model = R2Zero("SetPolicy", _env(), seed=0, device="cpu", **TINY)
    model.learn(32)
    path = tmp_path_factory.mktemp("saved") / "m.zip"
    model.save(path)
    return path


@pytest.fixture
def marker(tmp_path) -> pathlib.Path:
    return tmp_path / "PWNED"


@pytest.fixture
def crafted(saved, tmp_path, marker) -> pathlib.Path:
    """The issue's attack: a copy of a saved model with one extra ``data`` key holding a pickled payload."""
    return _rewrite(saved, tmp_path / "crafted.zip", edit_data=lambda d: d.update(evil=_pickled(Touch(marker))))


def test_the_crafted_file_runs_code_through_sb3(crafted, marker):
    """The fixture is a real attack: SB3's own reader unpickles the payload (so the tests below can fail)."""
    save_util.load_from_zip_file(crafted, device="cpu")
    assert marker.exists()


def _instances(tmp_path) -> pathlib.Path:
    path = tmp_path / "inst.json"
    assert main(["generate", "--dim", "2", "--n-items", "4", "--count", "1", "--out", str(path)]) == 0
    return path


LOADERS = {
    "R2Zero.load": lambda p: R2Zero.load(p, device="cpu"),
    "R2Zero.load(env)": lambda p: R2Zero.load(p, env=_env(), device="cpu"),
    "R2Zero.load(stream)": lambda p: R2Zero.load(io.BytesIO(p.read_bytes()), device="cpu"),
    "warm_start": lambda p: R2Zero.warm_start(p, _env(6), device="cpu"),
    "load_model": lambda p: inference.load_model(str(p), 2),
    "solve_r2": lambda p: search_methods.solve_r2(np.ones((2, 2), np.int64), 2, SolveOptions(model=str(p), simulations=2)),
    "solve_r2_net": lambda p: search_methods.solve_r2_net(np.ones((2, 2), np.int64), 2, SolveOptions(model=str(p))),
    "supervised": lambda p: supervised.solve(np.ones((2, 2), np.int64), 2, SolveOptions(model=str(p))),
}


@pytest.mark.parametrize("loader", sorted(LOADERS))
def test_no_load_path_unpickles_the_crafted_key(loader, crafted, marker):
    with pytest.raises(UnsafeFileError) as err:
        LOADERS[loader](crafted)
    assert not marker.exists()
    msg = str(err.value)
    assert "\n" not in msg and "'evil'" in msg and "trust_pickle" in msg
    assert "crafted.zip" in msg or loader == "R2Zero.load(stream)"


@pytest.mark.parametrize("method", ["r2", "r2-net", "r2-cpsat", "supervised"])
def test_cli_solve_refuses_the_crafted_model(method, crafted, marker, tmp_path, capsys):
    argv = ["solve", "--method", method, "--model", str(crafted), "--instances", str(_instances(tmp_path))]
    assert main([*argv, "--out", str(tmp_path / "o.json"), "--quiet", "--time-limit", "1"]) == 2
    err = capsys.readouterr().err.strip()
    assert not marker.exists()
    assert err.startswith("sb3-r2 solve: error: ") and "'evil'" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("flag", ["--resume", "--init-model"])
def test_cli_train_refuses_the_crafted_model(flag, crafted, marker, tmp_path, capsys):
    argv = ["train", "--env", "BinPack2D-v0", "--n-items", "4", "--total-timesteps", "1", "--verbose", "0"]
    assert main([*argv, flag, str(crafted), "--save", str(tmp_path / "out.zip")]) == 2
    err = capsys.readouterr().err.strip()
    assert not marker.exists()
    assert err.startswith("sb3-r2 train: error: ") and "'evil'" in err and len(err.splitlines()) == 1
    assert not (tmp_path / "out.zip").exists()


@pytest.mark.parametrize("jobs", ["1", "2"])
def test_cli_solve_trust_pickle_loads_the_crafted_model(jobs, crafted, marker, tmp_path, capsys):
    """``--trust-pickle`` is the CLI's ``trust_pickle=True``; without it, ``--jobs 2`` refuses in one line too
    (the error of a worker's initializer would otherwise surface as BrokenProcessPool)."""
    inst = str(tmp_path / "two.json")  # two instances: one would be solved in this process
    assert main(["generate", "--dim", "2", "--n-items", "4", "--count", "2", "--out", inst]) == 0
    argv = ["solve", "--method", "r2", "--model", str(crafted), "--instances", inst, "--simulations", "2", "--quiet"]
    out = tmp_path / "o.json"
    assert main([*argv, "--jobs", jobs, "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert not marker.exists() and "'evil'" in err and len(err.splitlines()) == 1
    assert main([*argv, "--jobs", jobs, "--out", str(out), "--trust-pickle"]) == 0
    assert marker.exists() and out.is_file()


def test_cli_train_trust_pickle_loads_the_crafted_model(crafted, marker, tmp_path):
    argv = ["train", "--env", "BinPack2D-v0", "--n-items", "4", "--total-timesteps", "1", "--verbose", "0"]
    assert main([*argv, "--resume", str(crafted), "--save", str(tmp_path / "out.zip"), "--trust-pickle"]) == 0
    assert marker.exists() and (tmp_path / "out.zip").is_file()


def test_train_for_size_refuses_a_crafted_checkpoint_and_init(crafted, marker, tmp_path):
    target = tmp_path / "models" / "2d_5.zip"
    folder = sizes.checkpoint_folder(target)
    folder.mkdir(parents=True)
    (folder / "iter-000001.zip").write_bytes(crafted.read_bytes())
    (folder / "iter-000001.replay.npz").write_bytes(b"")
    progress = {"format": 1, "iteration": 1, "num_timesteps": 4, "games": 1, "model": "iter-000001.zip"}
    progress |= {"replay": "iter-000001.replay.npz", "dim": 2, "n_items": 5, "side": 10, "spent_s": 0.0, "wall_s": 0.0}
    (folder / "progress.json").write_text(json.dumps(progress))
    with pytest.raises(UnsafeFileError, match="'evil'"):
        sizes.train_for_size(target, dim=2, n_items=5, budget_s=1.0, n_simulations=2)
    TrainingCheckpoint(folder).remove()
    with pytest.raises(UnsafeFileError, match="'evil'"):
        sizes.train_for_size(target, dim=2, n_items=5, budget_s=1.0, n_simulations=2, init=crafted)
    assert not marker.exists()


def test_trust_pickle_and_custom_objects_let_a_crafted_file_load(crafted, marker):
    R2Zero.load(crafted, device="cpu", custom_objects={"evil": None})  # the caller's own object: nothing unpickled
    assert not marker.exists()
    R2Zero.load(crafted, device="cpu", trust_pickle=True)
    assert marker.exists()
    marker.unlink()
    R2Zero.warm_start(crafted, _env(6), device="cpu", trust_pickle=True)
    assert marker.exists()
    marker.unlink()
    assert inference.load_model(str(crafted), 2, trust_pickle=True) is not None
    assert marker.exists()


def test_a_crafted_tensor_file_is_refused(saved, marker, tmp_path):
    """``.pth`` entries are read with ``torch.load(weights_only=True)``: a pickle there builds nothing."""
    bad = _rewrite(saved, tmp_path / "pth.zip", replace={"policy.pth": pickle.dumps(Touch(marker), protocol=2)})
    for load in (lambda: R2Zero.load(bad, device="cpu"), lambda: R2Zero.warm_start(bad, _env(6), device="cpu")):
        with pytest.raises(ValueError, match="not plain weights") as err:
            load()
        msg = str(err.value)
        # our own line, not torch's advice to load it with weights_only=False
        assert "\n" not in msg and "cannot be loaded safely" in msg and "can run code" in msg
        assert "weights_only" not in msg and "succeed" not in msg and "\x1b" not in msg
    assert not marker.exists()


def test_an_old_pickled_model_is_refused_then_migrated(saved, tmp_path):
    """A file SB3 wrote with everything pickled (as before this format): refused, unless trusted; saved again, safe."""
    model = R2Zero.load(saved, device="cpu")
    old = tmp_path / "old.zip"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        super(R2Zero, model).save(old)  # SB3's own save: no plain description
    with pytest.raises(UnsafeFileError, match="not in sb3-r2's pickle-free model format") as err:
        R2Zero.load(old, device="cpu")
    assert "\n" not in str(err.value)
    trusted = R2Zero.load(old, env=_env(), device="cpu", trust_pickle=True)
    trusted.save(tmp_path / "new.zip")
    again = R2Zero.load(tmp_path / "new.zip", device="cpu")
    for a, b in zip(model.policy.state_dict().values(), again.policy.state_dict().values()):
        assert th.equal(a, b)


@pytest.fixture
def no_unpickling(monkeypatch):
    """Any unpickling of model data fails the test."""

    def refuse(*args, **kwargs):
        raise AssertionError("something was unpickled")

    monkeypatch.setattr(save_util.cloudpickle, "loads", refuse)


@pytest.mark.parametrize("name", ["binpack2d_10", "binpack3d_10", "supervised2d_10", "supervised3d_10"])
def test_shipped_models_load_without_unpickling(name, no_unpickling):
    model = R2Zero.load(SHIPPED / f"{name}.zip", device="cpu")
    dim = 2 if "2d" in name else 3
    assert model.observation_space["actions"].shape[1] == 3 * dim + 4
    assert model.policy_class.__name__ == "SetPolicy"


def test_round_trip_without_unpickling(no_unpickling, tmp_path):
    model = R2Zero("SetPolicy", _env(), seed=1, device="cpu", **TINY)
    model.learn(32)
    model.save(tmp_path / "m")  # as in SB3: a path without a suffix gets .zip
    assert (tmp_path / "m.zip").is_file()
    raw = json.loads(zipfile.ZipFile(tmp_path / "m.zip").read("data"))
    assert set(serialized_keys(raw)) <= {"policy_class", "observation_space", "action_space", "policy_kwargs"}
    for env in (None, _env()):
        loaded = R2Zero.load(tmp_path / "m.zip", env=env, device="cpu")
        sd1, sd2 = model.policy.state_dict(), loaded.policy.state_dict()
        assert sd1.keys() == sd2.keys() and all(th.equal(sd1[k], sd2[k]) for k in sd1)
        o1, o2 = model.policy.optimizer.state_dict(), loaded.policy.optimizer.state_dict()
        assert all(th.equal(o1["state"][k]["exp_avg_sq"], o2["state"][k]["exp_avg_sq"]) for k in o1["state"])
        assert loaded.observation_space == model.observation_space and loaded.action_space.n == model.action_space.n
        for key in ("n_simulations", "percentile", "max_reward", "c_puct", "temperature", "num_timesteps", "_iteration"):
            assert getattr(loaded, key) == getattr(model, key), key
        assert loaded.policy_kwargs == model.policy_kwargs
        s1, s2 = model.reward_buffer.get_state(), loaded.reward_buffer.get_state()
        assert list(s1["values"]) == list(s2["values"]) and s1["rng_state"] == s2["rng_state"]
        assert list(loaded.ep_info_buffer) == list(model.ep_info_buffer) and loaded.ep_info_buffer.maxlen == 100
        assert FORMAT_KEY not in vars(loaded)
    loaded.learn(16, reset_num_timesteps=False)  # the loaded model trains on
    assert loaded.num_timesteps == 48


def test_sb3_still_reads_the_file(saved):
    """The file stays an SB3 zip: SB3's own reader gets the spaces and the policy class."""
    data, params, _ = save_util.load_from_zip_file(saved, device="cpu")
    assert data["observation_space"] == _env().observation_space and data["action_space"].n == _env().action_space.n
    assert data["policy_class"].__name__ == "SetPolicy" and "policy" in params


def test_policy_classes_in_policy_kwargs_are_rebuilt(tmp_path, no_unpickling):
    kwargs = {"embed_dim": 8, "head_dim": 8, "optimizer_class": th.optim.SGD, "optimizer_kwargs": {"momentum": 0.5}}
    model = R2Zero("SetPolicy", _env(), seed=0, device="cpu", policy_kwargs=kwargs)
    model.save(tmp_path / "m.zip")
    loaded = R2Zero.load(tmp_path / "m.zip", device="cpu")
    assert loaded.policy_kwargs == kwargs and isinstance(loaded.policy.optimizer, th.optim.SGD)


def test_a_callable_setting_needs_trust(tmp_path):
    model = R2Zero("SetPolicy", _env(), device="cpu", temperature=lambda t: 1.0 if t < 3 else 0.0, **TINY)
    with pytest.warns(UserWarning, match="'temperature'.*trust_pickle"):
        model.save(tmp_path / "m.zip")
    with pytest.raises(UnsafeFileError, match="'temperature'"):
        R2Zero.load(tmp_path / "m.zip", device="cpu")
    assert R2Zero.load(tmp_path / "m.zip", device="cpu", trust_pickle=True).temperature(5) == 0.0


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        (lambda d: d[FORMAT_KEY].update(policy="os.system"), "unknown policy"),
        (lambda d: d[FORMAT_KEY].update(format=99), "newer sb3-r2"),
        (lambda d: d.update({FORMAT_KEY: "x"}), "malformed"),
        (lambda d: d[FORMAT_KEY]["observation_space"].update(type="Evil"), "unknown space type"),
        (lambda d: d[FORMAT_KEY]["observation_space"]["spaces"]["actions"].update(dtype="object"), "unsupported dtype"),
        (lambda d: d[FORMAT_KEY]["policy_kwargs"].update(activation_fn={":class:": "os.system"}), "unknown class"),
        (lambda d: d[FORMAT_KEY]["observation_space"]["spaces"]["actions"].update(shape=[10**5, 10**5]), "bad Box shape"),
        (lambda d: d.pop("action_space"), "has no 'action_space'"),
        (lambda d: d.update(policy_kwargs=5), "not a valid R2Zero model"),
    ],
)
def test_a_tampered_description_is_one_line(saved, tmp_path, edit, match, marker):
    bad = _rewrite(saved, tmp_path / "bad.zip", edit_data=edit)
    with pytest.raises(ValueError, match=match) as err:
        R2Zero.load(bad, device="cpu")
    assert "\n" not in str(err.value) and "bad.zip" in str(err.value)


_JSON = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**20), 10**20) | st.floats() | st.text(max_size=4),
    lambda c: st.lists(c, max_size=3) | st.dictionaries(st.text(max_size=4), c, max_size=3),
    max_leaves=6,
)


@settings(max_examples=60, deadline=None)
@given(
    key=st.sampled_from(["learning_rate", "n_simulations", "percentile", "_stats_window_size", "policy_kwargs", "seed"])
    | st.sampled_from(["observation_space", "action_space", "policy", "policy_kwargs", "ep_info_buffer"]).map(
        lambda k: f"{FORMAT_KEY}.{k}"
    ),
    value=_JSON,
)
def test_a_corrupt_value_loads_or_is_one_line(saved, key, value):
    """Any JSON value in a setting or in the plain description: load and warm_start succeed or say why in one line."""
    data = json.loads(zipfile.ZipFile(saved).read("data"))
    if key.startswith(FORMAT_KEY):
        data[FORMAT_KEY][key.split(".")[1]] = value
    else:
        data[key] = value
    out = io.BytesIO()
    with zipfile.ZipFile(saved) as zin, zipfile.ZipFile(out, "w") as zout:
        for name in zin.namelist():
            zout.writestr(name, json.dumps(data) if name == "data" else zin.read(name))
    blob = out.getvalue()
    for load in (lambda: R2Zero.load(io.BytesIO(blob), device="cpu"), lambda: R2Zero.warm_start(io.BytesIO(blob), _env(6))):
        try:
            load()
        except ValueError as e:
            assert "\n" not in str(e)


def test_unknown_plain_keys_are_fine(saved, tmp_path):
    extra = _rewrite(saved, tmp_path / "extra.zip", edit_data=lambda d: d.update(note={"made by": "a test"}))
    assert R2Zero.load(extra, device="cpu").note == {"made by": "a test"}


@pytest.mark.parametrize(
    ("make", "match"),
    [
        (lambda src, dst: _rewrite(src, dst, drop=("data",)), "no 'data' entry"),
        (lambda src, dst: _rewrite(src, dst, drop=("policy.pth",)), r"no network weights \(policy.pth\)"),
        (lambda src, dst: dst.write_bytes(b"not a zip at all"), "not a readable model zip"),
        (lambda src, dst: dst.write_bytes(src.read_bytes()[:500]), "not a readable model zip"),
        (lambda src, dst: _rewrite(src, dst, replace={"data": b"[1, 2"}), "not valid JSON"),
        (lambda src, dst: _rewrite(src, dst, replace={"data": b"[1, 2]"}), "not a JSON object"),
    ],
)
def test_a_broken_zip_is_one_line(saved, tmp_path, capsys, make, match):
    bad = tmp_path / "bad.zip"
    make(saved, bad)
    for load in (lambda: R2Zero.load(bad, device="cpu"), lambda: R2Zero.warm_start(bad, _env(6), device="cpu")):
        with pytest.raises(ValueError, match=match) as err:
            load()
        assert "\n" not in str(err.value)
    argv = ["solve", "--method", "r2", "--model", str(bad), "--instances", str(_instances(tmp_path))]
    assert main([*argv, "--out", str(tmp_path / "o.json"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("sb3-r2 solve: error: ") and len(err.splitlines()) == 1


def test_save_is_atomic(saved, tmp_path, monkeypatch):
    """A save that fails half-way leaves the previous file whole and no temporary file behind."""
    path = tmp_path / "m.zip"
    path.write_bytes(saved.read_bytes())
    model = R2Zero.load(path, device="cpu")

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr(th, "save", boom)
    with pytest.raises(OSError, match="disk full"):
        model.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == saved.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.zip"]
    R2Zero.load(path, device="cpu")


def test_atomic_write_keeps_the_old_file_on_error(tmp_path):
    path = tmp_path / "f.bin"
    path.write_bytes(b"old")

    def half(f):
        f.write(b"new but")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, half)
    assert path.read_bytes() == b"old" and len(list(tmp_path.iterdir())) == 1
    atomic_write(path, lambda f: f.write(b"new"))
    assert path.read_bytes() == b"new" and len(list(tmp_path.iterdir())) == 1
    link = tmp_path / "link"
    link.symlink_to(path)
    atomic_write(link, lambda f: f.write(b"through"))
    assert link.is_symlink() and path.read_bytes() == b"through"


@pytest.mark.parametrize(
    "space",
    [
        spaces.Box(0.0, np.inf, (5, 10), np.float32),
        spaces.Box(0, 1, (7,), np.bool_),
        spaces.Box(np.array([-1.0, 0.0]), np.array([1.0, 2.5]), (2,), np.float64),
        spaces.Discrete(9, start=2),
        spaces.MultiBinary([2, 3]),
        spaces.MultiDiscrete([3, 4]),
        spaces.Dict({"a": spaces.Discrete(2), "b": spaces.Tuple([spaces.Box(-1, 1, (2,)), spaces.Discrete(3)])}),
    ],
)
def test_space_specs_round_trip(space):
    spec = space_to_spec(space)
    assert json.loads(json.dumps(spec)) == spec
    assert space_from_spec(spec) == space


# ------------------------------------------------------------------ replay D


def _game(rng: np.random.Generator, f: int, moves: int) -> tuple:
    """A game as self-play stores it: every move has a legal candidate and a policy over its legal ones."""
    m = rng.integers(1, 6, size=moves)
    masks = [rng.random(k) < 0.7 for k in m]
    for mk in masks:
        mk[rng.integers(len(mk))] = True
    pis = []
    for mk in masks:
        p = np.zeros(len(mk), np.float32)
        p[mk] = rng.dirichlet(np.ones(int(mk.sum())))
        pis.append(p)
    return [rng.random((k, f), dtype=np.float32) for k in m], masks, pis, float(rng.choice([-1.0, 1.0]))


def _same(a: GameReplay, b: GameReplay) -> bool:
    if a.max_games != b.max_games or a.n_games != b.n_games:
        return False
    for ga, gb in zip(a.games, b.games):
        if ga[3] != gb[3] or len(ga[0]) != len(gb[0]):
            return False
        for xa, xb in zip(ga[:3], gb[:3]):
            if not all(u.dtype == v.dtype and np.array_equal(u, v) for u, v in zip(xa, xb)):
                return False
    return True


@settings(max_examples=25, deadline=None)
@given(st.integers(1, 6), st.integers(0, 8), st.integers(1, 4), st.integers(0, 2**32 - 1))
def test_replay_round_trip(max_games, n_games, f, seed):
    rng = np.random.default_rng(seed)
    buf = GameReplay(max_games)
    for _ in range(n_games):
        buf.add_game(*_game(rng, f, int(rng.integers(1, 5))))
    out = io.BytesIO()
    buf.save(out)
    out.seek(0)
    back = GameReplay.load(out)
    assert _same(buf, back) and len(back) == len(buf)


def test_model_replay_round_trip(tmp_path):
    model = R2Zero("SetPolicy", _env(), seed=0, device="cpu", **TINY)
    model.learn(32)
    model.save_replay_buffer(tmp_path / "d")  # the name is kept as given
    other = R2Zero("SetPolicy", _env(), seed=0, device="cpu", **TINY)
    other.load_replay_buffer(tmp_path / "d")
    assert _same(model.replay_buffer, other.replay_buffer) and len(other.replay_buffer) == 32
    assert [p.name for p in tmp_path.iterdir()] == ["d"]


def test_a_pickled_replay_is_refused_without_unpickling(tmp_path, marker):
    evil = tmp_path / "d.pkl"
    evil.write_bytes(pickle.dumps(Touch(marker)))
    model = R2Zero("SetPolicy", _env(), device="cpu", **TINY)
    with pytest.raises(UnsafeFileError, match="not an R2Zero replay file") as err:
        model.load_replay_buffer(evil)
    msg = str(err.value)
    assert not marker.exists() and "\n" not in msg
    # our own line, not numpy's advice to load it with allow_pickle= or pickle.load()
    assert "needs unpickling, which can run code" in msg and "trust_pickle=True (--trust-pickle) only if you trust" in msg
    assert "allow_pickle" not in msg and "pickle.load" not in msg


@pytest.mark.parametrize("content", [b"hello, not a replay", pickle.dumps([1, 2], protocol=0)])
def test_a_file_that_is_no_npz_is_refused_without_numpys_pickle_hint(tmp_path, content):
    (tmp_path / "d.npz").write_bytes(content)
    model = R2Zero("SetPolicy", _env(), device="cpu", **TINY)
    with pytest.raises(ValueError, match="not an R2Zero replay file .*: neither an .npz archive") as err:
        model.load_replay_buffer(tmp_path / "d.npz")
    assert "allow_pickle" not in str(err.value)


def test_a_legacy_pickled_replay_loads_when_trusted(tmp_path):
    model = R2Zero("SetPolicy", _env(), seed=0, device="cpu", **TINY)
    model.learn(16)
    save_util.save_to_pkl(tmp_path / "d.pkl", model.replay_buffer)
    other = R2Zero("SetPolicy", _env(), device="cpu", **TINY)
    with pytest.raises(ValueError):
        other.load_replay_buffer(tmp_path / "d.pkl")
    other.load_replay_buffer(tmp_path / "d.pkl", trust_pickle=True)
    assert _same(model.replay_buffer, other.replay_buffer)


def _replay_arrays() -> dict[str, np.ndarray]:
    buf = GameReplay(3)
    rng = np.random.default_rng(0)
    buf.add_game(*_game(rng, 2, 2))
    buf.add_game(*_game(rng, 2, 3))
    out = io.BytesIO()
    buf.save(out)
    out.seek(0)
    with np.load(out) as npz:
        return {k: npz[k] for k in npz.files}


@pytest.mark.parametrize(
    ("change", "match"),
    [
        (lambda a: a.pop("z"), "missing arrays"),
        (lambda a: a.update(z=a["z"][:1]), "one finite value per game"),
        (lambda a: a.update(z=np.array([np.nan, 1.0])), "one finite value per game"),
        (lambda a: a.update(max_games=np.array(1)), "2 games for max_games=1"),
        (lambda a: a.update(game_moves=a["game_moves"] + 1), "moves in the games"),
        (lambda a: a.update(move_candidates=a["move_candidates"] * 2), "candidates in 'move_candidates'"),
        (lambda a: a.update(masks=a["masks"].astype(np.float32)), "'masks' has dtype"),
        (lambda a: a.update(actions=a["actions"].reshape(-1)), "'actions' has 1 dimensions"),
        (lambda a: a.update(format=np.array(7)), "replay format 7"),
    ],
)
def test_a_bad_replay_file_is_one_line(tmp_path, change, match):
    arrays = _replay_arrays()
    change(arrays)
    path = tmp_path / "d.npz"
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=match) as err:
        GameReplay.load(path)
    assert "\n" not in str(err.value) and "d.npz" in str(err.value)


def test_an_object_array_in_a_replay_is_not_unpickled(tmp_path, marker):
    arrays = _replay_arrays()
    arrays["z"] = np.array([Touch(marker), 1.0], dtype=object)
    path = tmp_path / "d.npz"
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match="not an R2Zero replay file"):
        GameReplay.load(path)
    assert not marker.exists()


def _npy(a: np.ndarray) -> bytes:
    out = io.BytesIO()
    np.save(out, a)
    return out.getvalue()


@pytest.mark.parametrize(
    "write",
    [
        lambda p: p.write_bytes(_npy(np.zeros(3))),  # an .npy array
        lambda p: p.write_bytes(b""),
        lambda p: p.write_bytes(b"PK\x03\x04 truncated"),
        lambda p: p.write_text("{}"),
    ],
)
def test_a_file_that_is_not_a_replay_is_one_line(tmp_path, write):
    path = tmp_path / "d.npz"
    write(path)
    with pytest.raises(ValueError, match="not an R2Zero replay file") as err:
        GameReplay.load(path)
    assert "\n" not in str(err.value)
    with pytest.raises(FileNotFoundError):
        GameReplay.load(tmp_path / "missing.npz")
