"""A numpy forward of :class:`~sb3_r2.r2zero.policies.SetNetwork` for the small CPU batches of tree search.

One MCTS simulation on one tree evaluates one leaf: a batch of one state with a few dozen candidates. There
torch's forward is dominated by per-operator dispatch and module calls (about 25 operators at several
microseconds each), not by arithmetic. This forward runs the same operators on numpy arrays (about a
microsecond each) and gives the products big enough to matter to torch's own ``addmm``: 2 to 3 times faster
per call at ``B = 1`` and still ahead at ``B = 50`` with one torch thread (``benchmarks/bench_network.py``).
mctx (the search library of Danihelka et al., *Policy improvement by planning with Gumbel*, ICLR 2022) avoids
the same cost by running the network ``jax.jit``-compiled; ``torch.compile`` would need a C compiler and
seconds of warm-up per process, and TorchScript keeps the per-operator dispatch.

The weights are read through zero-copy views of the parameters' CPU storage (``Tensor.numpy()`` and
``detach()`` share memory), so an optimiser step or ``load_state_dict`` (both write the parameters in place)
is seen at the next call, with no copy to go stale. Whatever replaces a parameter or its storage
(``load_state_dict(assign=True)``, ``.to(...)``, ``param.data = ...``) is noticed at the next call by the
storage addresses, and the views are rebuilt; a parameter that is no longer float32 on the CPU hands the
call back to torch.

Results equal torch's up to float32 rounding (about 1e-8 on the priors; tested with rtol 1e-5 over random
shapes and masks), and the same input gives the same output at every call.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import torch as th
from torch import nn

__all__ = ["NumpySetForward", "numpy_activation", "trimmed_width"]

_Activation = Callable[[np.ndarray], None]  # applies the activation in place


def _relu(x: np.ndarray) -> None:
    np.maximum(x, 0, out=x)


def _tanh(x: np.ndarray) -> None:
    np.tanh(x, out=x)


def _identity(x: np.ndarray) -> None:
    pass


def _sigmoid(x: np.ndarray) -> None:
    # 1 / (1 + exp(-x)) overflows exp to inf for x < -88 in float32, which gives the correct limit 0
    with np.errstate(over="ignore"):
        np.negative(x, out=x)
        np.exp(x, out=x)
    x += 1
    np.reciprocal(x, out=x)


def numpy_activation(module: nn.Module) -> _Activation | None:
    """The in-place numpy equivalent of an activation module, or ``None`` when there is none here.

    Exact classes only (a subclass may override ``forward``); ``LeakyReLU`` and ``ELU`` read their parameters
    from the instance.
    """
    kind = type(module)
    if kind is nn.ReLU:
        return _relu
    if kind is nn.Tanh:
        return _tanh
    if kind is nn.Identity:
        return _identity
    if kind is nn.Sigmoid:
        return _sigmoid
    if kind is nn.LeakyReLU:
        slope = np.float32(module.negative_slope)  # type: ignore[arg-type]

        def leaky(x: np.ndarray) -> None:
            np.multiply(x, slope, out=x, where=x < 0)

        return leaky
    return None


def _cpu_float32(t: th.Tensor) -> bool:
    return t.device.type == "cpu" and t.dtype == th.float32 and t.layout == th.strided


# OpenBLAS (numpy's BLAS in the wheels) runs a product on one thread below m * n * k = 4 * 65536 and splits it
# over every core above, which costs more than it saves at these sizes and is several times slower when the
# cores are shared; torch's kernel keeps to th.get_num_threads(). Small products stay in numpy (no torch
# dispatch, about 1 us against 5-10 us per call), larger ones go to torch.
_NUMPY_MATMUL_MAX = 4 * 65536


def trimmed_width(masks: np.ndarray) -> int:
    """Candidate slots up to the batch's last valid one (at least 1): both forwards skip the padding after it.

    :param masks: ``(B, K)`` valid candidates.
    """
    slots = np.flatnonzero(masks.any(axis=0))
    return int(slots[-1]) + 1 if len(slots) else 1


class _Linear(NamedTuple):
    weight: th.Tensor  # (out, in), detached, shares the parameter's memory
    bias: th.Tensor | None  # (out,)
    weight_t: np.ndarray  # (in, out): a transposed view of the same memory
    bias_np: np.ndarray | None


def _linear(x: np.ndarray, lin: _Linear) -> np.ndarray:
    """``x @ weight.T + bias`` for ``x`` ``(N, in)`` float32, a fresh array."""
    n_in, n_out = lin.weight_t.shape
    if x.shape[0] * n_in * n_out <= _NUMPY_MATMUL_MAX:
        y = x @ lin.weight_t
        if lin.bias_np is not None:
            y += lin.bias_np
        return y
    if not x.flags.writeable:  # th.from_numpy wants writable memory (a view of a read-only input)
        x = x.copy()
    return th.nn.functional.linear(th.from_numpy(x), lin.weight, lin.bias).numpy()


class NumpySetForward:
    """``SetNetwork.forward`` followed by the softmax of ``evaluate_numpy``, in numpy on the parameters' memory.

    :param net: a CPU :class:`~sb3_r2.r2zero.policies.SetNetwork` (see :meth:`supports`).
    """

    def __init__(self, net: nn.Module) -> None:
        if not self.supports(net):
            raise ValueError("NumpySetForward needs a SetNetwork with float32 CPU parameters and supported activations")
        self.net = net
        enc = list(net.encoder)
        self._linears: list[nn.Linear] = [*enc[0::2], net.pi_embed, net.pi_state, net.pi_out[1], *net.value_head[0::2]]
        self._enc_act = [numpy_activation(a) for a in enc[1::2]]
        self._pi_act = numpy_activation(net.pi_out[0])
        self._v_act = numpy_activation(net.value_head[1])
        self._key: list[int | None] = []
        self._weights: list[_Linear] = []

    @staticmethod
    def supports(net: nn.Module) -> bool:
        """Whether ``net`` is a SetNetwork this class computes exactly: float32 CPU parameters, known activations."""
        try:
            acts = [*list(net.encoder)[1::2], net.pi_out[0], net.value_head[1]]
            params = list(net.parameters())
        except (AttributeError, TypeError, IndexError):
            return False
        return all(numpy_activation(a) is not None for a in acts) and all(_cpu_float32(p) for p in params)

    def _current_weights(self) -> list[_Linear] | None:
        """Every linear layer's weights, shared with the parameters, or ``None`` once a parameter is no longer
        float32 on the CPU (the caller then runs torch)."""
        tensors = [lin._parameters[name] for lin in self._linears for name in ("weight", "bias")]
        # In-place writes (optimiser steps, load_state_dict) keep the storage and are read through it. Whatever
        # replaces a parameter or its storage (load_state_dict(assign=True), .to(), param.data = ...) gives a new
        # address: the old storage cannot be reused while self._weights holds views of it.
        key = [None if t is None else t.data_ptr() for t in tensors]
        if key != self._key:
            if not all(t is None or _cpu_float32(t) for t in tensors):
                return None
            self._weights = []
            for w, b in zip(tensors[0::2], tensors[1::2]):
                w, b = w.detach(), None if b is None else b.detach()
                self._weights.append(_Linear(w, b, w.numpy().T, None if b is None else b.numpy()))
            self._key = key
        return self._weights

    def __call__(self, actions: np.ndarray, masks: np.ndarray) -> tuple[np.ndarray, np.ndarray] | None:
        """:param actions: ``(B, K, F)`` candidate features.
        :param masks: ``(B, K)`` bool.
        :return: ``(priors (B, K) float64, values (B,) float64)``, as ``SetPolicy.evaluate_numpy``, or ``None``
            when the parameters have left float32 CPU storage.
        """
        weights = self._current_weights()
        if weights is None:
            return None
        n_enc = len(self._enc_act)
        b, k = masks.shape
        m = trimmed_width(masks)
        mk = masks[:, :m] if masks.dtype == np.bool_ else masks[:, :m] > 0.5  # as SetNetwork.forward
        h = np.ascontiguousarray(actions[:, :m], dtype=np.float32).reshape(b * m, -1)
        for lin, act in zip(weights[:n_enc], self._enc_act):
            h = _linear(h, lin)
            act(h)
        e = h.reshape(b, m, -1)  # (B, m, E)
        full = bool(mk.all())
        if full:
            mean = e.sum(axis=1) / np.float32(m)
            mx = e.max(axis=1)
        else:
            wt = mk.astype(np.float32)
            mean = (e * wt[:, :, None]).sum(axis=1) / np.maximum(wt.sum(axis=1, keepdims=True), np.float32(1))
            neg = np.finfo(np.float32).min
            mx = np.where(mk[:, :, None], e, neg).max(axis=1)
            mx[~mk.any(axis=1)] = 0.0
        g = np.concatenate([mean, mx], axis=1)  # (B, 2E)
        pi_embed, pi_state, pi_out, v_hidden, v_out = weights[n_enc:]
        p = _linear(h, pi_embed).reshape(b, m, -1)
        p += _linear(g, pi_state)[:, None, :]
        self._pi_act(p)  # type: ignore[misc]
        logits = _linear(p.reshape(b * m, -1), pi_out).reshape(b, m)
        if not full:
            logits[~mk] = np.finfo(np.float32).min
        logits -= logits.max(axis=1, keepdims=True)
        np.exp(logits, out=logits)
        logits /= logits.sum(axis=1, keepdims=True)
        priors = np.zeros((b, k))
        priors[:, :m] = logits
        v = _linear(g, v_hidden)
        self._v_act(v)  # type: ignore[misc]
        v = _linear(v, v_out)
        value = v[:, 0]
        if self.net.squash_value:
            np.tanh(value, out=value)  # in float32, as torch
        return priors, value.astype(np.float64)
