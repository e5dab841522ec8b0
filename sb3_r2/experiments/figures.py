"""The benchmark's figures in the paper's layout: fig. 5's box plots and fig. 4's packing pictures (matplotlib).

Shared by ``sb3-r2 benchmark`` (:mod:`sb3_r2.experiments.benchmark`) and ``benchmarks/side30.py``. Every figure gives
a method the same colour (:func:`method_colour`), draws each instance's reward as a point over its box (so a box
flat at 1.0 still shows how many instances it holds), keeps rewards of 0.0 (no packing found, e.g. CP-SAT out of
time) from stretching the axis and says so on the figure, and draws the packings of one figure at one scale,
with axes and the instance's id.
"""

from __future__ import annotations

import os
import zlib

import numpy as np

from sb3_r2.envs.instances import load_solutions

__all__ = ["METHOD_COLOURS", "box_plot", "method_colour", "packing_figure", "packing_pictures"]

#: one fixed colour per method name, the same in every figure (matplotlib's tab20, then tab20b); the names of
#: ``sb3-r2 solve --method`` and of ``benchmarks/side30.py``'s labels; variants of one method share a hue family
METHOD_COLOURS: dict[str, str] = {
    "r2": "#1f77b4",
    "r2-mix": "#aec7e8",
    "r2-paper": "#393b79",
    "r2-net": "#ff7f0e",
    "r2-cpsat": "#ffbb78",
    "supervised": "#8c564b",
    "ep": "#2ca02c",
    "ep-16x16": "#2ca02c",
    "ep-time": "#98df8a",
    "ep-cpsat": "#637939",
    "cpsat": "#9467bd",
    "cpsat-time": "#9467bd",
    "cpsat-10s": "#c5b0d5",
    "rectpack": "#e377c2",
    "mcts": "#17becf",
    "lego": "#d62728",
    "random": "#7f7f7f",
}
_SPARE = ["#bcbd22", "#8c6d31", "#e7ba52", "#843c39", "#d6616b", "#7b4173", "#ce6dbd", "#5254a3", "#9edae5", "#dbdb8d"]


def method_colour(name: str) -> str:
    """The colour of method ``name`` in every figure: :data:`METHOD_COLOURS`, else one picked from the name itself
    (a CRC, not Python's per-process ``hash``), so that it is the same in every run."""
    return METHOD_COLOURS.get(name) or _SPARE[zlib.crc32(name.encode()) % len(_SPARE)]


