"""Saving, loading and resuming :class:`~sb3_r2.r2zero.R2Zero`, without unpickling anything from a file.

:class:`R2ZeroPersistence` is mixed into ``R2Zero`` (before SB3's ``BaseAlgorithm``): :meth:`~R2ZeroPersistence.save`
writes an SB3 zip that also describes in plain JSON every value SB3 pickles, :meth:`~R2ZeroPersistence.load` reads
it back with ``torch.load(weights_only=True)`` and checks its settings with :class:`~sb3_r2.r2zero.config.R2ZeroConfig`,
:meth:`~R2ZeroPersistence.warm_start` seeds a model for another instance size, and the replay ``D`` and the random
states of a run (for resuming it exactly) are written as plain arrays and JSON.
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import pickle
import warnings
from collections import deque
from collections.abc import Sequence
from typing import Any, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.save_util import (
    is_json_serializable,
    json_to_data,
    load_from_pkl,
    load_from_zip_file,
    recursive_getattr,
    save_to_zip_file,
)
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_r2.common.files import atomic_write
from sb3_r2.common.random_state import generator_from_state
from sb3_r2.common.schedules import schedule_to_spec
from sb3_r2.common.serialization import (
    FORMAT_KEY,
    FORMAT_VERSION,
    check_member_sizes,
    encode_kwargs,
    read_model_zip,
    safe_custom_objects,
    serialized_keys,
    space_to_spec,
)
from sb3_r2.r2zero.config import R2ZeroConfig
from sb3_r2.r2zero.file_bounds import network_bytes, replay_bytes_bound
from sb3_r2.r2zero.game_replay import GameReplay, is_pickle
from sb3_r2.r2zero.model_info import check_trained_on, trained_on_from_space
from sb3_r2.r2zero.policies import compatible_observation_space

__all__ = ["R2ZeroPersistence"]

SelfR2Zero = TypeVar("SelfR2Zero", bound="R2ZeroPersistence")

#: the counters of a saved model that a resumed run reads (non-negative integers)
_COUNTERS = ("num_timesteps", "_total_timesteps", "_num_timesteps_at_start", "_episode_num", "_n_updates", "_iteration")

#: the settings of a saved model besides R2ZeroConfig's (BaseAlgorithm's) that loading checks and warm_start keeps
_BASE_SETTINGS = ("policy_kwargs", "stats_window_size")


def _unsafe_tensors_message(src: str) -> str:
    """Why a model whose ``.pth`` entries torch's ``weights_only`` reader refused does not load: our own line,
    not torch's, whose advice (``weights_only=False``) is to unpickle it."""
    return (
        f"{src}: its tensors (.pth) are not plain weights but pickled objects, and unpickling can run code: "
        "this file cannot be loaded safely (trust_pickle=True does not unpickle tensors either)"
    )


def _json_ready(value: Any) -> Any:
    """``value`` with numpy arrays and scalars turned into lists and Python numbers (for JSON)."""
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_ready(v) for v in value]
    if isinstance(value, (np.ndarray, np.generic)):
        return value.tolist()
    return value


