"""``sb3-r2 solve`` and ``generate`` with hostile or unlucky paths: the output never destroys the input, an output
that cannot be written is refused before any solving (one line, exit 2, nothing left behind), and the partial file
resumes only what the same run (same model content) would write."""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
from dataclasses import asdict

import pytest

from sb3_r2.baselines import SolveOptions, runner
from sb3_r2.baselines.runner import model_sha256, partial_path, solve_to_file
from sb3_r2.common.files import write_json_atomic
from sb3_r2.envs import InstanceFileError, load_instances, load_solutions
from sb3_r2.envs.instances import PARTIAL_FORMAT, solution_record
from sb3_r2.experiments.cli import main


def _links(tmp_path, instances_file, kind: str) -> tuple[str, str]:
    """An ``--instances`` and an ``--out`` path naming the same file, or the instances being ``--out``'s partial."""
    if kind == "same":
        return str(instances_file), str(instances_file)
    if kind == "relative":
        return str(instances_file), os.path.join(str(tmp_path), ".", "sub", "..", "inst.json")
    if kind == "symlink":
        (tmp_path / "link.json").symlink_to(instances_file)
        return str(instances_file), str(tmp_path / "link.json")
    if kind == "hardlink":
        os.link(instances_file, tmp_path / "hard.json")
        return str(instances_file), str(tmp_path / "hard.json")
    if kind == "partial":  # an instances file named x.partial.jsonl, --out x.json
        shutil.copy(instances_file, tmp_path / "x.partial.jsonl")
        return str(tmp_path / "x.partial.jsonl"), str(tmp_path / "x.json")
    assert kind == "partial-symlink"  # y.partial.jsonl is a link to the instances
    (tmp_path / "y.partial.jsonl").symlink_to(instances_file)
    return str(instances_file), str(tmp_path / "y.json")


@pytest.mark.parametrize("kind", ["same", "relative", "symlink", "hardlink", "partial", "partial-symlink"])
def test_the_output_never_overwrites_the_instances(one_line_error, tmp_path, instances_file, kind, capsys, solve_calls):
    (tmp_path / "sub").mkdir()
    inst, out = _links(tmp_path, instances_file, kind)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()}
    assert main(["solve", "--method", "lego", "--instances", inst, "--out", out]) == 2
    one_line_error("--instances", "overwrite")
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir() if p.is_file()} == before and solve_calls == []


def _bad_out(tmp_path, kind: str, monkeypatch) -> str:
    if kind == "folder":
        return str(tmp_path)
    if kind == "parent-is-a-file":
        (tmp_path / "f.txt").write_text("x")
        return str(tmp_path / "f.txt" / "sol.json")
    if kind == "empty":
        monkeypatch.chdir(tmp_path)
        return ""
    if kind == "long-name":
        return str(tmp_path / ("n" * 300 + ".json"))
    assert kind == "read-only-folder"
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    if os.geteuid() == 0:  # root writes anyway: refuse creating files there as the kernel would refuse a user
        real_open = os.open

        def refusing(path, *a, **k):
            if os.path.dirname(os.path.abspath(path)) == str(ro):
                raise PermissionError(errno.EACCES, "Permission denied", path)
            return real_open(path, *a, **k)

        monkeypatch.setattr(os, "open", refusing)
    return str(ro / "sol.json")


BAD_OUTS = ["folder", "parent-is-a-file", "empty", "long-name", "read-only-folder"]


@pytest.mark.parametrize("kind", BAD_OUTS)
def test_an_unwritable_out_is_refused_before_solving(one_line_error, tmp_path, instances_file, kind, monkeypatch, solve_calls):
    inst = tmp_path / "keep" / "inst.json"
    inst.parent.mkdir()
    shutil.move(instances_file, inst)
    out = _bad_out(tmp_path, kind, monkeypatch)
    before = sorted(os.listdir(tmp_path)) + sorted(os.listdir(tmp_path / "keep"))
    assert main(["solve", "--method", "lego", "--instances", str(inst), "--out", out]) == 2
    one_line_error()
    assert solve_calls == []  # refused before the first instance
    assert sorted(os.listdir(tmp_path)) + sorted(os.listdir(tmp_path / "keep")) == before  # no .tmp or .partial.jsonl
    if kind == "read-only-folder":
        assert os.listdir(tmp_path / "ro") == []


