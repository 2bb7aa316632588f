"""The one output-folder policy (nightbench.io.outdir): each rule on a toy output, then through synth, predict,
eval and train (the builders' BuildDir is covered by test_build_engine.py and the builder tests)."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import pytest
from click.testing import CliRunner
from nightbench.cli.main import cli
from support.eval_data import make_nightbench
from support.toy import write_toy_dataset

from nightbench.datasets import open_dataset
from nightbench.errors import NightbenchError
from nightbench.io.outdir import (
    LOCK_NAME,
    STATE_NAME,
    Flags,
    OutputDir,
    OutputSpec,
    Plan,
    output_files,
)
from nightbench.predictors import predict_split

SPEC = OutputSpec(what="toy output", record="record.json", owned=("data/*.txt", "log.csv"),
                  may_change=frozenset({"steps"}))
PREDICTOR = "support.eval_data:half_res_brightness_depth"
OTHER = "support.eval_data:squeezed_gradient_depth"


def _record(params: dict) -> dict:
    return {"provenance": {"tool": "nightbench toy", "parameters": params}}


def _write(root, params: dict, *, finish: bool = True, fail: bool = False, **flags) -> Plan:
    """One toy command: data/a.txt and log.csv, then the record (unless ``finish`` is off)."""
    with OutputDir(root, SPEC, params, Flags(**flags)) as out:
        if out.kept:
            return out.plan
        assert (root / STATE_NAME).is_file() and (root / LOCK_NAME).is_file()  # the state file comes first
        if fail:
            raise RuntimeError("the command failed")
        (root / "data").mkdir(exist_ok=True)
        (root / "data" / "a.txt").write_text(json.dumps(params))
        (root / "log.csv").write_text("x\n")
        if finish:
            out.write_record(_record(params))
    return out.plan


def _tree(root) -> dict[str, bytes]:
    return {rel: (root / rel).read_bytes() for rel in output_files(root) if not rel.endswith("/")}


def _stamps(root) -> dict[str, tuple[int, int]]:
    """(size, modification time) of every file: what an output kept as it is keeps."""
    return {rel: ((root / rel).stat().st_size, (root / rel).stat().st_mtime_ns) for rel in output_files(root)}


def _pid_that_is_gone() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def _lock(root, pid: int, host: str | None = None) -> None:
    root.mkdir(parents=True, exist_ok=True)
    (root / LOCK_NAME).write_text(json.dumps({"pid": pid, "host": host or socket.gethostname()}))


# --- the rules on a toy output --------------------------------------------------------------------------------
def test_missing_or_empty_folder_is_used_and_the_record_comes_last(tmp_path):
    assert _write(tmp_path / "new" / "out", {"a": 1}) is Plan.START
    (tmp_path / "empty").mkdir()
    assert _write(tmp_path / "empty", {"a": 1}) is Plan.START
    for root in (tmp_path / "new" / "out", tmp_path / "empty"):
        assert sorted(_tree(root)) == ["data/a.txt", "log.csv", "record.json"]  # no state file, no lock left


def test_no_flag_refuses_whatever_is_there_saying_what_and_which_flag(tmp_path):
    finished, unfinished, foreign = tmp_path / "finished", tmp_path / "unfinished", tmp_path / "foreign"
    _write(finished, {"a": 1})
    _write(unfinished, {"a": 1}, finish=False)
    foreign.mkdir()
    (foreign / "thesis.tex").write_text("years of work")
    cases = [(finished, r"a finished toy output is already here \(record.json\); use --force to start over or "
                        r"--resume to keep it as it is"),
             (unfinished, r"an unfinished toy output is here \(\.nightbench-state\.json\); use --resume to continue "
                          r"it or --force to start over"),
             (foreign, r"holds files nightbench did not write \(first: thesis.tex\)")]
    for root, message in cases:
        before = _tree(root)
        with pytest.raises(NightbenchError, match=message) as e:
            _write(root, {"a": 1})
        assert str(e.value).startswith(f"{root}: ") and "\n" not in str(e.value)
        assert _tree(root) == before and not (root / LOCK_NAME).exists()


def test_resume_continues_or_keeps_the_same_output_and_names_other_parameters(tmp_path):
    root = tmp_path / "out"
    _write(root, {"a": 1, "b": 2}, finish=False)
    assert _write(root, {"a": 1, "b": 2}, resume=True) is Plan.CONTINUE
    done = _tree(root)
    assert _write(root, {"a": 1, "b": 2}, resume=True) is Plan.KEEP and _tree(root) == done  # nothing written
    with pytest.raises(NightbenchError, match=r"a finished toy output is already here \(record.json\), written with "
                                              r"other parameters \(b\); --resume keeps only the same toy output: "
                                              "use --force to start over"):
        _write(root, {"a": 1, "b": 3}, resume=True)
    other = tmp_path / "other"
    _write(other, {"a": 1}, finish=False)
    with pytest.raises(NightbenchError, match=r"the unfinished toy output here used other parameters \(a, c\); "
                                              "resume it with the same options or use --force to start over"):
        _write(other, {"a": 2, "c": 0}, resume=True)
    # a key that --resume may change: the finished output is continued, its record removed until it is written again
    with OutputDir(root, SPEC, {"a": 1, "b": 2, "steps": 9}, Flags(resume=True)) as out:
        assert out.plan is Plan.CONTINUE and not (root / "record.json").exists()
    assert (root / STATE_NAME).is_file()  # unfinished until its record is written
    with pytest.raises(NightbenchError, match="give --resume or --force, not both"):
        _write(root, {"a": 1}, resume=True, force=True)


def test_force_deletes_only_what_nightbench_wrote(tmp_path):
    root = tmp_path / "out"
    _write(root, {"a": 1})
    (root / "data" / "sub").mkdir()  # an empty folder where owned files may lie
    assert _write(root, {"a": 2}, force=True) is Plan.CLEAR
    assert json.loads((root / "data" / "a.txt").read_text()) == {"a": 2} and not (root / "data" / "sub").exists()
    (root / "data" / "notes.md").write_text("mine")
    before = _tree(root)
    with pytest.raises(NightbenchError, match=r"--force deletes only what nightbench wrote, and this folder also "
                                              r"holds files it did not write \(first: data/notes.md\)"):
        _write(root, {"a": 3}, force=True)
    assert _tree(root) == before
    # files of another program, even under the record's name, are not taken for ours
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "record.json").write_text(json.dumps({"provenance": {"tool": "someone else"}}))
    with pytest.raises(NightbenchError, match=r"files nightbench did not write \(first: record.json\)"):
        _write(theirs, {"a": 1}, force=True)
    assert (theirs / "record.json").is_file()


def test_a_force_that_stopped_while_deleting_is_not_taken_for_the_new_output(tmp_path, monkeypatch):
    root = tmp_path / "out"
    _write(root, {"a": 1})
    def killed(self, patterns):  # the record goes first, then the kill
        (root / "record.json").unlink()
        raise KeyboardInterrupt

    monkeypatch.setattr(OutputDir, "_clear", killed)
    with pytest.raises(KeyboardInterrupt):
        _write(root, {"a": 2}, force=True)
    monkeypatch.undo()
    for params in ({"a": 1}, {"a": 2}):  # neither the old output nor the new one
        with pytest.raises(NightbenchError, match=r"the unfinished toy output here used unrecorded parameters \(a "
                                                  "--force stopped"):
            _write(root, params, resume=True)
    assert _write(root, {"a": 2}, force=True) is Plan.CLEAR


def test_a_failed_start_leaves_the_folder_as_it_was(tmp_path):
    with pytest.raises(RuntimeError):
        _write(tmp_path / "out", {"a": 1}, fail=True)
    assert not (tmp_path / "out").exists()
    (tmp_path / "empty").mkdir()
    with pytest.raises(RuntimeError):
        _write(tmp_path / "empty", {"a": 1}, fail=True)
    assert list((tmp_path / "empty").iterdir()) == []
    (tmp_path / "file").write_text("x")
    with pytest.raises(NightbenchError, match="output path exists and is not a directory"):
        _write(tmp_path / "file", {"a": 1})


def test_the_lock_one_writer_at_a_time_and_a_dead_writers_lock_taken_over(tmp_path):
    root = tmp_path / "out"
    with OutputDir(root, SPEC, {"a": 1}, Flags()):
        with pytest.raises(NightbenchError, match=rf"another nightbench process is writing into this directory "
                                                  rf"\(pid {os.getpid()} on {socket.gethostname()}\); if it is no "
                                                  f"longer running, delete {LOCK_NAME}"):
            OutputDir(root, SPEC, {"a": 1}, Flags(resume=True)).__enter__()
    _lock(root, _pid_that_is_gone())  # a killed writer's lock on this host
    assert _write(root, {"a": 1}, resume=True) is Plan.CONTINUE and not (root / LOCK_NAME).exists()
    _lock(root, 1, "another-host")  # its pid cannot be checked from here
    with pytest.raises(NightbenchError, match="pid 1 on another-host"):
        _write(root, {"a": 1}, resume=True)


def test_messages_offer_only_the_flags_a_command_has(tmp_path):
    root = tmp_path / "out"
    _write(root, {"a": 1}, finish=False)
    with pytest.raises(NightbenchError, match=r"\); use --force to start over$"):  # eval: --force only
        _write(root, {"a": 1}, resume_flag=None)
    with pytest.raises(NightbenchError, match=r"\); use --resume to continue it$"):  # train: --resume only
        _write(root, {"a": 1}, force_flag=None)


# --- synth ----------------------------------------------------------------------------------------------------
def test_synth_robotcar_under_the_policy(tmp_path):
    from nightbench.synth import write_robotcar_logs
    from nightbench.synth.robotcar import DAY_SEQUENCE

    root, kw = tmp_path / "rc", {"frames": 2, "seed": 1, "render_scale": 0.25, "progress": False}
    seq = root / DAY_SEQUENCE
    write_robotcar_logs(root, **kw)
    assert not (seq / STATE_NAME).exists() and not (seq / LOCK_NAME).exists()
    done = _tree(seq)
    with pytest.raises(NightbenchError, match=r"a finished synthetic RobotCar sequence is already here "
                                              r"\(synth_world.json\); use --force"):
        write_robotcar_logs(root, **kw)
    assert write_robotcar_logs(root, resume=True, **kw) == root and _tree(seq) == done  # kept as it is
    with pytest.raises(NightbenchError, match=r"written with other parameters \(seed\)"):
        write_robotcar_logs(root, resume=True, **{**kw, "seed": 2})
    (seq / "my_notes.txt").write_text("mine")
    with pytest.raises(NightbenchError, match=r"holds files it did not write \(first: my_notes.txt\)"):
        write_robotcar_logs(root, force=True, **kw)
    assert (seq / "my_notes.txt").read_text() == "mine" and _tree(seq) == {**done, "my_notes.txt": b"mine"}
    (seq / "my_notes.txt").unlink()
    _lock(seq, _pid_that_is_gone())  # a killed run's lock
    write_robotcar_logs(root, force=True, **kw)
    assert _tree(seq) == done  # the same bytes again


# --- predict --------------------------------------------------------------------------------------------------
def test_predict_under_the_policy(tmp_path):
    make_nightbench(tmp_path / "ds", n=3)
    out = tmp_path / "pred"
    args = ["predict", "--model", PREDICTOR, "--dataset", str(tmp_path / "ds"), "--out", str(out)]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0 and "wrote 3 predictions" in r.output, r.output
    assert not (out / STATE_NAME).exists() and (out / ".predict.json").is_file()
    done = _tree(out)
    r = CliRunner().invoke(cli, args)  # predict always resumes: the same model's finished predictions are kept
    assert r.exit_code == 0 and "already complete (.predict.json)" in r.output and _tree(out) == done
    (out / "f001.npy").unlink()  # an interrupted run is continued
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0 and "wrote 3 predictions" in r.output and _tree(out) == done
    r = CliRunner().invoke(cli, [*args[:2], OTHER, *args[3:]])
    assert r.exit_code == 2 and r.output.startswith(f"error: {out}: a finished set of predictions is already here")
    assert "written with other parameters (model); use --force to start over" in r.output and _tree(out) == done
    (out / "readme.txt").write_text("mine")
    r = CliRunner().invoke(cli, [*args, "--force"])
    assert r.exit_code == 2 and "holds files it did not write (first: readme.txt)" in r.output
    (out / "readme.txt").unlink()
    _lock(out, _pid_that_is_gone())
    r = CliRunner().invoke(cli, [*args[:2], OTHER, *args[3:], "--force"])
    assert r.exit_code == 0 and not (out / LOCK_NAME).exists(), r.output
    assert json.loads((out / ".predict.json").read_text())["model"] == OTHER


# --- eval -----------------------------------------------------------------------------------------------------
def test_eval_under_the_policy(tmp_path):
    make_nightbench(tmp_path / "ds", n=3)
    predict_split(PREDICTOR, open_dataset(tmp_path / "ds"), "test", tmp_path / "pred", progress=False)
    out = tmp_path / "res"
    args = ["eval", "--dataset", str(tmp_path / "ds"), "--pred", str(tmp_path / "pred"), "--protocol",
            "rnw-nuscenes", "--out", str(out), "--quiet"]
    assert CliRunner().invoke(cli, args).exit_code == 0
    done = _tree(out)
    assert sorted(done) == ["per_image.csv", "results.json"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2 and "a finished evaluation is already here (results.json); use --force to start over" \
        in r.output and "--resume" not in r.output and _tree(out) == done
    (out / "results.json").unlink()
    (out / STATE_NAME).write_text(json.dumps({"format": "nightbench-output-state", "parameters": {}}))  # killed
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2 and "an unfinished evaluation is here (.nightbench-state.json); use --force to start " \
        "over" in r.output
    (out / "notes.txt").write_text("mine")
    r = CliRunner().invoke(cli, [*args, "--force"])
    assert r.exit_code == 2 and "holds files it did not write (first: notes.txt)" in r.output
    assert (out / "notes.txt").read_text() == "mine"
    (out / "notes.txt").unlink()
    _lock(out, os.getpid())  # a live writer
    r = CliRunner().invoke(cli, [*args, "--force"])
    assert r.exit_code == 2 and f"another nightbench process is writing into this directory (pid {os.getpid()}" \
        in r.output
    _lock(out, _pid_that_is_gone())
    r = CliRunner().invoke(cli, [*args, "--force"])
    assert r.exit_code == 0 and sorted(_tree(out)) == ["per_image.csv", "results.json"], r.output


def test_eval_model_continues_its_interrupted_predictions(tmp_path):
    make_nightbench(tmp_path / "ds", n=3)
    out = tmp_path / "res"
    args = ["eval", "--dataset", str(tmp_path / "ds"), "--model", PREDICTOR, "--protocol", "rnw-nuscenes",
            "--out", str(out), "--quiet"]
    assert CliRunner().invoke(cli, args).exit_code == 0
    scored = json.loads((out / "results.json").read_text())["metrics"]
    for name in ("results.json", "per_image.csv", "pred/.predict.json", "pred/f002.npy"):
        (out / name).unlink()  # as a kill during the predictions leaves it
    (out / "pred" / STATE_NAME).write_text(json.dumps({"format": "nightbench-output-state", "parameters": {}}))
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2 and "the unfinished set of predictions here used other parameters" in r.output
    (out / "pred" / STATE_NAME).unlink()
    (out / "pred" / "f000.npy").unlink()
    predict_split(PREDICTOR, open_dataset(tmp_path / "ds"), "test", tmp_path / "ref", progress=False)
    (out / "pred" / ".predict.json").write_bytes((tmp_path / "ref" / ".predict.json").read_bytes())
    r = CliRunner().invoke(cli, args)  # the prediction folder is its own output: continued, then scored
    assert r.exit_code == 0, r.output
    assert json.loads((out / "results.json").read_text())["metrics"] == scored


# --- train ----------------------------------------------------------------------------------------------------
TINY = ["width=64", "height=64", "batch_size=2", "encoder_layers=18", "num_workers=0", "log_every=1",
        "preview_every=1", "checkpoint_every=0", "pretrained=none", "pose_pretrained=none"]


@pytest.mark.usefixtures("one_torch_thread")
def test_train_under_the_policy(tmp_path):
    from nightbench.train.loop import train
    from nightbench.train.recipes import resolve

    day = write_toy_dataset(tmp_path / "day", 8, 64, 64, n_test=2)
    run = tmp_path / "run"
    recipe = resolve("rc", TINY + ["max_steps=1"], mode="day")
    train("day", day, run, recipe, progress=False)
    assert (run / "run.json").is_file() and not (run / STATE_NAME).exists()
    assert [p.name for p in (run / "previews").iterdir()] == ["step_0000001.png"]
    with pytest.raises(NightbenchError, match=r"a finished training run is already here \(run.json\); use --force "
                                              "to start over or --resume to keep it as it is$"):
        train("day", day, run, recipe, progress=False)
    done = _stamps(run)
    assert train("day", None, run, resume=True, progress=False) == run and _stamps(run) == done  # kept as it is
    train("day", None, run, resume=True, overrides=["max_steps=2"], progress=False)  # a run-control key: trains on
    assert json.loads((run / "run.json").read_text())["steps"] == 2 and not (run / STATE_NAME).exists()
    with pytest.raises(NightbenchError, match="only run-control keys can change"):
        train("day", None, run, resume=True, overrides=["lr=1"], progress=False)
    # a start that fails (PBR without a day model) leaves no folder; a folder of someone else's files is refused
    rnw = resolve("rc", TINY + ["max_steps=1"], mode="rnw")
    with pytest.raises(NightbenchError, match="PBR needs --day-dataset and --day-model"):
        train("rnw", day, tmp_path / "rnw", rnw, progress=False)
    assert not (tmp_path / "rnw").exists()
    (tmp_path / "mine").mkdir()
    (tmp_path / "mine" / "data.csv").write_text("x")
    with pytest.raises(NightbenchError, match=r"files nightbench did not write \(first: data.csv\)"):
        train("day", day, tmp_path / "mine", recipe, progress=False)
    _lock(run, _pid_that_is_gone())  # a killed run's lock: --resume takes it over
    train("day", None, run, resume=True, overrides=["max_steps=3"], progress=False)
    assert json.loads((run / "run.json").read_text())["steps"] == 3 and not (run / LOCK_NAME).exists()
    # a run killed before its first last.pt (state file only) cannot be resumed: --force starts it over
    (run / "last.pt").unlink()
    (run / "run.json").unlink()
    (run / STATE_NAME).write_text("{}")
    with pytest.raises(NightbenchError, match="--force"):
        train("day", day, run, recipe, progress=False)
    train("day", day, run, recipe, progress=False, force=True)
    assert json.loads((run / "run.json").read_text())["steps"] == 1 and not (run / STATE_NAME).exists()
    with pytest.raises(NightbenchError, match=r"files nightbench did not write \(first: data.csv\)"):
        train("day", day, tmp_path / "mine", recipe, progress=False, force=True)  # never a user's files
