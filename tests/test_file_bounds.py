"""Crafted files cannot exhaust resources: a model zip's members are bounded by the network its own settings
describe (before any is read), a replay's array headers by the bytes they hold and by the model's settings, and
the settings themselves have upper bounds (``n_simulations: 10**12`` is refused on loading); an optimizer state
that does not fit the network or a counter that is not a count is one line naming the file."""

from __future__ import annotations

import io
import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_r2.common.serialization import MEMBER_SLACK_BYTES, TENSOR_ROOM
from sb3_r2.r2zero import R2Zero
from sb3_r2.r2zero.config import UPPER_BOUNDS, R2ZeroConfig, check_setting
from sb3_r2.r2zero.file_bounds import MAX_NETWORK_BYTES, replay_bytes_bound
from sb3_r2.r2zero.game_replay import GameReplay

SHIPPED = Path(__file__).resolve().parents[1] / "sb3_r2" / "models" / "binpack2d_10.zip"


def rewrite(
    src: Path,
    dst: Path,
    *,
    data: dict | None = None,
    members: dict[str, bytes] | None = None,
    zeros: dict[str, int] | None = None,
) -> Path:
    """A copy of the model zip ``src`` with its ``data`` JSON updated by ``data`` and members replaced or added
    (``zeros``: members of that many zero bytes, written in chunks, so a huge one costs no memory here)."""
    members, zeros = dict(members or {}), dict(zeros or {})
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for info in zin.infolist():
            if info.filename in zeros:
                continue
            body = zin.read(info.filename)
            if info.filename == "data" and data:
                raw = json.loads(body)
                for k, v in data.items():
                    if isinstance(v, dict) and isinstance(raw.get(k), dict):
                        raw[k].update(v)
                    else:
                        raw[k] = v
                body = json.dumps(raw).encode()
            zout.writestr(info.filename, members.pop(info.filename, body))
        for name, body in members.items():
            zout.writestr(name, body)
        for name, size in zeros.items():
            with zout.open(name, "w", force_zip64=True) as f:
                chunk = bytes(2**24)
                for lo in range(0, size, len(chunk)):
                    f.write(chunk[: size - lo])
    return dst


LOAD_RSS = """
import resource, sys
from sb3_r2.r2zero import R2Zero
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
try:
    R2Zero.load(sys.argv[1], device="cpu")
except ValueError as e:
    print(e)
print((resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) // 1024)
"""


def test_an_oversized_member_is_refused_before_it_is_read(tmp_path):
    big = 2**30  # 1 GiB of zeros: a 1 MB file, far above what a 0.4 MB network needs
    path = rewrite(SHIPPED, tmp_path / "m.zip", zeros={"policy.pth": big})
    assert path.stat().st_size < 4 * 2**20
    r = subprocess.run([sys.executable, "-c", LOAD_RSS, str(path)], capture_output=True, text=True, timeout=300)
    message, grown_mb = r.stdout.strip().splitlines()
    assert f"its member 'policy.pth' would decompress to {big} bytes, more than" in message, r.stdout + r.stderr
    assert int(grown_mb) < 256, grown_mb  # reading the member would take 1024 MB at least