@pytest.mark.parametrize("kind", BAD_OUTS)
def test_generate_refuses_an_unwritable_out(one_line_error, tmp_path, kind, capsys, monkeypatch):
    out = _bad_out(tmp_path, kind, monkeypatch)
    before = sorted(os.listdir(tmp_path))
    assert main(["generate", "--dim", "2", "--n-items", "4", "--count", "2", "--out", out]) == 2
    one_line_error()
    assert sorted(os.listdir(tmp_path)) == before


def test_out_in_a_new_folder_is_still_created(tmp_path, instances_file):
    out = tmp_path / "new" / "deeper" / "sol.json"
    assert main(["solve", "--method", "lego", "--instances", str(instances_file), "--out", str(out), "--quiet"]) == 0
    assert len(load_solutions(out)[2]) == 3 and sorted(os.listdir(out.parent)) == ["sol.json"]


def test_atomic_writes_leave_nothing_behind_and_never_write_nan(tmp_path):
    path = tmp_path / "x.json"
    write_json_atomic(path, {"a": 1})
    with pytest.raises(ValueError):
        write_json_atomic(path, {"a": float("nan")})
    with pytest.raises(ValueError):
        write_json_atomic(path, {"a": [float("inf")]})
    assert os.listdir(tmp_path) == ["x.json"] and json.loads(path.read_text()) == {"a": 1}
    (tmp_path / "x.json.tmp").write_text("a file of the user's, not ours")  # the old fixed temporary name
    write_json_atomic(path, {"a": 2})
    assert (tmp_path / "x.json.tmp").read_text() == "a file of the user's, not ours"
    assert sorted(os.listdir(tmp_path)) == ["x.json", "x.json.tmp"]


def _fail_after(monkeypatch, k: int, exc: BaseException) -> None:
    real, calls = runner._solve_one, []

    def failing(method, dim, opts, iid, items):
        if len(calls) == k:
            raise exc
        calls.append(iid)
        return real(method, dim, opts, iid, items)

    monkeypatch.setattr(runner, "_solve_one", failing)


def test_a_header_only_partial_file_does_not_block_the_corrected_rerun(tmp_path, instances_file, monkeypatch):
    """A run that fails before its first solution leaves no partial file; one left by an older version (a header
    alone) is replaced by a rerun with other settings."""
    out = tmp_path / "sol.json"
    argv = ["solve", "--method", "random", "--instances", str(instances_file), "--out", str(out), "--quiet"]
    for exc in (RuntimeError("a failure before the first solution"), KeyboardInterrupt()):
        with monkeypatch.context() as m:
            _fail_after(m, 0, exc)
            if isinstance(exc, KeyboardInterrupt):
                assert main([*argv, "--seed", "5"]) == 130
            else:
                with pytest.raises(RuntimeError):
                    main([*argv, "--seed", "5"])
        assert sorted(os.listdir(tmp_path)) == ["inst.json"]
    with open(partial_path(out), "w") as f:
        f.write(json.dumps({"format": PARTIAL_FORMAT, "run": {"method": "random", "dim": 2, "options": {"seed": 5}}}) + "\n")
    with monkeypatch.context() as m:  # a failure after a solution keeps the file
        _fail_after(m, 1, RuntimeError("a failure after the first solution"))
        with pytest.raises(RuntimeError):
            main([*argv, "--seed", "6"])
    lines = open(partial_path(out)).read().splitlines()
    assert len(lines) == 2 and json.loads(lines[0])["run"]["options"]["seed"] == 6
    assert main([*argv, "--seed", "6"]) == 0
    assert len(load_solutions(out)[2]) == 3 and not os.path.exists(partial_path(out))


def test_a_kept_line_with_nan_is_refused_and_no_file_holds_nan(one_line_error, tmp_path, instances_file, monkeypatch, capsys):
    out = tmp_path / "sol.json"
    argv = ["solve", "--method", "lego", "--instances", str(instances_file), "--out", str(out)]
    with monkeypatch.context() as m:
        _fail_after(m, 2, KeyboardInterrupt())
        assert main(argv) == 130
    part = partial_path(out)
    lines = open(part).read().splitlines()
    assert len(lines) == 3
    for bad in ("NaN", "Infinity", "-Infinity", "1e400"):
        rec = json.loads(lines[1])
        rec["reward"] = "@"
        with open(part, "w") as f:
            f.write("\n".join([lines[0], json.dumps(rec).replace('"@"', bad), lines[2], ""]))
        capsys.readouterr()
        assert main(argv) == 2
        one_line_error("line 2", "not JSON")
        assert not out.exists()
    with open(part, "w") as f:
        f.write("\n".join(lines) + "\n")
    assert main(argv) == 0
    json.loads(out.read_text(), parse_constant=lambda c: pytest.fail(f"{c} written"))


