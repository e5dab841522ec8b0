"""The ablation's curve CSVs are written atomically (through ``sb3_r2.common.files``): all or nothing."""

from __future__ import annotations

import pytest

from sb3_r2.experiments.ablation.curves import _COLUMNS, _write_csv, read_curves


class _Unwritable:
    def __str__(self) -> str:
        raise RuntimeError("stopped while writing")


def test_a_failed_write_leaves_no_file_and_no_temporary(tmp_path):
    path = tmp_path / "curves_r2-75.csv"
    good = {"setting": "r2-75", "percentile": 75.0, "iteration": 1, "timesteps": 10, "games": 1}
    with pytest.raises(RuntimeError, match="stopped while writing"):
        _write_csv(path, [good, {**good, "iteration": _Unwritable()}])
    assert list(tmp_path.iterdir()) == []
    _write_csv(path, [good])
    assert [p.name for p in tmp_path.iterdir()] == [path.name]
    (row,) = read_curves(path)
    assert {k: row[k] for k in _COLUMNS[:5]} == good
