"""Model and replay files that load without running code, and atomic writes.

An SB3 model zip holds a JSON ``data`` entry in which every value that is not JSON is cloudpickled (a
dict with a ``":serialized:"`` key); SB3's loader unpickles them, and unpickling a crafted file runs
whatever code it names. :meth:`R2Zero.save <sb3_r2.r2zero.R2Zero.save>` therefore also writes, under
:data:`FORMAT_KEY`, everything needed to rebuild those values from plain JSON (spaces, the policy alias,
the policy keyword arguments, a learning-rate schedule of SB3's classes: :mod:`sb3_r2.common.schedules`), and
:func:`safe_custom_objects` hands SB3 a rebuilt object for every pickled key, so SB3 unpickles nothing. A pickled
key that cannot be rebuilt (an extra key, a file from an older version, any other callable) is refused with
:class:`UnsafeFileError` unless the caller trusts the file. The ``.pth`` tensors of the zip are read by SB3 with
``torch.load(weights_only=True)``, which only builds tensors and plain containers.
"""

from __future__ import annotations

import io
import json
import os
import pathlib
import zipfile
import zlib
from collections.abc import Mapping
from typing import IO, Any

import numpy as np
import torch as th
from gymnasium import spaces

from sb3_r2.common.schedules import schedule_from_spec

__all__ = [
    "FORMAT_KEY",
    "FORMAT_VERSION",
    "UnsafeFileError",
    "decode_kwargs",
    "check_member_sizes",
    "encode_kwargs",
    "read_model_zip",
    "safe_custom_objects",
    "serialized_keys",
    "space_from_spec",
    "space_to_spec",
]

#: ``data`` key of the plain description written by ``R2Zero.save``.
FORMAT_KEY = "_sb3_r2"
#: Version of that description.
FORMAT_VERSION = 1
#: A ``data`` entry larger than this is refused before it is decompressed.
MAX_DATA_BYTES = 64 * 2**20
#: A ``.pth`` member may decompress to at most this many times the bytes of the network the settings describe
#: (the optimizer's holds two moments per weight), plus :data:`MEMBER_SLACK_BYTES`.
TENSOR_ROOM = 3
#: Room for the pickled structure and records of a member beyond its tensors, and the size of any other member.
MEMBER_SLACK_BYTES = 2**20
#: The bound of a ``.pth`` member when the network's size is unknown (a trusted file whose policy is pickled).
MAX_MEMBER_BYTES = 2**30
#: Most elements of a described ``Box`` (its bounds are built as arrays: a crafted shape must not exhaust memory;
#: a 3D env with 1,000 items has about 3.1e5).
MAX_BOX_SIZE = 2**22

#: Pickled SB3 keys whose value does not matter after loading (``_setup_model`` rebuilds the schedule; the
#: last observation is reset before any rollout; episode statistics come back from the plain description).
_HARMLESS = ("lr_schedule", "_last_obs", "_last_episode_starts", "_last_original_obs", "ep_info_buffer", "ep_success_buffer")

_DTYPES = {
    np.dtype(t).name: np.dtype(t)
    for t in (np.bool_, np.int8, np.int16, np.int32, np.int64, np.uint8, np.uint16, np.uint32, np.uint64)
    + (np.float16, np.float32, np.float64)
}


class UnsafeFileError(ValueError):
    """A file that could only be read by unpickling (which can run code), and the caller did not trust it."""


def _dtype(name: Any) -> np.dtype:
    if not isinstance(name, str) or name not in _DTYPES:
        raise ValueError(f"unsupported dtype {name!r}")
    return _DTYPES[name]


def _bound(values: np.ndarray) -> Any:
    """A Box bound as JSON: one number when it is uniform, else nested lists."""
    flat = values.reshape(-1)
    if flat.size and np.all(flat == flat[0]):
        return flat[0].item()
    return values.tolist()


