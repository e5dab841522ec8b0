"""Self-play levers of :class:`~sb3_r2.r2zero.R2Zero` (a faster learner; ``docs/training.md``), each off by default:

* **expert self-play** (expert iteration, Anthony et al. 2017, with AlphaGo's leaf-value mixing, Silver et al.
  2016): the self-play search mixes extreme-point greedy roll-outs into its leaf values, as ``solve`` does
  (the roll-out goes to :func:`sb3_r2.search.mcts.make_search` with ``rollout_mix``);
* **mirror augmentation**: a packing mirrored in x (3D: in x, in y and in both) inside its current extents is a
  packing of the same items with the same cost; :func:`mirrored_moves` gives each recorded state's mirrors, their
  candidates computed by the env, with the visit distribution carried to the mirrored moves where it carries;
* **self-competition** (the R2 paper's sec. 6.1 proposal; Pirnay & Grimm, "Policy-based self-competition for
  planning problems", ICLR 2023): :func:`greedy_return` is the return of the network's greedy play of the same
  instance, the earlier result a game is ranked against.

These functions read the bin-packing env's states (:class:`~sb3_r2.envs.binpack.BinPackEnv`); R2Zero refuses the
levers for envs without them.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from sb3_r2.search.game_driver import trim

__all__ = ["MIN_CARRIED", "MIRRORS", "greedy_return", "is_binpack", "mirror_state", "mirrored_moves"]

#: a mirrored sample is kept when at least this share of the visits carries to the mirrored moves: its renormalised
#: target would otherwise be mostly the few moves that happen to be tight in both packings
MIN_CARRIED = 0.5
#: the internal axes mirrored together, per dimension (2D is embedded as (w, 1, h): its middle axis is a dummy)
MIRRORS = {2: ((0,),), 3: ((0,), (1,), (0, 1))}


def is_binpack(env: Any) -> bool:
    return hasattr(env, "_with_candidates") and hasattr(env, "packing")


def mirror_state(env: Any, state: Any, axes: tuple[int, ...]) -> Any:
    """``state``'s placed items mirrored along the internal ``axes`` inside the state's extents, with the candidates
    the env generates for that packing (its own rule, which is not mirror-symmetric: it keeps placements tight
    towards the origin)."""
    pos = state.pos.copy()
    for ax in axes:
        pos[state.placed, ax] = state.extents[ax] - state.pos[state.placed, ax] - state.size[state.placed, ax]
    return env._with_candidates(
        state.inst, state.placed, pos, state.size, state.order, state.t, state.extents, state.placed_volume
    )


def _carry_policy(state: Any, mirrored: Any, pi: np.ndarray, axes: tuple[int, ...]) -> np.ndarray:
    """``pi`` over ``state``'s candidates carried to ``mirrored``'s: each move's mass goes to its mirror image when that
    is one of the env's candidates of the mirrored state (a move that extends the bin along a mirrored axis has no
    image inside the extents and its mass is dropped). Unnormalised."""
    o_size = state.inst.o_size
    out = np.zeros(len(mirrored.cand_row), np.float64)
    index = {(int(r), *map(int, p)): k for k, (r, p) in enumerate(zip(mirrored.cand_row, mirrored.cand_pos))}
    for j in np.flatnonzero(pi[: len(state.cand_row)] > 0):
        r, p = int(state.cand_row[j]), state.cand_pos[j].copy()
        for ax in axes:
            p[ax] = state.extents[ax] - p[ax] - o_size[r, ax]
        k = index.get((r, *map(int, p)))
        if k is not None:
            out[k] += float(pi[j])
    return out


def mirrored_moves(
    env: Any, start: Any, moves: list[int], pis: list[np.ndarray], *, item_key: str | None = None
) -> tuple[dict[str, list[Any]], float]:
    """The mirrored samples of one game: for every state before a move (the first, empty, one excepted) and every
    mirror of :data:`MIRRORS`, the mirrored state, its trimmed candidate features and mask, and the game's policy
    target carried to its candidates (renormalised) when at least :data:`MIN_CARRIED` of the visit mass carries,
    else ``None``: the env's candidate rule keeps placements tight towards the origin, so few moves have an image
    among the mirrored state's candidates, and R2Zero then gives that sample a target from a search of its own.

    The value target stays the game's: the mirrored packing so far has the same cost, and every completion of the
    original that stays inside the current extents mirrors to one of the mirrored state (those that extend the
    bin along a mirrored axis do not, so this is an approximation of the mirrored state's value).

    :param env: a :class:`~sb3_r2.envs.binpack.BinPackEnv` of the game's configuration (its state is changed).
    :param start: the game's start state.
    :param moves: the actions played.
    :param pis: the policy target of every move (trimmed, over the state's candidates).
    :param item_key: also return the observation's item features (``"item_features"``) per sample.
    :return: ``({"states", "actions", "masks", "pis", "items"}, carried)``: per sample lists (``"items"`` ``None``
        without ``item_key``), and ``carried`` the mean visit mass carried per mirror.
    :raises TypeError: not a bin-packing env.
    """
    if not is_binpack(env):
        raise TypeError(f"mirror augmentation needs a bin-packing env, got {type(env).__name__}")
    out: dict[str, Any] = {"states": [], "actions": [], "masks": [], "pis": [], "items": [] if item_key else None}
    carried: list[float] = []
    env.set_state(start)
    for t, action in enumerate(moves):
        state = env.get_state()
        if t > 0:
            for axes in MIRRORS[env.dim]:
                mirrored = mirror_state(env, state, axes)
                pi = _carry_policy(state, mirrored, np.asarray(pis[t], np.float64), axes)
                mass = float(pi.sum())
                carried.append(mass)
                env.set_state(mirrored)
                obs = env.observe()
                m = trim(obs["action_mask"])
                out["states"].append(mirrored)
                out["actions"].append(obs["actions"][:m].copy())
                out["masks"].append(obs["action_mask"][:m].copy())
                target = None
                if mass >= MIN_CARRIED:
                    target = np.zeros(m, np.float32)
                    target[: len(pi)] = pi / mass
                out["pis"].append(target)
                if item_key:
                    out["items"].append(obs[item_key].copy())
                env.set_state(state)
        env.step(int(action))
    return out, float(np.mean(carried)) if carried else float("nan")


def greedy_return(policy: Any, env: Any, start: Any) -> float:
    """The return of the network's greedy play (its policy's argmax over the legal candidates) from ``start``.

    :param policy: a :class:`~sb3_r2.r2zero.policies.SetPolicy` (``evaluate_numpy``, ``item_key``).
    :param env: a searchable env of the game's configuration (its state is changed).
    """
    env.set_state(start)
    key = policy.item_key
    obs = env.observe()
    total, done = 0.0, False
    while not done:
        mask = obs["action_mask"][None]
        args = (obs["actions"][None], mask) if key is None else (obs["actions"][None], mask, obs[key][None])
        priors, _ = policy.evaluate_numpy(*args)
        action = int(np.where(mask[0], priors[0], -np.inf).argmax())
        obs, reward, terminated, truncated, _ = env.step(action)
        total += float(reward)
        done = terminated or truncated
    return total
