"""``python -m sb3_r2.zoo``: a count flag below 1 and the zoo's own input checks are one line, exit 2."""

from __future__ import annotations

import subprocess
import sys

import pytest

pytest.importorskip("rl_zoo3")

from sb3_r2.zoo.cli import main  # noqa: E402


@pytest.mark.parametrize("command", ["train", "enjoy"])
@pytest.mark.parametrize("flag", [["-n", "-5"], ["-n", "0"], ["--n-timesteps=-5"], ["-n", "x"]])
def test_a_count_below_one_is_one_line(command, flag, capsys):
    assert main([command, "--algo", "ppo_mask", "--env", "BinPack2D-v0", *flag]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "must be a positive integer" in err, err


def test_enjoy_without_a_trained_model_is_one_line(tmp_path):
    argv = ["enjoy", "--algo", "ppo_mask", "--env", "BinPack2D-v0", "-f", str(tmp_path / "nologs"), "-n", "5"]
    r = subprocess.run([sys.executable, "-m", "sb3_r2.zoo", *argv], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "nologs/ppo_mask folder was not found" in r.stderr, r.stderr