def box_plot(
    path: str,
    rows: list[dict],
    dim: int,
    sizes: list[int],
    methods: list[str],
    *,
    title: str,
    width_per_box: float,
    margin: float,
) -> None:
    """Save fig. 5's box plots of ``rows``' rewards for ``dim``: one group per size, one box per method (a cell
    without rows is left out), each instance a point over its box. Rewards of 0.0 are left out of the axis range:
    they are drawn as triangles on its lower edge and counted in a note on the figure. Needs matplotlib, with a
    backend chosen by the caller."""
    import matplotlib.pyplot as plt

    # 1.3 inches more for the legend, outside the axes
    fig, ax = plt.subplots(figsize=(margin + 1.3 + width_per_box * len(sizes) * max(len(methods), 1) / 4, 4))
    width = 0.8 / max(len(methods), 1)
    cells = {
        (m, i): np.array([float(r["reward"]) for r in rows if (int(r["dim"]), int(r["n_items"]), r["method"]) == (dim, n, m)])
        for m in methods
        for i, n in enumerate(sizes)
    }
    positive = np.concatenate([v[v > 0] for v in cells.values()] + [np.ones(1)])
    low = max(0.0, float(positive.min()) - 0.03)
    zeros: list[str] = []
    # jitter from a fixed seed: the same figure from the same rows
    rng = np.random.default_rng(0)
    for k, m in enumerate(methods):
        colour = method_colour(m)
        keep = [i for i in range(len(sizes)) if len(cells[m, i])]
        pos = [i + (k - (len(methods) - 1) / 2) * width for i in keep]
        bp = ax.boxplot([cells[m, i] for i in keep], positions=pos, widths=width * 0.9, patch_artist=True, showfliers=False)
        for b in bp["boxes"]:
            b.set_facecolor(colour)
            b.set_alpha(0.55)
        for median in bp["medians"]:
            median.set_color("black")
        for i, x in zip(keep, pos):
            v = cells[m, i]
            xs = x + rng.uniform(-0.3, 0.3, len(v)) * width
            ax.scatter(xs[v > 0], v[v > 0], s=6, color=colour, edgecolors="black", linewidths=0.3, zorder=3)
            if (v <= 0).any():
                ax.scatter(xs[v <= 0], np.full(int((v <= 0).sum()), low), marker="v", s=14, color=colour, zorder=3)
                zeros.append(f"{m} at {sizes[i]} items: {int((v <= 0).sum())} of {len(v)}")
        ax.plot([], [], color=colour, lw=6, label=m)
    ax.set_ylim(low - 0.01, 1.01)
    if zeros:
        note = "reward 0.0 (no packing), drawn as \u25bc on the axis' lower edge: " + "; ".join(zeros)
        fig.text(0.01, 0.01, note, fontsize=7, va="bottom")
    ax.set_xticks(range(len(sizes)), [str(n) for n in sizes])
    ax.set_xlabel("items")
    ax.set_ylabel("reward C*/C")
    ax.set_title(title)
    # outside the axes: inside, it hid the boxes at 1.0
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    fig.tight_layout(rect=(0, 0.04 if zeros else 0, 1, 1))
    fig.savefig(path, dpi=120)
    plt.close(fig)


def packing_pictures(out: str, dim: int, n: int, methods: list[str]) -> list[tuple[str, str, np.ndarray, np.ndarray, float]]:
    """``(method, instance id, positions, sizes, reward)`` of the first instance of ``out``'s ``{dim}d_{n}_{method}``
    solutions, per method whose file exists (fig. 4)."""
    pics = []
    for m in methods:
        path = os.path.join(out, "solutions", f"{dim}d_{n}_{m}.json")
        if os.path.exists(path):
            _, _, sols = load_solutions(path)
            s = sols[0]
            pics.append((m, s.id, np.asarray(s.positions), np.asarray(s.sizes), float(s.reward)))
    return pics


def packing_figure(path: str, panels: list[tuple[str, tuple[str, str, np.ndarray, np.ndarray, float]]]) -> None:
    """Save packings side by side (fig. 4), ``panels`` as ``(heading, packing_pictures() entry)``. The panels of one
    dimension share one scale: a larger bin is drawn larger. 2D panels have axes in item units; a 3D panel is an
    isometric view (no axes) titled with its bin's extents. Every title names the method, the instance id and the
    reward. Needs matplotlib, with a backend chosen by the caller."""
    import matplotlib.pyplot as plt

    from sb3_r2.envs.render import render_rgb

    by_dim: dict[int, np.ndarray] = {}
    for _, (_, _, pos, size, _) in panels:
        d = pos.shape[1]
        by_dim[d] = np.maximum(by_dim.get(d, np.zeros(d)), (pos + size).max(axis=0))
    fig, axes = plt.subplots(1, len(panels), figsize=(3.6 * len(panels), 3.8), squeeze=False)
    for ax, (heading, (m, inst, pos, size, reward)) in zip(axes[0], panels):
        d = pos.shape[1]
        extent = by_dim[d]
        img = render_rgb(pos, size, np.arange(len(pos)), extent=extent)
        bin_ext = "×".join(str(int(e)) for e in (pos + size).max(axis=0))
        if d == 2:
            ax.imshow(img, extent=(0, float(extent[0]), 0, float(extent[1])))
            ax.set_xlabel("x")
            ax.set_ylabel("y")
        else:
            ax.imshow(img)
            ax.axis("off")
        ax.set_title(f"{heading}\n{m}, instance {inst}: {reward:.3f} (bin {bin_ext})", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