class R2ZeroPersistence:
    """The file side of :class:`~sb3_r2.r2zero.R2Zero`: save, load, warm start, the replay ``D`` and the resume state.

    A mixin: it reads the algorithm's attributes and calls ``BaseAlgorithm``'s ``save``/``load`` machinery
    through ``super()``, so it goes before ``BaseAlgorithm`` in the bases.
    """

    def _excluded_save_params(self) -> list[str]:
        # the schedule is rebuilt from learning_rate by _setup_model, the last observation is reset before any
        # rollout, and the episode statistics are written as plain JSON: none of them needs pickling
        stale = [
            "lr_schedule",
            "_last_obs",
            "_last_episode_starts",
            "_last_original_obs",
            "ep_info_buffer",
            "ep_success_buffer",
        ]
        runtime = ["reward_buffer", "_search", "_sim", "_rng", "_pending_resume", "_collector", "_selfplay_stats"]
        runtime.append("_ranked_watch")
        # the self-play levers' env copy, statistics, states, and the roll-out the caller gives
        runtime += ["_aux_env", "_lever_stats", "_replay_states", "selfplay_rollout"]
        return [*super()._excluded_save_params(), *runtime, FORMAT_KEY, *stale]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return ["policy", "policy.optimizer"], []

    def _plain_description(self) -> dict[str, Any]:
        """What the safe loader needs to rebuild every value SB3 pickles, as plain JSON."""
        desc: dict[str, Any] = {"format": FORMAT_VERSION}
        for key in ("observation_space", "action_space"):
            spec = space_to_spec(getattr(self, key))
            if spec is not None:
                desc[key] = spec
        alias = next((name for name, c in self.policy_aliases.items() if c is self.policy_class), None)
        if alias is not None:
            desc["policy"] = alias
        ok, kwargs = encode_kwargs(self.policy_kwargs)
        if ok:
            desc["policy_kwargs"] = kwargs
        if callable(self.learning_rate):  # SB3's schedule classes (sb3_r2.common.schedules); a number is JSON already
            schedule = schedule_to_spec(self.learning_rate)
            if schedule is not None:
                desc["learning_rate"] = schedule
        for key in ("ep_info_buffer", "ep_success_buffer"):
            buf = getattr(self, key, None)
            if buf is not None and is_json_serializable(list(buf)):
                desc[key] = list(buf)
        return desc

    def _save_safely(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Sequence[str] | None,
        include: Sequence[str] | None,
    ) -> None:
        """The body of ``R2Zero.save`` (which stays on the class, so that ``super(R2Zero, model).save`` is still
        SB3's own save, without the plain description)."""
        self._reward_buffer_state = _json_ready(self.reward_buffer.get_state())
        data: dict[str, Any] = {}
        for key, value in self.__dict__.items():  # the config's settings as the keys of their own they always were
            data.update(self._saved_settings() if key == "_config" else {key: value})
        excluded = set(exclude or []).union(self._excluded_save_params())
        if include is not None:
            excluded = excluded.difference(include)
        state_dicts, torch_variables = self._get_torch_save_params()
        excluded.update(name.split(".")[0] for name in state_dicts + torch_variables)
        for name in excluded:
            data.pop(name, None)
        if "action_space" in data and isinstance(self.action_space, spaces.Discrete):
            # the env's masked Discrete holds a bound method of the env: SB3 would pickle the whole env
            data["action_space"] = spaces.Discrete(int(self.action_space.n), start=int(self.action_space.start))
        data[FORMAT_KEY] = self._plain_description()
        rebuilt = {"observation_space", "action_space", "policy_class", "policy_kwargs"} | data[FORMAT_KEY].keys()
        pickled = [k for k, v in data.items() if not is_json_serializable(v) and k not in rebuilt]
        if pickled:
            warnings.warn(
                f"R2Zero.save: {', '.join(map(repr, pickled))} cannot be written as JSON and is pickled; "
                "loading this file will need trust_pickle=True (or custom_objects)",
                stacklevel=3,  # the caller of R2Zero.save
            )
        pytorch_variables = {name: recursive_getattr(self, name) for name in torch_variables}
        params = self.get_parameters()

        def write(f: Any) -> None:
            save_to_zip_file(f, data=data, params=params, pytorch_variables=pytorch_variables)

        if isinstance(path, (str, os.PathLike)):
            target = pathlib.Path(path)
            if target.suffix == "":
                target = target.with_suffix(".zip")
            target.parent.mkdir(parents=True, exist_ok=True)
            atomic_write(target, write)
        else:
            write(path)

    @classmethod
    def _read_safely(
        cls,
        path: str | pathlib.Path | io.BufferedIOBase,
        custom_objects: dict[str, Any] | None,
        trust_pickle: bool,
    ) -> tuple[bytes, dict[str, Any], dict[str, Any]]:
        """The file's bytes, its ``data`` as plain JSON and ``custom_objects`` that leave SB3 nothing to unpickle."""
        blob, raw = read_model_zip(path)
        src = os.fspath(path) if isinstance(path, (str, os.PathLike)) else "<stream>"
        missing = [k for k in ("policy_class", "observation_space", "action_space") if k not in raw]
        if missing:
            raise ValueError(f"{src} is not a saved R2Zero model: its data has no {missing[0]!r}")
        objs = safe_custom_objects(
            raw, src, policy_aliases=cls.policy_aliases, custom_objects=custom_objects, trust_pickle=trust_pickle
        )
        check_member_sizes(blob, src, cls._network_bytes(raw, objs, src))
        return blob, raw, objs

    @classmethod
    def _network_bytes(cls, raw: dict[str, Any], objs: dict[str, Any], src: str) -> int | None:
        """Bytes of the network the file's settings describe (:func:`~sb3_r2.r2zero.file_bounds.network_bytes`), or
        ``None`` where a setting it needs is only pickled (a trusted file)."""
        if not all(k in objs for k in ("policy_class", "observation_space", "action_space")):
            return None
        policy, obs, act = objs["policy_class"], objs["observation_space"], objs["action_space"]
        kwargs = objs.get("policy_kwargs", raw.get("policy_kwargs") or {})
        if not (isinstance(policy, type) and issubclass(policy, th.nn.Module)) or not isinstance(kwargs, dict):
            return None
        if ":serialized:" in kwargs:  # left pickled for a trusted file
            return None
        return network_bytes(policy, obs, act, kwargs, src)

    @classmethod
    def _check_saved_settings(cls, raw: dict[str, Any], objs: dict[str, Any], overrides: dict[str, Any], src: str) -> None:
        """Run the constructor's checks on the file's settings (SB3's load sets them without any), so that a
        corrupt or crafted value fails here, in one line, and not somewhere in a later search."""
        names = {*R2ZeroConfig.names(), *_BASE_SETTINGS, "seed"}  # the constructor's arguments without side effects
        settings: dict[str, Any] = {}
        for k in names:
            if k in overrides:
                settings[k] = overrides[k]
            elif k in objs:
                settings[k] = objs[k]
            elif k in raw and k not in serialized_keys({k: raw[k]}):  # a trusted pickled value is checked after loading
                settings[k] = raw[k]
        policy = objs.get("policy_class", raw.get("policy_class"))
        if not serialized_keys({"p": policy}) and not (isinstance(policy, type) and issubclass(policy, th.nn.Module)):
            raise ValueError(f"{src}: bad policy_class {str(policy)[:80]!r}")
        lr = settings.get("learning_rate", 1.0)
        if not callable(lr) and (isinstance(lr, bool) or not isinstance(lr, (int, float))):
            raise ValueError(f"{src}: bad setting learning_rate={lr!r}")
        try:
            cls(next(iter(cls.policy_aliases)), None, device="cpu", _init_setup_model=False, **settings)
        except (ValueError, TypeError) as e:
            raise ValueError(f"{src}: bad setting: {str(e).splitlines()[0]}") from None

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfR2Zero],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        *,
        trust_pickle: bool = False,
        **kwargs: Any,
    ) -> SelfR2Zero:
        """SB3's ``load``, without unpickling anything from the file.

        Every value SB3 would unpickle is rebuilt from the plain description :meth:`save` writes, and the
        network tensors are read with ``torch.load(weights_only=True)``. A file that could only be read by
        unpickling (a key that cannot be rebuilt, a file saved by an older version, a schedule other than SB3's) is
        refused with a :class:`~sb3_r2.common.serialization.UnsafeFileError`, unless ``trust_pickle`` or that
        key is in ``custom_objects``.

        An ``env`` whose observation differs only in keys the set network does not read (anything but
        ``"actions"``/``"action_mask"``) is accepted, and its space replaces the saved one.

        :param trust_pickle: let SB3 unpickle what cannot be rebuilt; only for a file you trust, since
            unpickling can run any code.
        :raises FileNotFoundError: no such file.
        :raises ValueError: not a saved model (no ``data`` or weights), or unpickling would be needed.
        """
        blob, raw, objs = cls._read_safely(path, custom_objects, trust_pickle)
        if env is not None and isinstance(env.observation_space, spaces.Dict) and "actions" in env.observation_space.spaces:
            saved = objs.get("observation_space")
            if saved is None and trust_pickle:  # an old file: its space exists only pickled
                saved = json_to_data(json.dumps({"observation_space": raw["observation_space"]}))["observation_space"]
            if saved is not None and compatible_observation_space(saved, env.observation_space):
                objs = {**objs, "observation_space": env.observation_space, **(custom_objects or {})}
        src = os.fspath(path) if isinstance(path, (str, os.PathLike)) else "<stream>"
        cls._check_saved_settings(raw, objs, kwargs, src)
        try:
            model = super().load(io.BytesIO(blob), env=env, device=device, custom_objects=objs, **kwargs)
        except pickle.UnpicklingError:  # a .pth that torch's weights_only reader refused
            raise ValueError(_unsafe_tensors_message(src)) from None
        except RuntimeError as e:
            lines = [ln.strip() for ln in str(e).splitlines() if ln.strip()]
            if not lines or not lines[0].startswith("Error(s) in loading state_dict"):
                raise
            raise ValueError(f"{src}: its network does not match its settings ({' '.join(lines[1:2]) or lines[0]})") from None
        except (KeyError, TypeError, AttributeError, IndexError, AssertionError) as e:  # a data value of the wrong kind
            raise ValueError(f"{src} is not a valid R2Zero model ({type(e).__name__}: {str(e).splitlines()[0]})") from None
        except ValueError as e:  # e.g. torch's: an optimizer state whose groups do not fit the network
            if src in str(e):
                raise
            raise ValueError(f"{src}: {str(e).splitlines()[0]}") from None
        desc = model.__dict__.pop(FORMAT_KEY, None)
        window = model._stats_window_size
        if isinstance(window, bool) or not isinstance(window, int) or window < 1:
            raise ValueError(f"{src}: bad setting _stats_window_size={window!r}")
        for name in _COUNTERS:  # what a resumed run counts on: a string or a negative count fails here, not mid-run
            value = getattr(model, name, 0)
            if isinstance(value, bool) or not isinstance(value, int) or value < 0:
                raise ValueError(f"{src}: bad counter {name}={str(value)[:40]!r} (a non-negative integer)")
        if "trained_on" in raw:
            model.trained_on = check_trained_on(raw["trained_on"], src)
        else:  # a file from before the metadata: what its saved observation space tells (the side is unknown)
            spec = desc.get("observation_space") if isinstance(desc, dict) else None
            model.trained_on = trained_on_from_space(spec if spec is not None else model.observation_space)
        if isinstance(desc, dict):
            if isinstance(desc.get("ep_info_buffer"), list):
                model.ep_info_buffer = deque(desc["ep_info_buffer"], maxlen=window)
            if isinstance(desc.get("ep_success_buffer"), list):
                model.ep_success_buffer = deque(desc["ep_success_buffer"], maxlen=window)
        return model

    @classmethod
    def warm_start(
        cls: type[SelfR2Zero],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv,
        *,
        device: th.device | str = "auto",
        trust_pickle: bool = False,
        **kwargs: Any,
    ) -> SelfR2Zero:
        """A new model for ``env`` that starts from the network of a model saved for another instance size.

        The set network's weights do not depend on the number of candidates ``K`` or of items, so a model
        trained on 10 items can seed training on 50 (the paper trains one network per size from scratch;
        this is the cheaper curriculum). Network and Adam state come from ``path``, and so do the settings
        unless ``kwargs`` override them; the ranked-reward buffer, the replay ``D`` and the counters start
        empty, because returns at another size rank differently.

        :param path: a file written by :meth:`save`; read as :meth:`load` reads it (nothing unpickled).
        :param env: the env to train on; its candidate features must match the saved model's
            (same dimension).
        :param device: ``"auto"``, ``"cpu"`` or ``"cuda"``.
        :param trust_pickle: as in :meth:`load`.
        :param kwargs: constructor arguments that replace the saved settings (``seed``, ``n_simulations``...).
        :raises ValueError: the env's candidates have other features than the saved model's, or the file
            needs unpickling.
        """
        src = os.fspath(path) if isinstance(path, (str, os.PathLike)) else "<stream>"
        blob, raw, objs = cls._read_safely(path, None, trust_pickle)
        cls._check_saved_settings(raw, objs, kwargs, src)
        try:
            data, params, _ = load_from_zip_file(io.BytesIO(blob), device="cpu", custom_objects=objs)
        except pickle.UnpicklingError:
            raise ValueError(_unsafe_tensors_message(src)) from None
        if data is None or params is None or "policy" not in params or "observation_space" not in data:
            raise ValueError(f"{src} is not a saved R2Zero model")
        saved_obs = data["observation_space"]
        try:
            saved_f = saved_obs["actions"].shape[1]
        except (KeyError, TypeError, IndexError):
            raise ValueError(f"{src} is not a candidate-set R2Zero model (no 'actions' observation)") from None
        obs_space = env.observation_space
        new_f = obs_space["actions"].shape[1] if isinstance(obs_space, spaces.Dict) and "actions" in obs_space.spaces else None
        if new_f != saved_f:
            raise ValueError(f"{src} scores candidates with {saved_f} features, the env's have {new_f}")
        settings = {k: data[k] for k in (*R2ZeroConfig.names(), *_BASE_SETTINGS) if k in data}
        settings.update(kwargs)
        try:
            model = cls(data["policy_class"], env, device=device, **settings)
        except TypeError as e:  # e.g. policy_kwargs the policy does not take
            raise ValueError(f"{src}: bad setting: {str(e).splitlines()[0]}") from None
        try:
            model.policy.load_state_dict(params["policy"])
        except RuntimeError as e:  # other layer sizes: torch lists every mismatch, the first line says enough
            raise ValueError(f"the network in {src} has another architecture: {str(e).splitlines()[0]}") from None
        if "policy.optimizer" in params:
            try:
                model.policy.optimizer.load_state_dict(params["policy.optimizer"])
            except (ValueError, KeyError, TypeError, IndexError, RuntimeError) as e:
                why = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
                raise ValueError(f"{src}: its optimizer state does not fit its network ({why[:160]})") from None
        return model

    def save_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase) -> None:
        """Write the replay ``D`` to ``path`` as an ``.npz`` of plain arrays (atomically; see :meth:`GameReplay.save`).

        The name is kept as given (no suffix is added)."""
        self.replay_buffer.save(path)

    def load_replay_buffer(self, path: str | pathlib.Path | io.BufferedIOBase, *, trust_pickle: bool = False) -> None:
        """Restore ``D`` from :meth:`save_replay_buffer`, read with ``allow_pickle=False``.

        :param trust_pickle: also read a pickled replay written by an older version (unpickling can run
            code: only for a file you trust).
        :raises ValueError: not a replay file (a pickle without ``trust_pickle``), or inconsistent arrays.
        """
        if trust_pickle and is_pickle(path):
            buf = load_from_pkl(path, self.verbose)
            if not isinstance(buf, GameReplay):
                raise TypeError(f"{path} does not hold an R2Zero replay buffer (got {type(buf).__name__})")
        else:
            buf = GameReplay.load(path, max_bytes=replay_bytes_bound(self.observation_space, self.replay_games))
        self.replay_buffer = buf
        self._replay_states.clear()  # reanalyse: the loaded games have no states

    def _get_resume_state(self) -> dict[str, Any]:
        """The random states a resumed run needs, as plain JSON (a safe loader reads them without pickle)."""
        state: dict[str, Any] = {
            "iteration": int(self._iteration),
            "rng": self._rng.bit_generator.state,
            "torch": bytes(th.get_rng_state().tolist()).hex(),
        }
        if self.device.type == "cuda":
            state["cuda"] = bytes(th.cuda.get_rng_state(self.device).tolist()).hex()
        base = getattr(self.env.envs[0], "unwrapped", None) if isinstance(self.env, DummyVecEnv) else None
        if base is not None and hasattr(base, "np_random"):
            env_state: dict[str, Any] = {"np_random": base.np_random.bit_generator.state}
            nxt = getattr(base, "_next_instance", None)  # an env cycling through an instance list
            if isinstance(nxt, (int, np.integer)) and not isinstance(nxt, bool):
                env_state["next_instance"] = int(nxt)
            state["env"] = env_state
        return state

    def _set_resume_state(self, state: dict[str, Any]) -> None:
        """Restore :meth:`_get_resume_state` (the env's part only into an env of the same kind)."""
        try:
            self._rng.bit_generator.state = state["rng"]
            th.set_rng_state(th.tensor(list(bytes.fromhex(state["torch"])), dtype=th.uint8))
            if "cuda" in state and self.device.type == "cuda":
                th.cuda.set_rng_state(th.tensor(list(bytes.fromhex(state["cuda"])), dtype=th.uint8), self.device)
            env_state = state.get("env")
            base = getattr(self.env.envs[0], "unwrapped", None) if isinstance(self.env, DummyVecEnv) else None
            if env_state is not None and base is not None and hasattr(base, "np_random"):
                base.np_random = generator_from_state(env_state["np_random"])
                if "next_instance" in env_state and hasattr(base, "_next_instance"):
                    base._next_instance = int(env_state["next_instance"])
        except (AttributeError, KeyError, TypeError, ValueError, RuntimeError) as e:
            raise ValueError(f"the model's saved random states cannot be restored ({type(e).__name__}: {e})") from None
