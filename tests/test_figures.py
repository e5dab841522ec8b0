"""The benchmark's figures: one colour per method everywhere, points over boxes, 0.0 kept off the axis range (and
said on the figure), packing panels at one scale with axes and the instance id."""

from __future__ import annotations

import pytest

matplotlib = pytest.importorskip("matplotlib", reason="the plot extra: pip install sb3-r2[plot]")
matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.colors import to_hex  # noqa: E402

from sb3_r2.baselines import METHODS  # noqa: E402
from sb3_r2.envs import BinPackEnv, check_packing  # noqa: E402
from sb3_r2.experiments.figures import METHOD_COLOURS, box_plot, method_colour, packing_figure  # noqa: E402


@pytest.fixture
def drawn(monkeypatch):
    """The figures drawn, kept open instead of closed after saving."""
    figures, close = [], plt.close
    monkeypatch.setattr(plt, "close", figures.append)
    yield figures
    for f in figures:
        close(f)


def test_every_solve_method_has_its_own_fixed_colour():
    colours = [method_colour(m) for m in METHODS]
    assert len(set(colours)) == len(METHODS) and set(METHODS) <= set(METHOD_COLOURS)
    assert method_colour("my-method") == method_colour("my-method") and method_colour("my-method").startswith("#")


def _rows(dim, n, method, rewards):
    return [{"dim": dim, "n_items": n, "method": method, "instance": f"{k}", "reward": r} for k, r in enumerate(rewards)]


def test_box_plot_points_colours_and_zero_rewards(tmp_path, drawn):
    rows = _rows(2, 10, "r2", [1.0] * 5) + _rows(2, 10, "cpsat", [0.0, 0.0, 0.9, 0.95, 1.0]) + _rows(2, 20, "r2", [0.8, 0.9])
    box_plot(str(tmp_path / "b.png"), rows, 2, [10, 20], ["r2", "cpsat"], title="t", width_per_box=1.0, margin=1.0)
    assert (tmp_path / "b.png").stat().st_size > 0
    (fig,) = drawn
    ax = fig.axes[0]
    assert 0.7 < ax.get_ylim()[0] < 0.8  # the 0.0 of cpsat does not stretch the axis down to 0
    notes = [t.get_text() for t in fig.texts]
    assert len(notes) == 1 and "reward 0.0" in notes[0] and "cpsat at 10 items: 2 of 5" in notes[0]
    points = [c for c in ax.collections if len(c.get_offsets())]
    assert sum(len(c.get_offsets()) for c in points) == len(rows)  # every instance is a point, zeros included
    assert {to_hex(c.get_facecolor()[0]) for c in points} == {method_colour("r2"), method_colour("cpsat")}
    assert {to_hex(p.get_facecolor()[:3]) for p in ax.patches} == {method_colour("r2"), method_colour("cpsat")}


def test_box_plot_without_zero_rewards_has_no_note(tmp_path, drawn):
    rows = _rows(3, 10, "lego", [0.5, 0.6])
    box_plot(str(tmp_path / "b.png"), rows, 3, [10], ["lego"], title="t", width_per_box=1, margin=1)
    assert drawn[0].texts == []


def _packing(dim, seed):
    env = BinPackEnv(dim=dim, n_items=6)
    env.reset(seed=seed)
    for _ in range(6):
        *_, info = env.step(int(np.flatnonzero(env.action_masks())[-1]))  # a poor but legal packing
    pos, size = env.packing()
    assert check_packing(env.items, pos, size) == []
    return pos, size, info["reward"]


def test_packing_panels_share_one_scale_and_name_the_instance(tmp_path, drawn):
    (p0, s0, r0), (p1, s1, r1), (p2, s2, r2) = _packing(2, 0), _packing(2, 1), _packing(3, 2)
    panels = [("2D-6", ("lego", "2d-6-0", p0, s0, r0)), ("2D-6", ("r2", "2d-6-1", p1, s1, r1))]
    panels.append(("3D", ("r2", "x", p2, s2, r2)))
    packing_figure(str(tmp_path / "p.png"), panels)
    (fig,) = drawn
    a0, a1, a2 = fig.axes
    common = np.maximum((p0 + s0).max(axis=0), (p1 + s1).max(axis=0))
    for ax in (a0, a1):  # the same item units on both 2D panels: a larger bin is drawn larger
        assert ax.images[0].get_extent() == [0, common[0], 0, common[1]] and ax.axison
        assert ax.get_xlim() == a0.get_xlim() and ax.get_ylim() == a0.get_ylim()
    assert "lego, instance 2d-6-0: " in a0.get_title() and "r2, instance 2d-6-1: " in a1.get_title()
    bin0 = "×".join(str(int(e)) for e in (p0 + s0).max(axis=0))
    assert f"{r0:.3f} (bin {bin0})" in a0.get_title() and "instance x" in a2.get_title()


def test_redraw_figures_draws_every_box_plot_from_the_stored_rows(tmp_path):
    import importlib.util
    from pathlib import Path

    script = Path(__file__).resolve().parents[1] / "benchmarks" / "redraw_figures.py"
    spec = importlib.util.spec_from_file_location("redraw_figures", script)
    redraw_figures = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(redraw_figures)
    results = tmp_path / "results"
    results.mkdir()
    for files, *_ in redraw_figures.FIGURES.values():
        for name in files:
            lines = ["dim,n_items,method,instance,reward,seconds"]
            lines += [f"{d},10,{m},{d}d-10-{k},{0.5 + k / 10},0.1" for d in (2, 3) for m in ("lego", "r2") for k in range(3)]
            (results / name).write_text("\n".join(lines) + "\n")
    written = redraw_figures.redraw(results, tmp_path / "figures")
    stems = [stem.format(d=d) for stem in redraw_figures.FIGURES for d in (2, 3)]
    assert sorted(Path(p).name for p in written) == sorted(f"{s}.png" for s in stems)
    assert all(Path(p).stat().st_size > 0 for p in written)
