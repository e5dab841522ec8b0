"""The instance family in a model's ``trained_on`` and in the choice of the nearest shipped model: a model of the
instances' family first, then one trained on ``mixed``, then the others (the shipped ones are all ``cut``)."""

from __future__ import annotations

import shutil

import gymnasium as gym
import numpy as np
import pytest

from sb3_r2 import R2Zero
from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.runner import describe_model_choice, model_path
from sb3_r2.envs import BinPackEnv, InstanceSet
from sb3_r2.envs.generator import generate_uniform, generator_header
from sb3_r2.r2zero import shipped
from sb3_r2.r2zero.model_info import check_trained_on, describe, generator_of

TINY = {"n_simulations": 2, "policy_kwargs": {"embed_dim": 8, "head_dim": 8}, "device": "cpu"}
UNIFORM = {"generator": "uniform", "edge_min": 2, "edge_max": 15}


def _tiny(path, dim: int, n_items: int, **env_kwargs) -> R2Zero:
    model = R2Zero("SetPolicy", gym.make(f"sb3_r2:BinPack{dim}D-v0", n_items=n_items, **env_kwargs), **TINY)
    model.save(path)
    return model


@pytest.fixture
def models(tmp_path, monkeypatch):
    """The shipped 3D 10-item model (cut, side 10), a cut 20-item side-30 drop-in and a uniform 30-item one."""
    folder = tmp_path / "models"
    folder.mkdir()
    for name in ("binpack3d_10.zip", "index.json"):
        shutil.copy(shipped.models_folder() / name, folder / name)
    _tiny(folder / "binpack3d_20_s30.zip", 3, 20, side=30)
    _tiny(folder / "binpack3d_30_uniform.zip", 3, 30, **UNIFORM)
    monkeypatch.setattr(shipped, "models_folder", lambda: folder)
    return folder


def test_trained_on_records_the_family(tmp_path):
    model = _tiny(tmp_path / "u.zip", 2, 6, **UNIFORM)
    expected = {"problem": "binpack", "dim": 2, "n_items": 6, "side": None, **UNIFORM}
    assert model.trained_on == expected
    assert R2Zero.load(tmp_path / "u.zip").trained_on == expected
    assert shipped.model_trained_on(tmp_path / "u.zip") == expected  # from the zip alone, as the catalogue reads it
    assert describe(expected) == "2D, 6 items, uniform edges 2 to 15"
    mixed = _tiny(tmp_path / "m.zip", 2, 6, side=30, generator="mixed", edge_min=2, edge_max=15).trained_on
    assert mixed["generator"] == "mixed" and mixed["side"] == 30
    assert describe(mixed) == "2D, 6 items, mixed: side 30 and uniform edges 2 to 15"
    # a cut model's metadata is what it was before the family existed, and reads as cut
    cut = _tiny(tmp_path / "c.zip", 2, 6, side=30).trained_on
    assert cut == {"problem": "binpack", "dim": 2, "n_items": 6, "side": 30} and generator_of(cut) == "cut"
    with pytest.raises(ValueError, match="bad trained_on\\['generator'\\]"):
        check_trained_on({**cut, "generator": "gaussian"}, "x.zip")


def test_an_env_of_uniform_instances_records_their_family():
    header = generator_header("uniform", edge_min=2, edge_max=9)
    items = [generate_uniform(2, 5, 2, 9, k) for k in range(3)]
    env = BinPackEnv(dim=2, instances=InstanceSet(2, items, generator=header))
    model = R2Zero("SetPolicy", env, **TINY)
    assert model.trained_on["generator"] == "uniform" and model.trained_on["edge_max"] == 9
    assert model.trained_on["side"] is None


@pytest.mark.parametrize(
    "generator, n_items, side, expected",
    [
        ("uniform", 20, None, "binpack3d_30_uniform.zip"),  # the family before the item count
        ("uniform", 10, None, "binpack3d_30_uniform.zip"),
        ("cut", 20, 30, "binpack3d_20_s30.zip"),
        ("cut", 30, 30, "binpack3d_20_s30.zip"),  # a cut model, though the uniform one has 30 items
        ("cut", 10, 10, "binpack3d_10.zip"),
        (None, 30, None, "binpack3d_30_uniform.zip"),  # no family given: the item count decides
    ],
)
def test_nearest_model_prefers_the_instances_family(models, generator, n_items, side, expected):
    assert shipped.nearest_model(3, n_items=n_items, side=side, generator=generator).path.name == expected


def test_a_mixed_model_comes_before_one_of_the_other_family(models):
    _tiny(models / "binpack3d_40_mixed.zip", 3, 40, side=30, generator="mixed", edge_min=2, edge_max=15)
    (models / "binpack3d_30_uniform.zip").unlink()
    assert shipped.nearest_model(3, n_items=20, generator="uniform").path.name == "binpack3d_40_mixed.zip"
    assert shipped.nearest_model(3, n_items=20, side=30, generator="cut").path.name == "binpack3d_20_s30.zip"


def test_solve_chooses_by_the_instance_files_family(models):
    header = generator_header("uniform", edge_min=2, edge_max=15)
    uniform = InstanceSet(3, [generate_uniform(3, 20, 2, 15, 0)], generator=header)
    cut = InstanceSet(3, [np.ones((20, 3), np.int64)], generator=generator_header("cut", 30))
    assert model_path("r2", 3, SolveOptions(), uniform).name == "binpack3d_30_uniform.zip"
    assert model_path("r2", 3, SolveOptions(), cut).name == "binpack3d_20_s30.zip"
    line = describe_model_choice(models / "binpack3d_30_uniform.zip", uniform)
    assert line == (
        "the shipped model binpack3d_30_uniform.zip (trained on 3D, 30 items, uniform edges 2 to 15) "
        "for 20-item uniform 3D instances (edges 2 to 15)"
    )


def test_the_shipped_models_are_all_cut():
    for kind in shipped.MODEL_KINDS:
        assert {generator_of(m.trained_on) for m in shipped.shipped_models(kind)} == {"cut"}
