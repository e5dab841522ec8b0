"""Every shipped bin-packing model: its ``trained_on`` cell, loading without unpickling, the nearest-model choice sending
its own cell to it, and one instance of that cell solved with it (``sb3-r2 solve --method r2-net``)."""

from __future__ import annotations

import pytest
from stable_baselines3.common import save_util

from sb3_r2 import R2Zero
from sb3_r2.envs import check_packing, load_instances, load_solutions, packing_reward
from sb3_r2.experiments.cli import main
from sb3_r2.r2zero import shipped

R2 = [m for m in shipped.shipped_models("r2") if m.trained_on.get("problem") == "binpack"]
BINPACK = R2 + [m for m in shipped.shipped_models("supervised") if m.trained_on.get("problem") == "binpack"]


def test_the_shipped_binpack_models_name_their_cell():
    for m in BINPACK:
        cell = m.trained_on
        assert {"dim", "n_items", "side"} <= set(cell), m.path.name
        assert m.path.name.startswith(("binpack", "supervised")) and f"{cell['dim']}d_{cell['n_items']}" in m.path.name
        # a per-size model's file name carries its side (binpack3d_10_s30.zip); the first ones are side 10
        assert (f"_s{cell['side']}" in m.path.name) == (cell["side"] != 10), m.path.name


@pytest.mark.parametrize("model", R2, ids=lambda m: m.path.name)
def test_the_nearest_model_of_its_own_cell_is_itself(model):
    cell = model.trained_on
    chosen = shipped.nearest_model(cell["dim"], "r2", n_items=cell["n_items"], side=cell["side"])
    assert chosen.path == model.path


@pytest.mark.parametrize("model", R2, ids=lambda m: m.path.name)
def test_it_loads_without_unpickling_and_solves_an_instance_of_its_cell(model, tmp_path, monkeypatch):
    def refuse(*args, **kwargs):
        raise AssertionError("something was unpickled")

    monkeypatch.setattr(save_util.cloudpickle, "loads", refuse)
    loaded = R2Zero.load(model.path, device="cpu")
    cell = model.trained_on
    assert loaded.observation_space["actions"].shape[1] == 3 * cell["dim"] + 4
    inst, out = tmp_path / "i.json", tmp_path / "s.json"
    argv = ["--dim", str(cell["dim"]), "--n-items", str(cell["n_items"]), "--side", str(cell["side"])]
    assert main(["generate", *argv, "--count", "1", "--seed", "3", "--out", str(inst)]) == 0
    assert main(["solve", "--method", "r2-net", "--instances", str(inst), "--out", str(out), "--quiet"]) == 0
    items = load_instances(inst).items[0]
    _, _, sols = load_solutions(out)
    assert check_packing(items, sols[0].positions, sols[0].sizes) == []
    assert sols[0].reward == pytest.approx(packing_reward(items, sols[0].positions, sols[0].sizes))