def space_to_spec(space: spaces.Space) -> dict[str, Any] | None:
    """A JSON description of ``space`` (``Box``, ``Discrete``, ``MultiBinary``, ``MultiDiscrete``, ``Dict``,
    ``Tuple``), or ``None`` for any other space. Subclasses are described as their base space (e.g. the
    env's masked ``Discrete`` as a plain ``Discrete``)."""
    if isinstance(space, spaces.Box):
        if space.dtype.name not in _DTYPES:
            return None
        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": space.dtype.name,
            "low": _bound(space.low),
            "high": _bound(space.high),
        }
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "n": np.asarray(space.n).tolist()}
    if isinstance(space, spaces.MultiDiscrete):
        if space.dtype.name not in _DTYPES:
            return None
        return {"type": "MultiDiscrete", "nvec": space.nvec.tolist(), "start": space.start.tolist(), "dtype": space.dtype.name}
    if isinstance(space, (spaces.Dict, spaces.Tuple)):
        subs = space.spaces.items() if isinstance(space, spaces.Dict) else enumerate(space.spaces)
        specs = {k: space_to_spec(s) for k, s in subs}
        if any(s is None for s in specs.values()):
            return None
        if isinstance(space, spaces.Tuple):
            return {"type": "Tuple", "spaces": list(specs.values())}
        if not all(isinstance(k, str) for k in specs):
            return None
        return {"type": "Dict", "spaces": specs}
    return None


def _array(value: Any, shape: tuple[int, ...], dtype: np.dtype) -> np.ndarray:
    arr = np.asarray(value, dtype=dtype)
    if arr.ndim == 0:
        return np.full(shape, arr, dtype=dtype)
    if arr.shape != shape:
        raise ValueError(f"a Box bound of shape {arr.shape} for a space of shape {shape}")
    return arr


def space_from_spec(spec: Any, depth: int = 0) -> spaces.Space:
    """The space described by :func:`space_to_spec`.

    :raises ValueError: a malformed description.
    """
    if depth > 8 or not isinstance(spec, Mapping):
        raise ValueError(f"not a space description: {str(spec)[:80]!r}")
    kind = spec.get("type")
    try:
        if kind == "Box":
            shape = tuple(int(s) for s in spec["shape"])
            if any(s < 0 for s in shape) or np.prod(shape, dtype=np.float64) > MAX_BOX_SIZE:
                raise ValueError(f"bad Box shape {shape}")
            dtype = _dtype(spec["dtype"])
            return spaces.Box(_array(spec["low"], shape, dtype), _array(spec["high"], shape, dtype), shape, dtype)
        if kind == "Discrete":
            return spaces.Discrete(int(spec["n"]), start=int(spec.get("start", 0)))
        if kind == "MultiBinary":
            n = spec["n"]
            return spaces.MultiBinary(int(n) if isinstance(n, int) else [int(x) for x in n])
        if kind == "MultiDiscrete":
            dtype = _dtype(spec.get("dtype", "int64"))
            return spaces.MultiDiscrete(
                np.asarray(spec["nvec"], dtype=dtype), dtype=dtype, start=np.asarray(spec["start"], dtype)
            )
        if kind == "Dict":
            subs = spec["spaces"]
            if not isinstance(subs, Mapping):
                raise ValueError("Dict spaces must be a mapping")
            return spaces.Dict({str(k): space_from_spec(s, depth + 1) for k, s in subs.items()})
        if kind == "Tuple":
            return spaces.Tuple([space_from_spec(s, depth + 1) for s in spec["spaces"]])
    except (KeyError, TypeError, OverflowError) as e:
        raise ValueError(f"malformed {kind} space description ({type(e).__name__}: {e})") from None
    raise ValueError(f"unknown space type {kind!r}")


def _known_classes() -> dict[str, type]:
    """Classes a policy's keyword arguments may name (optimisers and activations of torch), by dotted name."""
    out: dict[str, type] = {}
    for module, base, prefix in ((th.optim, th.optim.Optimizer, "torch.optim."), (th.nn, th.nn.Module, "torch.nn.")):
        for name in dir(module):
            obj = getattr(module, name)
            if (
                isinstance(obj, type)
                and issubclass(obj, base)
                and (base is th.optim.Optimizer or obj.__module__.endswith(".activation"))
            ):
                out[prefix + name] = obj
    return out


_CLASS = ":class:"


def encode_kwargs(value: Any, depth: int = 0) -> tuple[bool, Any]:
    """``(True, json)`` for keyword arguments made of JSON values and torch optimiser / activation classes
    (written as ``{":class:": "torch.optim.Adam"}``); ``(False, None)`` for anything else."""
    if depth > 16:
        return False, None
    if value is None or isinstance(value, (bool, int, str)) or (isinstance(value, float)):
        return True, value
    if isinstance(value, type):
        names = {v: k for k, v in _known_classes().items()}
        return (True, {_CLASS: names[value]}) if value in names else (False, None)
    if isinstance(value, (list, tuple)):
        items = [encode_kwargs(v, depth + 1) for v in value]
        return (all(ok for ok, _ in items), [v for _, v in items])
    if isinstance(value, Mapping) and all(isinstance(k, str) for k in value) and _CLASS not in value:
        items = {k: encode_kwargs(v, depth + 1) for k, v in value.items()}
        return (all(ok for ok, _ in items.values()), {k: v for k, (_, v) in items.items()})
    return False, None


