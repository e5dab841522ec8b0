"""R2Zero's hyperparameters in one place: their defaults, what they mean and the one check of each.

:class:`R2ZeroConfig` is what :class:`~sb3_r2.r2zero.R2Zero` validates its arguments with, what a saved model's
settings are checked against on loading, and what ``sb3-r2 train`` generates its flags from (each field's
``metadata``: ``help``, and ``flag`` where the flag is not the field's name). The defaults are the R2 paper's
(Laterre et al. 2018, sec. 5) where it gives them, AlphaZero's search constants otherwise, and Gumbel
AlphaZero's (Danihelka et al. 2022) for ``search="gumbel"``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from numbers import Real
from typing import Any

from sb3_r2.common.validation import int_at_least, percentile_or_none, positive_number
from sb3_r2.search.mcts import SEARCH_KINDS  # the tree searches of make_search

__all__ = ["DEFAULTS", "SEARCH_KINDS", "UPPER_BOUNDS", "R2ZeroConfig", "R2ZeroSettings", "check_setting", "config_fields"]


#: Largest value of each integer setting: far beyond any run (the paper's are 300 simulations, 50 games, 500 games
#: in D), these keep a crafted or mistyped value from making a run allocate without bound or never finish a move.
UPPER_BOUNDS = {
    "n_simulations": 100_000,
    "episodes_per_iteration": 100_000,
    "reward_buffer_size": 10_000_000,
    "replay_games": 1_000_000,
    "batch_size": 1_000_000,
    "gradient_steps": 10_000_000,
    "n_parallel_games": 10_000,
    "max_considered_actions": 1_000_000,
    "n_threads": 1024,
    "n_workers": 4096,
    "max_policy_lag": 1_000_000,
}


def _at_most(value: int, name: str) -> int:
    high = UPPER_BOUNDS.get(name)
    if high is not None and value > high:
        raise ValueError(f"{name} must be at most {high}, got {value!r}")
    return value


def _at_least(low: int) -> Callable[[Any, str], int]:
    return lambda value, name: _at_most(int_at_least(value, low, name), name)


def _optional_float(value: Any, name: str) -> float | None:
    return None if value is None else _real(value, name)


def _real(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    return float(value)


def _fraction(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not 0 <= float(value) <= 1:
        raise ValueError(f"{name} must be in [0, 1], got {value!r}")
    return float(value)


def _finite_non_negative(value: Any, name: str) -> float:
    if isinstance(value, bool) or not isinstance(value, Real) or not 0 <= float(value) < math.inf:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return float(value)


def _temperature(value: Any, name: str) -> float | Callable[[int], float]:
    if callable(value):
        return value
    if isinstance(value, bool) or not isinstance(value, Real) or not float(value) >= 0:
        raise ValueError(f"{name} must be >= 0 or a function of the move index, got {value!r}")
    return value


def _learning_rate(value: Any, name: str) -> Any:
    if not callable(value) and (isinstance(value, bool) or not isinstance(value, Real)):
        raise ValueError(f"{name} must be a number or a schedule of the remaining progress, got {value!r}")
    return value


def _optional_threads(value: Any, name: str) -> int | None:
    return None if value is None else _at_most(int_at_least(value, 1, name), name)


def _search(value: Any, name: str) -> str:
    if value not in SEARCH_KINDS:
        raise ValueError(f"{name} must be one of {', '.join(map(repr, SEARCH_KINDS))}, got {value!r}")
    return str(value)


def _bool(value: Any, name: str) -> bool:
    if not isinstance(value, bool):
        raise ValueError(f"{name} must be True or False, got {value!r}")
    return value


def _ray_address(value: Any, name: str) -> str | None:
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise ValueError(f"{name} must be None (a local Ray), 'auto' or 'ray://host:port', got {value!r}")
    return value


def _setting(default: Any, check: Callable[[Any, str], Any], help: str, **cli: Any) -> Any:
    """A field with its default, its check ``check(value, name) -> value`` and the ``sb3-r2 train`` flag's help
    (``cli``: ``flag`` when it is not the field's name, ``type``, the name of the parser of its text, or ``choices``,
    or ``action`` for a switch; ``metavar``)."""
    return field(default=default, metadata={"check": check, "help": help, **cli})


@dataclass
class R2ZeroConfig:
    """The hyperparameters of :class:`~sb3_r2.r2zero.R2Zero` (see its docstring for each), checked on construction.

    Building one validates every field (one line naming the first bad one, :class:`ValueError`) and normalises
    the values (integers to ``int``, numbers to ``float``).
    """

    percentile: float | None = _setting(
        75.0, percentile_or_none, "ranking percentile alpha, or 'none' (default: 75)", type="percentile_or_none"
    )
    max_reward: float | None = _setting(
        1.0, _optional_float, "return that always ranks +1, or 'none' (1)", type="optional_float"
    )
    n_simulations: int = _setting(
        300, _at_least(1), "MCTS simulations per move (default: 300)", type="positive_int", flag="--simulations"
    )
    episodes_per_iteration: int = _setting(50, _at_least(1), "games per iteration (default: 50)", type="positive_int")
    reward_buffer_size: int = _setting(250, _at_least(1), "ranked-reward buffer size (default: 250)", type="positive_int")
    replay_games: int = _setting(500, _at_least(1), "games kept in the replay D (default: 500)", type="positive_int")
    batch_size: int = _setting(32, _at_least(1), "mini-batch size (default: 32)", type="positive_int")
    gradient_steps: int = _setting(50, _at_least(0), "Adam steps per iteration (default: 50)", type="non_negative_int")
    learning_rate: Any = _setting(1e-3, _learning_rate, "Adam learning rate (default: 1e-3)", type="float")
    c_puct: float = _setting(1.25, positive_number, "PUCT exploration constant (default: 1.25)", type="float")
    dirichlet_alpha: float = _setting(0.3, positive_number, "root Dirichlet noise concentration (default: 0.3)", type="float")
    dirichlet_fraction: float = _setting(0.25, _fraction, "root noise weight, 0 = off (default: 0.25)", type="float")
    temperature: Any = _setting(1.0, _temperature, "move sampling temperature, 0 = greedy (default: 1)", type="float")
    n_parallel_games: int = _setting(50, _at_least(1), "games searched in lockstep (default: 50)", type="positive_int")
    search: str = _setting("puct", _search, "tree search: puct, or gumbel (Gumbel AlphaZero)", choices=SEARCH_KINDS)
    max_considered_actions: int = _setting(
        16, _at_least(1), "root actions Gumbel samples and halves (default: 16)", type="positive_int", metavar="N"
    )
    gumbel_scale: float = _setting(
        1.0, _finite_non_negative, "scale of Gumbel's self-play draws, 0 = none (default: 1)", type="finite_non_negative_float"
    )
    value_loss_coef: float = _setting(1.0, _real, "weight of the value loss (default: 1)", type="float")
    n_threads: int | None = _setting(
        1, _optional_threads, "torch CPU threads (default: 1; small batches)", type="positive_int", flag="--threads"
    )
    # distributed self-play (sb3_r2.r2zero.distributed_selfplay): hardware settings, saved but never needed to load
    n_workers: int = _setting(
        0, _at_least(0), "Ray self-play workers, 0 = play in-process (default: 0)", type="non_negative_int", flag="--workers"
    )
    ray_address: str | None = _setting(
        None, _ray_address, "Ray to join: auto or ray://host:port (default: a local Ray)", type="str", metavar="ADDRESS"
    )
    async_selfplay: bool = _setting(
        False, _bool, "workers keep playing while the learner trains (bounded by --max-policy-lag)", action="store_true"
    )
    max_policy_lag: int = _setting(
        1, _at_least(1), "async: iterations a game's weights may lag the learner's (default: 1)", type="positive_int"
    )
    chunk_games: int = _setting(
        25,
        _at_least(1),
        "workers: games per chunk, at most n_parallel_games; not the worker count, so results do not depend on it "
        "(default: 25, two chunks of the 50 games)",
        type="positive_int",
        metavar="N",
    )
    # self-play levers (sb3_r2.r2zero.selfplay_levers, docs/training.md), each off by default until it wins at equal CPU
    selfplay_rollout_mix: float = _setting(
        0.0, _fraction, "expert self-play: lambda of the ep roll-out in leaf values, 0 = off (default: 0)", type="float"
    )
    selfplay_incumbent: bool = _setting(
        False,
        _bool,
        "expert self-play: the ranking buffer B holds each game's best packing its search found (else the played one)",
        action="store_true",
    )
    mirror_augment: bool = _setting(
        False, _bool, "add every game's x- (3D: x-, y-, xy-) mirrored states to D", action="store_true"
    )
    self_competition: bool = _setting(
        False,
        _bool,
        "rank each game against the network's greedy play of the same instance, not the buffer's percentile",
        action="store_true",
    )
    reanalyse_fraction: float = _setting(
        0.0, _fraction, "share of each mini-batch given policy targets of a new search, 0 = off (default: 0)", type="float"
    )
    reanalyse_simulations: int = _setting(
        8, _at_least(1), "simulations of the reanalyse search (default: 8)", type="positive_int", metavar="N"
    )

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):
            setattr(self, f.name, f.metadata["check"](getattr(self, f.name), f.name))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The field names, in order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    def as_dict(self) -> dict[str, Any]:
        return {name: getattr(self, name) for name in self.names()}


def config_fields() -> tuple[dataclasses.Field, ...]:
    """The fields of :class:`R2ZeroConfig` (for generating command-line flags)."""
    return dataclasses.fields(R2ZeroConfig)


def check_setting(name: str, value: Any) -> Any:
    """The one check of the hyperparameter ``name`` applied to ``value`` (normalised).

    :raises ValueError: a bad value, or no such hyperparameter.
    """
    fields = {f.name: f for f in config_fields()}
    if name not in fields:
        raise ValueError(f"unknown R2Zero setting {name!r}")
    return fields[name].metadata["check"](value, name)


#: the defaults
DEFAULTS = R2ZeroConfig()


def _read_only(name: str) -> property:
    def get(self: R2ZeroSettings) -> Any:
        return getattr(self._config, name)

    return property(get, doc=f"The ``{name}`` setting (read-only; :class:`R2ZeroConfig`).")


class R2ZeroSettings:
    """Mixed into :class:`~sb3_r2.r2zero.R2Zero`: the model keeps its :class:`R2ZeroConfig` and every setting is a
    read-only property of it (``model.n_simulations``), except ``learning_rate``, which SB3's ``BaseAlgorithm``
    holds (with its schedule).

    Loading (SB3's ``load`` writes the file's settings and its keyword arguments, such as ``n_workers``, into the
    instance's ``__dict__``, where the properties hide them) ends in :meth:`_adopt_loaded_settings`, and saving writes
    the settings as the separate keys they always were (:meth:`_saved_settings`).
    """

    _config: R2ZeroConfig
    learning_rate: Any

    @property
    def config(self) -> R2ZeroConfig:
        """A copy of the settings (``learning_rate`` as it is now)."""
        return dataclasses.replace(self._config, learning_rate=self.learning_rate)

    def _adopt_loaded_settings(self) -> None:
        """Move settings written into the instance's ``__dict__`` into the config, checked again."""
        names = [name for name in R2ZeroConfig.names() if name != "learning_rate"]  # BaseAlgorithm's attribute stays
        loaded = {name: self.__dict__.pop(name) for name in names if name in vars(self)}
        if loaded:
            self._config = dataclasses.replace(self._config, **loaded, learning_rate=self.learning_rate)

    def _saved_settings(self) -> dict[str, Any]:
        """The settings as a saved model's ``data`` holds them (``learning_rate`` is BaseAlgorithm's own key)."""
        return {name: getattr(self._config, name) for name in R2ZeroConfig.names() if name != "learning_rate"}


for _name in R2ZeroConfig.names():
    if _name != "learning_rate":
        setattr(R2ZeroSettings, _name, _read_only(_name))
del _name
