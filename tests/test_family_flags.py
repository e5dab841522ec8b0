"""``--generator``, ``--edge-min`` and ``--edge-max`` on ``sb3-r2 train`` and ``sb3-r2 benchmark``: the family reaches
the env and the model's ``trained_on``, the nearest-model choice picks such a model for instances of its family, the
benchmark's instance files record it, and every bad combination is one line (exit 2) before anything is written."""

from __future__ import annotations

import argparse
import shutil

import pytest

from sb3_r2.baselines import SolveOptions
from sb3_r2.baselines.runner import model_path
from sb3_r2.envs import InstanceSet, load_instances
from sb3_r2.envs.generator import generate_uniform, generator_header
from sb3_r2.experiments.cli import main
from sb3_r2.experiments.family_flags import family_from_args, family_from_record, family_record
from sb3_r2.r2zero import shipped

TINY = ["--env", "BinPack2D-v0", "--n-items", "4", "--simulations", "2", "--episodes-per-iteration", "2"]
TINY += ["--n-parallel-games", "2", "--gradient-steps", "1", "--batch-size", "4", "--embed-dim", "8", "--head-dim", "8"]
TINY += ["--seed", "0", "--verbose", "0", "--total-timesteps", "8", "--checkpoint-every", "0"]


@pytest.fixture(scope="module")
def uniform_model(tmp_path_factory):
    """A tiny 2D, 4-item model trained by ``sb3-r2 train --generator uniform --edge-min 2 --edge-max 5``."""
    path = tmp_path_factory.mktemp("train") / "u.zip"
    assert main(["train", *TINY, "--generator", "uniform", "--edge-min", "2", "--edge-max", "5", "--save", str(path)]) == 0
    return path


def test_train_records_the_family_in_trained_on(uniform_model):
    got = shipped.model_trained_on(uniform_model)
    assert got == {
        "problem": "binpack", "dim": 2, "n_items": 4, "side": None, "generator": "uniform", "edge_min": 2, "edge_max": 5
    }  # fmt: skip


def test_the_nearest_model_choice_picks_the_trained_family(uniform_model, tmp_path, monkeypatch):
    folder = tmp_path / "models"
    folder.mkdir()
    for name in ("binpack2d_10.zip", "index.json"):
        shutil.copy(shipped.models_folder() / name, folder / name)
    shutil.copy(uniform_model, folder / "binpack2d_4_uniform.zip")
    monkeypatch.setattr(shipped, "models_folder", lambda: folder)
    # the cut model is nearer in nothing but the family: 10 items against 20, yet the uniform one comes first
    assert shipped.nearest_model(2, n_items=20, generator="uniform").path.name == "binpack2d_4_uniform.zip"
    assert shipped.nearest_model(2, n_items=4, generator="cut").path.name == "binpack2d_10.zip"
    uniform = InstanceSet(2, [generate_uniform(2, 20, 2, 15, 0)], generator=generator_header("uniform", 10, 2, 15))
    assert model_path("r2", 2, SolveOptions(), uniform).name == "binpack2d_4_uniform.zip"


def test_a_cut_train_run_records_no_family(tmp_path):
    path = tmp_path / "c.zip"
    assert main(["train", *TINY, "--save", str(path)]) == 0
    assert shipped.model_trained_on(path) == {"problem": "binpack", "dim": 2, "n_items": 4, "side": 10}


@pytest.mark.parametrize(
    "flags,needle",
    [
        (["--generator", "uniform"], "--generator uniform needs --edge-min and --edge-max"),
        (["--generator", "mixed", "--edge-min", "3"], "--generator mixed needs --edge-min and --edge-max"),
        (["--edge-min", "2", "--edge-max", "5"], "apply to --generator uniform or mixed, not cut"),
        (["--generator", "uniform", "--edge-min", "6", "--edge-max", "5"], "--edge-min must be at most --edge-max, got 6 > 5"),
        (["--generator", "uniform", "--edge-min", "2", "--edge-max", "99999999"], "--edge-max must be at most"),
        (["--generator", "uniform", "--edge-min", "2", "--edge-max", "5", "--env", "TSP-v0"], "TSP-v0 draws its own"),
    ],
)
def test_train_refuses_bad_family_flags_in_one_line(tmp_path, one_line_error, flags, needle):
    save = tmp_path / "m.zip"
    assert main(["train", *TINY, *flags, "--save", str(save)]) == 2
    one_line_error(needle)
    assert list(tmp_path.iterdir()) == []


def test_a_checkpoint_record_keeps_the_family_for_resume():
    header = generator_header("uniform", 10, 2, 5)
    record = {"env": "BinPack2D-v0", "n_items": 4, "side": 10} | family_record(header)
    args = argparse.Namespace(generator="cut", edge_min=None, edge_max=None)
    family_from_record(record, args, "p.json")
    assert family_from_args(args, 2, 4, 10) == header
    assert family_record(generator_header("cut", 10)) == {}
    family_from_record({"env": "BinPack2D-v0"}, args, "p.json")  # a record of earlier versions: cut
    assert (args.generator, args.edge_min, args.edge_max) == ("cut", None, None)
    for bad, needle in [({"generator": "gaussian"}, "its generator"), ({"generator": "uniform", "edge_min": 0}, "edge_min")]:
        with pytest.raises(ValueError, match=needle):
            family_from_record(bad, args, "p.json")


BENCH = ["benchmark", "--dims", "2", "--sizes", "5", "--count", "2", "--no-figures"]


def test_benchmark_generates_instances_of_the_family(tmp_path, capsys):
    out = tmp_path / "b"
    flags = ["--generator", "uniform", "--edge-min", "2", "--edge-max", "6", "--methods", "lego", "ep"]
    assert main([*BENCH, "--out", str(out), *flags]) == 0
    inst = load_instances(out / "instances" / "2d_5.json")
    assert inst.generator == {"name": "uniform", "edge_min": 2, "edge_max": 6} and len(inst) == 2
    assert all(2 <= x.min() and x.max() <= 6 for x in inst.items)
    # the same folder with the cut family is refused: its cells hold uniform instances
    assert main([*BENCH, "--out", str(out), "--methods", "lego"]) == 2
    assert "generator" in capsys.readouterr().err


def test_benchmark_refuses_per_size_training_on_another_family(tmp_path, one_line_error):
    out = tmp_path / "b"
    argv = [*BENCH, "--out", str(out), "--generator", "uniform", "--edge-min", "2", "--edge-max", "6", "--methods", "r2"]
    assert main(argv) == 2
    one_line_error("per-size training makes cut models", "--train-budget 0")
    assert not out.exists()


def test_family_flags_check_the_item_count_of_the_family():
    args = argparse.Namespace(generator="mixed", edge_min=2, edge_max=5)
    with pytest.raises(ValueError, match="--generator mixed: n_items must be in"):
        family_from_args(args, 2, 200, 10)
    assert family_from_args(argparse.Namespace(generator="cut", edge_min=None, edge_max=None), 2, 4, 10) == {
        "name": "cut", "side": 10
    }  # fmt: skip