def decode_kwargs(value: Any, depth: int = 0) -> Any:
    """Inverse of :func:`encode_kwargs` (lists stay lists, as in SB3's JSON).

    :raises ValueError: a class outside the allowed ones, or too deep a structure.
    """
    if depth > 16:
        raise ValueError("policy keyword arguments nested too deep")
    if isinstance(value, list):
        return [decode_kwargs(v, depth + 1) for v in value]
    if isinstance(value, dict):
        if _CLASS in value:
            name = value[_CLASS]
            known = _known_classes()
            if len(value) != 1 or name not in known:
                raise ValueError(f"policy keyword arguments name an unknown class {str(name)[:80]!r}")
            return known[name]
        return {k: decode_kwargs(v, depth + 1) for k, v in value.items()}
    return value


def _source(path: Any) -> str:
    return os.fspath(path) if isinstance(path, (str, os.PathLike)) else "<stream>"


def read_model_zip(path: str | os.PathLike | IO[bytes]) -> tuple[bytes, dict[str, Any]]:
    """The bytes of an SB3 model zip and its ``data`` entry parsed as JSON, unpickling nothing.

    The bytes are read once, so the checks and the load that follows see the same file. As SB3 does, a
    path that does not exist is retried with ``.zip`` appended.

    :raises FileNotFoundError: no such file.
    :raises ValueError: not a zip, no ``data`` entry, ``data`` not a JSON object, or no ``policy.pth``.
    """
    src = _source(path)
    if isinstance(path, (str, os.PathLike)):
        p = pathlib.Path(path)
        if not p.exists() and pathlib.Path(f"{p}.zip").exists():
            p, src = pathlib.Path(f"{p}.zip"), f"{p}.zip"
        if not p.exists():
            raise FileNotFoundError(f"model file {src} not found")
        if not p.is_file():
            raise ValueError(f"{src} is not a file")
        try:
            blob = p.read_bytes()
        except OSError as e:
            raise ValueError(f"cannot read {src}: {e.strerror or e}") from None
    else:
        blob = path.read()
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as archive:
            names = archive.namelist()
            if "data" not in names:
                raise ValueError(f"{src} is not a saved model: the zip has no 'data' entry")
            if "policy.pth" not in names:
                raise ValueError(f"{src} is not a saved R2Zero model: the zip has no network weights (policy.pth)")
            if archive.getinfo("data").file_size > MAX_DATA_BYTES:
                raise ValueError(f"{src}: its 'data' entry is larger than {MAX_DATA_BYTES // 2**20} MiB")
            text = archive.read("data").decode()
    except (zipfile.BadZipFile, zlib.error, EOFError, UnicodeDecodeError, NotImplementedError, RuntimeError) as e:
        raise ValueError(f"{src} is not a readable model zip ({type(e).__name__}: {e})") from None
    try:
        raw = json.loads(text)
    except (json.JSONDecodeError, RecursionError) as e:
        raise ValueError(f"{src}: its 'data' entry is not valid JSON ({type(e).__name__})") from None
    if not isinstance(raw, dict):
        raise ValueError(f"{src}: its 'data' entry is not a JSON object")
    return blob, raw


def check_member_sizes(blob: bytes, src: str, network_bytes: int | None) -> None:
    """Refuse a model zip whose members would decompress to more than its own settings need, before any is read.

    A ``.pth`` member (the network, the optimizer) may hold :data:`TENSOR_ROOM` times ``network_bytes`` plus
    :data:`MEMBER_SLACK_BYTES`, any other member (``data`` aside, bounded by :data:`MAX_DATA_BYTES`) the slack.
    Sizes are those the zip's directory declares: reading a member stops there (and its checksum then fails), so
    they bound what loading allocates.

    :param network_bytes: bytes of the network the file's settings describe (``None``: unknown, then
        :data:`MAX_MEMBER_BYTES` per ``.pth``).
    :raises ValueError: one line naming the file, the member and both sizes.
    """
    pth = MAX_MEMBER_BYTES if network_bytes is None else TENSOR_ROOM * network_bytes + MEMBER_SLACK_BYTES
    try:
        with zipfile.ZipFile(io.BytesIO(blob)) as archive:
            infos = archive.infolist()
    except (zipfile.BadZipFile, OSError) as e:
        raise ValueError(f"{src} is not a readable model zip ({type(e).__name__}: {e})") from None
    for info in infos:
        if info.filename == "data":
            continue
        limit = pth if info.filename.endswith(".pth") else MEMBER_SLACK_BYTES
        if info.file_size > limit:
            raise ValueError(
                f"{src}: its member {info.filename[:80]!r} would decompress to {info.file_size} bytes, more than its "
                f"settings' network can need ({limit} bytes): refusing to read it"
            )


