"""Fingerprints of tiny seeded R2Zero runs, for refactors that must not change training (issue #31's regression).

Each case trains a tiny model (2D and 3D bin packing, TSP, in-process and on two Ray workers, some self-play levers
on) with a fixed seed and one torch thread, then records the SHA-256 of every parameter tensor, of the replay ``D``
(its ``.npz`` arrays), of the ranked-reward buffer's values and state, and of the saved model's ``data`` JSON (its
clock readings and memory addresses masked), and of every shipped model's ``data`` once loaded and saved again.
``record DIR`` writes them to ``DIR/fingerprints.json``; ``check DIR`` recomputes them and prints every difference
(exit 1 if any).

    python benchmarks/training_fingerprint.py record runs/r2core-base
    python benchmarks/training_fingerprint.py check runs/r2core-base
"""

from __future__ import annotations

import argparse
import functools
import hashlib
import io
import json
import re
import sys
import tempfile
import zipfile
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch as th

from sb3_r2 import R2Zero
from sb3_r2.baselines.rollouts import make_rollout

TINY = {
    "n_simulations": 6,
    "episodes_per_iteration": 4,
    "n_parallel_games": 2,
    "gradient_steps": 3,
    "batch_size": 8,
    "policy_kwargs": {"embed_dim": 16, "head_dim": 16},
    "seed": 3,
    "device": "cpu",
    "n_threads": 1,
}

#: name -> (env id, env kwargs, R2Zero kwargs, timesteps)
CASES: dict[str, tuple[str, dict[str, Any], dict[str, Any], int]] = {
    "2d": ("sb3_r2:BinPack2D-v0", {"n_items": 5}, {}, 40),
    "2d-gumbel": ("sb3_r2:BinPack2D-v0", {"n_items": 5}, {"search": "gumbel"}, 40),
    "3d": ("sb3_r2:BinPack3D-v0", {"n_items": 5, "side": 10}, {}, 40),
    "3d-levers": (
        "sb3_r2:BinPack3D-v0",
        {"n_items": 5, "side": 10},
        {"mirror_augment": True, "reanalyse_fraction": 0.5, "selfplay_rollout_mix": 0.5, "selfplay_incumbent": True},
        40,
    ),
    "3d-selfcomp": ("sb3_r2:BinPack3D-v0", {"n_items": 5, "side": 10}, {"self_competition": True}, 40),
    "2d-attention": ("sb3_r2:BinPack2D-v0", {"n_items": 5}, {"policy": "AttentionSetPolicy"}, 40),
    "tsp": ("sb3_r2:TSP-v0", {"n_cities": 6}, {}, 40),
    "tsp-attention": (
        "sb3_r2:TSP-v0",
        {"n_cities": 6},
        {"policy": "TSPAttentionPolicy", "policy_kwargs": {"embed_dim": 16, "head_dim": 16, "n_heads": 4}},
        40,
    ),
    "2d-ray": ("sb3_r2:BinPack2D-v0", {"n_items": 5}, {"n_workers": 2, "chunk_games": 2, "selfplay_rollout_mix": 0.5}, 40),
    "tsp-ray": ("sb3_r2:TSP-v0", {"n_cities": 6}, {"n_workers": 2, "chunk_games": 1}, 40),
}

#: keys of the saved ``data`` JSON that read the clock
_CLOCK_KEYS = ("start_time", "ep_info_buffer", "_sims_per_second")


#: SB3's ``data`` JSON describes the policy class with the repr of its functions, which holds memory addresses
_ADDRESS = re.compile(rb" at 0x[0-9a-f]+")


def _unaddressed(data: bytes) -> bytes:
    return _ADDRESS.sub(b" at 0x", data)


def _sha(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()[:16]


def _array_sha(a: np.ndarray) -> str:
    return _sha(str(a.dtype).encode() + str(a.shape).encode() + np.ascontiguousarray(a).tobytes())


def fingerprint(name: str) -> dict[str, Any]:
    env_id, env_kwargs, kwargs, steps = CASES[name]
    kwargs = {**TINY, **kwargs}
    policy = kwargs.pop("policy", "SetPolicy")
    if kwargs.get("selfplay_rollout_mix", 0) > 0:
        dim = 3 if "3D" in env_id else 2
        kwargs["selfplay_rollout"] = functools.partial(make_rollout, "ep", dim, support=True)
    model = R2Zero(policy, gym.make(env_id, **env_kwargs), **kwargs)
    model.learn(steps)
    out: dict[str, Any] = {k: _array_sha(v.detach().cpu().numpy()) for k, v in model.policy.state_dict().items()}
    out["reward_buffer.values"] = _array_sha(np.asarray(model.reward_buffer.values))
    out["reward_buffer.state"] = _sha(json.dumps(model.reward_buffer.get_state(), sort_keys=True, default=str).encode())
    with tempfile.TemporaryDirectory() as tmp:
        model.save_replay_buffer(Path(tmp) / "d.npz")
        with np.load(Path(tmp) / "d.npz", allow_pickle=False) as d:
            out.update({f"replay.{k}": _array_sha(d[k]) for k in sorted(d.files)})
        model.save(Path(tmp) / "m.zip")
        with zipfile.ZipFile(Path(tmp) / "m.zip") as z:
            data = json.load(io.TextIOWrapper(z.open("data"), encoding="utf-8"))
    for key in _CLOCK_KEYS:
        data.pop(key, None)
    for episode in data.get("_sb3_r2", {}).get("ep_info_buffer", []):  # its plain copy, with each game's clock reading
        episode.pop("t", None)
    out["model.data"] = _sha(_unaddressed(json.dumps(data, sort_keys=True).encode()))
    out["model.data.keys"] = list(data)  # in the file's order
    out["num_timesteps"] = model.num_timesteps
    return out


def resaved_models() -> dict[str, str]:
    """SHA-256 of the ``data`` member of every shipped model after loading and saving it again (byte for byte, but
    memory addresses)."""
    folder = Path(__file__).resolve().parents[1] / "sb3_r2" / "models"
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for path in sorted(folder.glob("*.zip")):
            R2Zero.load(path, device="cpu").save(Path(tmp) / path.name)
            with zipfile.ZipFile(Path(tmp) / path.name) as z:
                out[path.name] = _sha(_unaddressed(z.read("data")))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mode", choices=("record", "check"))
    parser.add_argument("folder", type=Path)
    parser.add_argument("--cases", nargs="*", default=list(CASES), choices=list(CASES))
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    if any(CASES[c][2].get("n_workers") for c in args.cases):
        import ray

        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    got = {name: fingerprint(name) for name in args.cases}
    got["resaved"] = resaved_models()
    path = args.folder / "fingerprints.json"
    if args.mode == "record":
        args.folder.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(got, indent=1, sort_keys=True) + "\n", encoding="utf-8")
        print(f"recorded {len(got)} cases in {path}")
        return 0
    want = json.loads(path.read_text(encoding="utf-8"))
    bad = [
        f"{name}: {key}: {want[name].get(key)} -> {value}"
        for name, fp in got.items()
        for key, value in fp.items()
        if want[name].get(key) != value
    ]
    bad += [f"{name}: {key} missing" for name in got for key in want[name] if key not in got[name]]
    print("\n".join(bad) if bad else f"{len(got)} cases identical")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
