"""R2Zero on a task of your own: the 0/1 knapsack, from the env to a trained model to ``solve``.

What an env needs for R2Zero (see ``sb3_r2/common/protocol.py``):

* a ``Discrete(K)`` action space and a ``Dict`` observation with ``"actions"`` ``(K, F)`` (one feature row per
  candidate move) and ``"action_mask"`` ``(K,)`` bool: the set network scores any candidate set;
* the search protocol: ``get_state``/``set_state``/``observe``/``action_masks``. A state must be
  **self-contained**: one env object serves every game of the search, so the state carries the instance (here the
  weights, values and capacity) and not only the moves so far. ``sb3_r2.common.check_searchable_env`` checks this;
* an episodic reward whose return ranks games (R2 turns it into +-1 against its own recent games); a return of at
  most 1 with 1 = optimal lets ``max_reward=1.0`` rank optimal games +1 always;
* optionally, an action space whose ``sample()`` draws a legal move (``sb3_r2.envs.spaces.MaskedDiscrete``, as the
  bin-packing envs have), so that SB3's ``check_env`` and random agents, which play ``action_space.sample()``,
  do not hit the error an illegal move raises.

Here a move takes one item that still fits; the game ends when none fits; the return is the packed value over the
optimum (dynamic programming at reset), so 1 is optimal and ``info["is_success"]`` says so. Run::

    python examples/r2zero_custom_env.py            # about 20 s on one core
    python examples/r2zero_custom_env.py --timesteps 4000 --n-items 12
"""

from __future__ import annotations

import argparse
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.env_checker import check_env

from sb3_r2 import R2Zero
from sb3_r2.common import check_searchable_env
from sb3_r2.envs.spaces import MaskedDiscrete


class KnapsackState(NamedTuple):
    """A self-contained, immutable snapshot: the instance and the items taken so far (arrays never written)."""

    weights: np.ndarray  # (N,) int64
    values: np.ndarray  # (N,) int64
    capacity: int
    optimum: int
    taken: np.ndarray  # (N,) bool
    load: int
    value: int


def _frozen(x: np.ndarray) -> np.ndarray:
    x.setflags(write=False)
    return x


def knapsack_optimum(weights: np.ndarray, values: np.ndarray, capacity: int) -> int:
    """Best total value of a 0/1 knapsack (dynamic programming over the capacity)."""
    best = np.zeros(capacity + 1, dtype=np.int64)
    for w, v in zip(weights.tolist(), values.tolist()):
        if w <= capacity:
            best[w:] = np.maximum(best[w:], best[: capacity + 1 - w] + v)
    return int(best[-1])


class KnapsackEnv(gym.Env):
    """0/1 knapsack of ``n_items`` items with integer weights and values in ``[1, 10]``, capacity half the weight.

    ``reset(options={"weights": w, "values": v, "capacity": c})`` plays a given instance.
    Candidate features per item: weight / capacity, value / 10, value / weight / 10, free capacity / capacity.
    """

    metadata = {"render_modes": []}

    def __init__(self, n_items: int = 8) -> None:
        self.n_items = int(n_items)
        # sample() draws among action_masks(): SB3's check_env steps random actions, and an illegal one raises
        self.action_space = MaskedDiscrete(self.n_items, self.action_masks)
        self.observation_space = spaces.Dict(
            {
                "actions": spaces.Box(0.0, np.inf, (self.n_items, 4), np.float32),
                "action_mask": spaces.Box(0, 1, (self.n_items,), np.bool_),
            }
        )
        self._s: KnapsackState | None = None

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        options = options or {}
        if "weights" in options:
            w, v = np.asarray(options["weights"], np.int64), np.asarray(options["values"], np.int64)
            c = int(options["capacity"])
        else:
            w = self.np_random.integers(1, 11, self.n_items)
            v = self.np_random.integers(1, 11, self.n_items)
            c = int(w.sum()) // 2
        n = len(w)
        self._s = KnapsackState(_frozen(w), _frozen(v), c, knapsack_optimum(w, v, c), _frozen(np.zeros(n, bool)), 0, 0)
        return self.observe(), {}

    # ------------------------------------------------------------------ search protocol
    def get_state(self) -> KnapsackState:
        return self._s  # O(1): states are immutable and hold the instance

    def set_state(self, state: KnapsackState) -> None:
        self._s = state

    def action_masks(self) -> np.ndarray:
        s = self._s
        mask = np.zeros(self.n_items, dtype=bool)
        if s is not None:  # before the first reset no move is legal (sample() then draws from all of them)
            mask[: len(s.weights)] = ~s.taken & (s.weights <= s.capacity - s.load)
        return mask

    def observe(self) -> dict[str, np.ndarray]:
        s = self._s
        feats = np.zeros((self.n_items, 4), np.float32)
        n, c = len(s.weights), max(s.capacity, 1)
        feats[:n, 0] = s.weights / c
        feats[:n, 1] = s.values / 10
        feats[:n, 2] = s.values / s.weights / 10
        feats[:n, 3] = (s.capacity - s.load) / c
        return {"actions": feats, "action_mask": self.action_masks()}

    def step(self, action: int):
        s = self._s
        a = int(action)
        if not self.action_masks()[a]:
            raise ValueError(f"action {a} is illegal: item taken already or too heavy")
        taken = s.taken.copy()  # a new array: the state the search stored keeps its own
        taken[a] = True
        self._s = s._replace(taken=_frozen(taken), load=s.load + int(s.weights[a]), value=s.value + int(s.values[a]))
        terminated = not self.action_masks().any()
        reward, info = 0.0, {}
        if terminated:
            reward = self._s.value / max(self._s.optimum, 1)
            info = {"reward": reward, "is_success": self._s.value == self._s.optimum}
        return self.observe(), reward, terminated, False, info


def main(argv: list[str] | None = None) -> dict[str, float]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n-items", type=int, default=8)
    parser.add_argument("--timesteps", type=int, default=1500, help="moves of self-play")
    parser.add_argument("--simulations", type=int, default=16, help="MCTS simulations per move")
    parser.add_argument("--test", type=int, default=20, help="fresh instances to solve")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    env = KnapsackEnv(args.n_items)
    check_searchable_env(env)  # raises a clear error if the env breaks the search protocol
    check_env(KnapsackEnv(args.n_items), warn=False)  # SB3's own checks (its random actions are legal: MaskedDiscrete)
    model = R2Zero(
        "SetPolicy",
        env,
        max_reward=1.0,  # an optimal game always ranks +1
        n_simulations=args.simulations,
        episodes_per_iteration=16,
        n_parallel_games=16,
        gradient_steps=20,
        policy_kwargs={"embed_dim": 32, "head_dim": 32},
        seed=args.seed,
        device="cpu",
    )
    model.learn(args.timesteps)

    test_env = KnapsackEnv(args.n_items)
    greedy, searched = [], []
    for k in range(args.test):
        obs, _ = test_env.reset(seed=10_000 + k)
        done, r = False, 0.0
        while not done:  # the network alone
            action, _ = model.predict(obs, deterministic=True)
            obs, r, done, _, _ = test_env.step(int(action))
        greedy.append(r)
        test_env.reset(seed=10_000 + k)
        searched.append(model.solve(test_env)["reward"])  # the search guided by the network, from this state
    out = {"network": float(np.mean(greedy)), "search": float(np.mean(searched))}
    print(f"mean value / optimum on {args.test} fresh instances: network {out['network']:.3f}, search {out['search']:.3f}")
    return out


if __name__ == "__main__":
    main()