def serialized_keys(raw: Mapping[str, Any]) -> list[str]:
    """The ``data`` keys SB3 would unpickle, in file order."""
    return [k for k, v in raw.items() if isinstance(v, dict) and ":serialized:" in v]


def _rebuild(raw: Mapping[str, Any], src: str, policy_aliases: Mapping[str, type]) -> dict[str, Any]:
    """Objects for the pickled keys that the plain description lets us rebuild."""
    fmt = raw.get(FORMAT_KEY)
    if fmt is None:
        return {}
    if not isinstance(fmt, dict) or not isinstance(fmt.get("format"), int):
        raise ValueError(f"{src}: malformed {FORMAT_KEY!r} entry")
    if fmt["format"] > FORMAT_VERSION:
        raise ValueError(f"{src} was saved by a newer sb3-r2 (model format {fmt['format']}, this one reads {FORMAT_VERSION})")
    out: dict[str, Any] = {}
    try:
        for key in ("observation_space", "action_space"):
            if key in fmt:
                out[key] = space_from_spec(fmt[key])
        alias = fmt.get("policy")
        if alias is not None:
            if not isinstance(alias, str) or alias not in policy_aliases:
                raise ValueError(f"unknown policy {str(alias)[:80]!r}")
            out["policy_class"] = policy_aliases[alias]
        if "policy_kwargs" in fmt:
            kwargs = decode_kwargs(fmt["policy_kwargs"])
            if not isinstance(kwargs, dict):
                raise ValueError("policy_kwargs is not an object")
            out["policy_kwargs"] = kwargs
        if "learning_rate" in fmt:
            out["learning_rate"] = schedule_from_spec(fmt["learning_rate"])
    except ValueError as e:
        raise ValueError(f"{src}: bad {FORMAT_KEY!r} entry: {e}") from None
    return out


def safe_custom_objects(
    raw: Mapping[str, Any],
    source: Any,
    *,
    policy_aliases: Mapping[str, type],
    custom_objects: Mapping[str, Any] | None = None,
    trust_pickle: bool = False,
) -> dict[str, Any]:
    """``custom_objects`` for SB3's loader such that it unpickles none of ``raw``'s keys.

    Every pickled key gets, in this order, the caller's object from ``custom_objects`` (the caller's own
    objects are trusted), an object rebuilt from the plain description, or a harmless placeholder for a
    value that is rebuilt anyway. Any other pickled key is refused, unless ``trust_pickle``: then it is
    left for SB3 to unpickle.

    :param raw: the ``data`` entry as parsed by :func:`read_model_zip`.
    :param source: the file (for messages).
    :param policy_aliases: the algorithm's policy names (the only classes a file may name).
    :param custom_objects: the caller's replacements.
    :param trust_pickle: let SB3 unpickle what cannot be rebuilt.
    :raises UnsafeFileError: a pickled key that cannot be rebuilt, and ``trust_pickle`` is false.
    :raises ValueError: a malformed plain description.
    """
    src = source if isinstance(source, str) else _source(source)
    objs = dict(custom_objects or {})
    rebuilt = _rebuild(raw, src, policy_aliases)
    for key in serialized_keys(raw):
        if key in objs:
            continue
        if key in rebuilt:
            objs[key] = rebuilt[key]
        elif key in _HARMLESS:
            objs[key] = None
        elif not trust_pickle:
            if FORMAT_KEY in raw:
                raise UnsafeFileError(
                    f"{src}: refusing to unpickle its data key {key!r} (unpickling can run code); pass "
                    f"trust_pickle=True (--trust-pickle) only if you trust this file, or supply {key!r} in custom_objects"
                )
            raise UnsafeFileError(
                f"{src} is not in sb3-r2's pickle-free model format (its data key {key!r} is pickled, and unpickling "
                "can run code); if you trust the file, load it once with trust_pickle=True (--trust-pickle) and save it again"
            )
    return objs