def _r2_net_model(tmp_path) -> str:
    from sb3_r2.r2zero.inference import default_model_path

    path = tmp_path / "model.zip"
    shutil.copy(default_model_path(2), path)
    return str(path)


def test_resume_compares_the_model_content_not_its_path(one_line_error, tmp_path, instances_file, monkeypatch, capsys):
    """A model retrained in place (same path, other bytes) would mix packings of two models: refused."""
    model = _r2_net_model(tmp_path)
    out = tmp_path / "sol.json"
    argv = ["solve", "--method", "r2-net", "--model", model, "--instances", str(instances_file), "--out", str(out)]
    with monkeypatch.context() as m:
        _fail_after(m, 1, KeyboardInterrupt())
        assert main(argv) == 130
    header = json.loads(open(partial_path(out)).readline())
    sha = hashlib.sha256(open(model, "rb").read()).hexdigest()
    assert header["run"]["model_sha256"] == sha
    with open(model, "ab") as f:  # "retrained": other content at the same path
        f.write(b"\0")
    before = open(partial_path(out)).read()
    capsys.readouterr()
    assert main(argv) == 2
    one_line_error("another run (model_sha256", sha)
    assert open(partial_path(out)).read() == before
    with open(model, "r+b") as f:  # the same model again: resumed
        f.truncate(os.path.getsize(model) - 1)
    assert main([*argv, "--quiet"]) == 0
    assert "(1 kept from an earlier run)" in capsys.readouterr().out


def test_the_default_model_is_hashed_too():
    from sb3_r2.r2zero.inference import default_model_path

    for method in ("r2", "r2-net", "r2-cpsat"):
        assert model_sha256(method, 3, SolveOptions()) == hashlib.sha256(default_model_path(3).read_bytes()).hexdigest()
    supervised = default_model_path(2, "supervised")
    assert model_sha256("supervised", 2, SolveOptions()) == hashlib.sha256(supervised.read_bytes()).hexdigest()
    assert model_sha256("lego", 2, SolveOptions(model="/does/not/matter")) is None
    with pytest.raises(FileNotFoundError):
        model_sha256("r2", 2, SolveOptions(model="/no/such/model.zip"))


def test_a_header_without_the_model_hash_is_refused_for_a_model_method(tmp_path, instances_file):
    """Written before headers held the hash: the model it used is unknown, so its packings are not trusted."""
    inst = load_instances(instances_file)
    out = tmp_path / "sol.json"
    opts = SolveOptions(simulations=2)
    run = {"method": "r2-net", "dim": 2, "options": asdict(opts)}
    sols = runner.solve_instances(inst, "r2-net", opts)
    with open(partial_path(out), "w") as f:
        f.write(json.dumps({"format": PARTIAL_FORMAT, "run": run}) + "\n")
        f.write(json.dumps(solution_record(sols[0])) + "\n")
    with pytest.raises(InstanceFileError, match="another run"):
        solve_to_file(out, inst, "r2-net", opts)
    headerless = tmp_path / "legacy.json"  # no header at all: nothing says which run, or model, wrote it
    with open(partial_path(headerless), "w") as f:
        f.write(json.dumps(solution_record(sols[0])) + "\n")
    with pytest.raises(InstanceFileError, match="not the header"):
        solve_to_file(headerless, inst, "r2-net", opts)
    assert not os.path.exists(headerless)


def test_time_limit_must_be_finite(tmp_path, instances_file, capsys):
    with pytest.raises(SystemExit) as e:
        main(
            [
                "solve",
                "--method",
                "lego",
                "--instances",
                str(instances_file),
                "--out",
                str(tmp_path / "o.json"),
                "--time-limit",
                "inf",
            ]
        )
    assert e.value.code == 2 and "finite" in capsys.readouterr().err