def test_an_oversized_member_is_one_line_at_the_cli(tmp_path):
    model = rewrite(SHIPPED, tmp_path / "m.zip", zeros={"policy.optimizer.pth": 32 * 2**20})
    subprocess.run(
        [
            sys.executable,
            "-m",
            "sb3_r2",
            "generate",
            "--dim",
            "2",
            "--n-items",
            "4",
            "--count",
            "1",
            "--out",
            str(tmp_path / "i.json"),
        ],
        check=True,
        capture_output=True,
    )
    r = subprocess.run(
        [sys.executable, "-m", "sb3_r2", "solve", "--method", "r2-net", "--model", str(model)]
        + ["--instances", str(tmp_path / "i.json"), "--out", str(tmp_path / "o.json"), "--quiet"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "policy.optimizer.pth' would decompress to" in r.stderr and str(model) in r.stderr


def test_an_extra_large_member_of_another_kind_is_refused(tmp_path):
    path = rewrite(SHIPPED, tmp_path / "m.zip", members={"notes.txt": bytes(MEMBER_SLACK_BYTES + 1)})
    with pytest.raises(ValueError, match="its member 'notes.txt' would decompress"):
        R2Zero.load(path, device="cpu")


def test_the_shipped_models_fit_their_bounds():
    with zipfile.ZipFile(SHIPPED) as z:
        sizes = {i.filename: i.file_size for i in z.infolist()}
    model = R2Zero.load(SHIPPED, device="cpu")
    weights = sum(p.numel() * p.element_size() for p in model.policy.parameters())
    assert sizes["policy.optimizer.pth"] <= TENSOR_ROOM * weights + MEMBER_SLACK_BYTES
    assert sizes["policy.pth"] > weights  # the bound is the network's own size, not a loose constant


def test_settings_describing_a_huge_network_are_refused_before_it_is_built(tmp_path):
    kwargs = {"embed_dim": 200_000, "n_layers": 8, "head_dim": 8}  # about 1.3 TB of weights
    path = rewrite(SHIPPED, tmp_path / "m.zip", data={"policy_kwargs": kwargs})
    with pytest.raises(
        ValueError,
        match=f"its settings describe a network of .* GiB, above the largest supported, {MAX_NETWORK_BYTES // 2**30} GiB",
    ):
        R2Zero.load(path, device="cpu")


@pytest.mark.parametrize("name", sorted(UPPER_BOUNDS))
def test_every_bounded_setting_takes_its_bound_and_refuses_one_more(name):
    high = UPPER_BOUNDS[name]
    assert check_setting(name, high) == high
    with pytest.raises(ValueError, match=f"{name} must be at most {high}, got {high + 1}"):
        check_setting(name, high + 1)


def test_a_model_with_10_to_the_12_simulations_is_refused_on_loading(tmp_path):
    path = rewrite(SHIPPED, tmp_path / "m.zip", data={"n_simulations": 10**12})
    with pytest.raises(ValueError, match=f"{path}: bad setting: n_simulations must be at most 100000, got 1000000000000"):
        R2Zero.load(path, device="cpu")
    with pytest.raises(ValueError, match="n_parallel_games must be at most"):
        R2ZeroConfig(n_parallel_games=10**9)


def npz_with_header(arrays: dict[str, np.ndarray], fake: dict[str, tuple]) -> bytes:
    """An .npz of ``arrays`` whose members named in ``fake`` carry a header claiming another shape."""
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for name, a in arrays.items():
            member = io.BytesIO()
            header = {"descr": np.lib.format.dtype_to_descr(a.dtype), "fortran_order": False, "shape": fake.get(name, a.shape)}
            np.lib.format.write_array_header_1_0(member, header)
            member.write(a.tobytes())
            z.writestr(f"{name}.npy", member.getvalue())
    return buf.getvalue()


def small_replay() -> GameReplay:
    rng = np.random.default_rng(0)
    buf = GameReplay(10)
    for _ in range(2):
        moves = 3
        acts = [rng.random((4, 10)).astype(np.float32) for _ in range(moves)]
        masks = [np.ones(4, bool) for _ in range(moves)]
        pis = [np.full(4, 0.25, np.float32) for _ in range(moves)]
        buf.add_game(acts, masks, pis, 1.0)
    return buf


def replay_arrays(buf: GameReplay) -> dict[str, np.ndarray]:
    f = io.BytesIO()
    buf.save(f)
    f.seek(0)
    with np.load(f) as npz:
        return {k: npz[k] for k in npz.files}


def test_a_replay_header_claiming_a_huge_shape_is_refused_before_allocating(tmp_path):
    path = tmp_path / "d.npz"
    path.write_bytes(npz_with_header(replay_arrays(small_replay()), {"actions": (10**10, 10)}))
    with pytest.raises(ValueError, match=r"array 'actions' claims shape \(10000000000, 10\) \(400000000000 bytes\) but holds"):
        GameReplay.load(path)


def test_a_replay_beyond_the_models_settings_is_refused(tmp_path):
    path = tmp_path / "d.npz"
    small_replay().save(path)
    assert len(GameReplay.load(path)) == 6
    with pytest.raises(ValueError, match="more than the 100 bytes a replay of its settings holds"):
        GameReplay.load(path, max_bytes=100)


def test_the_models_replay_bound_holds_its_own_replay(tmp_path):
    from sb3_r2.envs import BinPack2DEnv

    env = BinPack2DEnv(n_items=3)
    model = R2Zero(
        "SetPolicy",
        env,
        n_simulations=2,
        episodes_per_iteration=2,
        n_parallel_games=2,
        replay_games=2,
        gradient_steps=1,
        batch_size=2,
        policy_kwargs={"embed_dim": 8, "head_dim": 8},
        seed=0,
        verbose=0,
    )
    model.learn(12)
    model.save_replay_buffer(tmp_path / "d.npz")
    bound = replay_bytes_bound(model.observation_space, model.replay_games)
    assert bound is not None and (tmp_path / "d.npz").stat().st_size < bound
    model.load_replay_buffer(tmp_path / "d.npz")
    assert model.replay_buffer.n_games == 2


# ------------------------------------------------------------------ crafted optimizer state and counters
def optimizer_pth(state: dict) -> bytes:
    buf = io.BytesIO()
    th.save(state, buf)
    return buf.getvalue()


WRONG_GROUPS = {
    "state": {0: {"step": th.tensor(1.0), "exp_avg": th.zeros(3), "exp_avg_sq": th.zeros(3)}},
    "param_groups": [{"lr": 0.001, "params": [0]}],
}


@pytest.mark.parametrize("state, why", [(WRONG_GROUPS, "parameter group"), ({"foo": 1}, "KeyError: 'param_groups'")])
@pytest.mark.parametrize("how", ["load", "warm_start"])
def test_an_optimizer_state_that_does_not_fit_is_one_line(tmp_path, state, why, how):
    path = rewrite(SHIPPED, tmp_path / "m.zip", members={"policy.optimizer.pth": optimizer_pth(state)})
    from sb3_r2.envs import BinPack2DEnv

    with pytest.raises(ValueError, match=why) as e:
        if how == "load":
            R2Zero.load(path, env=BinPack2DEnv(n_items=10), device="cpu")
        else:
            R2Zero.warm_start(path, BinPack2DEnv(n_items=10), device="cpu")
    assert str(e.value).startswith(f"{path}") and "\n" not in str(e.value)


@pytest.mark.parametrize(
    "name, value", [("_iteration", "5"), ("num_timesteps", "5"), ("_episode_num", -1), ("_n_updates", 1.5)]
)
def test_a_counter_that_is_not_a_count_is_refused(tmp_path, name, value):
    path = rewrite(SHIPPED, tmp_path / "m.zip", data={name: value})
    with pytest.raises(ValueError, match=f"{path}: bad counter {name}="):
        R2Zero.load(path, device="cpu")


def test_init_model_with_a_crafted_optimizer_is_one_line(tmp_path):
    model = rewrite(SHIPPED, tmp_path / "m.zip", members={"policy.optimizer.pth": optimizer_pth({"foo": 1})})
    argv = ["train", "--n-items", "10", "--simulations", "2", "--total-timesteps", "20", "--verbose", "0"]
    r = subprocess.run(
        [sys.executable, "-m", "sb3_r2", *argv, "--save", str(tmp_path / "o.zip"), "--init-model", str(model)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "its optimizer state does not fit its network" in r.stderr, r.stderr
    assert not (tmp_path / "o.zip").exists()


@pytest.mark.parametrize(
    "data, why",
    [
        ({"_sb3_r2": {"action_space": {"type": "Discrete", "n": 5, "start": 0}}}, "the action space must be Discrete"),
        ({"_reward_buffer_state": 5}, "state must be a RankedRewardBuffer.get_state"),
    ],
    ids=["action-space", "ranked-buffer"],
)
def test_a_bad_action_space_or_ranked_buffer_state_names_the_file(tmp_path, data, why):
    path = rewrite(SHIPPED, tmp_path / "m.zip", data=data)
    with pytest.raises(ValueError, match=why) as e:
        R2Zero.load(path, device="cpu")
    assert str(e.value).startswith(f"{path}: ")
