"""The build engine shared by both builders: Dask executors give byte-identical datasets (a LocalCluster, and a
scheduler with two worker processes started from the command line, one of them killed mid-build), resume is keyed
by the content of the inputs, a kill -9 anywhere in the finishing step resumes to the identical dataset, and OUT is
protected (--force, the lock, --resume of foreign directories)."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import sys
from pathlib import Path

import pytest
from support.nuscenes import VERSION, synthetic_dataroot, synthetic_nusc
from support.shared import made_once
from support.synth import synth_robotcar_root  # noqa: F401  (session fixture)

import nightbench.builders.nuscenes.build as ns_builder
import nightbench.builders.robotcar.build as rc_builder
from nightbench.builders.nuscenes import build_nuscenes
from nightbench.builders.robotcar import BuildOptions, build_robotcar
from nightbench.builders.robotcar.selection import SelectionParams
from nightbench.builders.runner import Execution, run_frames
from nightbench.builders.session import BuildDir, input_fingerprint
from nightbench.datasets import layouts, open_dataset
from nightbench.errors import NightbenchError

SEQ = "2014-12-16-18-44-24"
SEL = SelectionParams(min_speed=0.02, test_fraction=0.3, gap_s=0.05, spacing=0.0, min_gt_points=1000)
QUIET = Execution(progress=False)
CASES = [("robotcar", "nightbench"), ("robotcar", "rnw"), ("nuscenes", "nightbench"), ("nuscenes", "rnw")]


def _ns_train_file() -> Path:
    """One training-scene file for every nuScenes build here (its path is a build parameter)."""
    folder = made_once("ns_night_train", lambda f: (f / "night_train_scenes.txt").write_text("scene-0003\n"))
    return folder / "night_train_scenes.txt"  # scene-0003: the synthetic world's first night scene


def build(kind: str, layout: str, out: Path, raw: Path, execution: Execution = QUIET, **kw) -> Path:
    """Build ``kind`` in ``layout`` at ``out``; returns the dataset root (OUT/<sequence> for RobotCar in RNW's)."""
    if kind == "robotcar":
        build_robotcar(BuildOptions(raw=raw, calib=raw, out=out, preset="rc-night", layout=layout, selection=SEL,
                                    execution=execution, **kw))
        return out / SEQ if layout == "rnw" else out
    kw.setdefault("train_scenes", _ns_train_file())
    build_nuscenes(synthetic_dataroot(), VERSION, "ns-night", out, layout=layout, execution=execution,
                   nusc=synthetic_nusc(), **kw)
    return out


def tree(root: Path) -> dict[str, str]:
    """SHA-256 of every file under ``root`` (hidden build state included, so leftovers show)."""
    return {p.relative_to(root).as_posix(): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(root.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def reference(synth_robotcar_root, tmp_path_factory):  # noqa: F811
    """A local single-process build of every case: {case: (root, tree)}."""
    tmp = tmp_path_factory.mktemp("engine_ref")
    out = {}
    for kind, layout in CASES:
        root = build(kind, layout, tmp / f"{kind}-{layout}", synth_robotcar_root)
        out[kind, layout] = (root, tree(root))
    return out


@pytest.mark.slow
def test_dask_local_cluster_builds_are_byte_identical(reference, synth_robotcar_root, tmp_path):  # noqa: F811
    for kind, layout in CASES:
        root = build(kind, layout, tmp_path / f"{kind}-{layout}", synth_robotcar_root,
                     Execution(dask_local=2, progress=False))
        assert tree(root) == reference[kind, layout][1], (kind, layout)


@pytest.mark.slow
def test_scheduler_and_worker_processes_and_a_killed_worker(reference, synth_robotcar_root, tmp_path):  # noqa: F811
    from distributed import Client
    from support.dask_cluster import KillSecondTask, local_cluster

    with local_cluster(tmp_path) as address:
        remote = Execution(dask_scheduler=address, progress=False)
        for kind, layout in CASES:
            root = build(kind, layout, tmp_path / f"{kind}-{layout}", synth_robotcar_root, remote)
            assert tree(root) == reference[kind, layout][1], (kind, layout)
        flag = tmp_path / "killed"
        with Client(address) as client:
            client.register_plugin(KillSecondTask(str(flag)))
            root = build("robotcar", "nightbench", tmp_path / "killed-build", synth_robotcar_root, remote)
            client.unregister_worker_plugin(KillSecondTask.name)
        assert flag.is_file()  # a worker was killed while it ran frames
        assert tree(root) == reference["robotcar", "nightbench"][1]  # no duplicates, no orphan temp files


def _interrupt_at(monkeypatch, module, name: str, call: int) -> None:
    """Make ``module.name`` raise KeyboardInterrupt (Ctrl-C) on its ``call``-th call."""
    real, calls = getattr(module, name), {"n": 0}

    def interrupted(*args, **kw):
        calls["n"] += 1
        if calls["n"] == call:
            raise KeyboardInterrupt
        return real(*args, **kw)

    monkeypatch.setattr(module, name, interrupted)


def test_resume_refused_after_a_changed_calibration_or_split_file(synth_robotcar_root, tmp_path,  # noqa: F811
                                                                   monkeypatch):
    raw = tmp_path / "raw"
    shutil.copytree(synth_robotcar_root / SEQ, raw / SEQ, copy_function=os.link)
    for sub in ("extrinsics", "models"):
        shutil.copytree(synth_robotcar_root / sub, raw / sub)
    with monkeypatch.context() as m:
        _interrupt_at(m, rc_builder, "read_image", 3)
        with pytest.raises(KeyboardInterrupt):
            build("robotcar", "nightbench", tmp_path / "rc", raw)
    calib = raw / "extrinsics" / "lms_front.txt"
    calib.write_text(calib.read_text().replace("0", "1", 1))
    with pytest.raises(NightbenchError, match="this input changed since the interrupted build started") as e:
        build("robotcar", "nightbench", tmp_path / "rc", raw, resume=True)
    assert str(e.value).startswith(f"{calib}: ") and "\n" not in str(e.value)
    # nuScenes: the training-scene file changes between the interruption and --resume
    train = tmp_path / "train.txt"
    train.write_text("scene-0003\n")
    with monkeypatch.context() as m:
        _interrupt_at(m, ns_builder, "load_cropped_image", 2)
        with pytest.raises(KeyboardInterrupt):
            build("nuscenes", "rnw", tmp_path / "ns", raw, train_scenes=train)
    train.write_text("# the same scene, another file\nscene-0003\n")
    with pytest.raises(NightbenchError, match="this input changed") as e:
        build("nuscenes", "rnw", tmp_path / "ns", raw, train_scenes=train, resume=True)
    assert str(e.value).startswith(f"{train}: ")
    with pytest.raises(NightbenchError, match="unfinished nightbench build"):
        open_dataset(tmp_path / "ns")


def _fs_ops_of_finishing(module, run) -> list[tuple[str, str]]:
    """Run ``run()`` and list the file-system changes (os.replace / unlink / rmdir) of its finishing step."""
    ops: list[tuple[str, str]] = []
    with pytest.MonkeyPatch.context() as m:
        _instrument(m, module, lambda name, path: ops.append((name, path)))
        run()
    return ops


def _instrument(m, module, on_op) -> None:
    finishing = {"on": False}
    real_finish = module._finish

    def finish(*args, **kw):
        finishing["on"] = True
        return real_finish(*args, **kw)

    m.setattr(module, "_finish", finish)
    for name in ("replace", "unlink", "rmdir"):
        real = getattr(os, name)

        def op(*args, _real=real, _name=name, **kw):
            if finishing["on"]:
                on_op(_name, str(args[-1] if _name == "replace" else args[0]))
            return _real(*args, **kw)

        m.setattr(os, name, op)


def _killed_at(module, run, k: int) -> None:
    """Fork; the child runs ``run()`` and kills itself with SIGKILL at the ``k``-th change of the finishing step."""
    pid = os.fork()
    if pid == 0:  # the child: never returns into pytest
        try:
            count = {"n": 0}

            def on_op(name, path):
                count["n"] += 1
                if count["n"] == k:
                    os.kill(os.getpid(), signal.SIGKILL)

            _instrument(pytest.MonkeyPatch(), module, on_op)
            run()
        finally:
            os._exit(0)
    _, status = os.waitpid(pid, 0)
    assert os.WIFSIGNALED(status) and os.WTERMSIG(status) == signal.SIGKILL, status


@pytest.mark.slow
@pytest.mark.parametrize("kind,layout", CASES)
def test_kill_9_during_finishing_then_resume(kind, layout, reference, synth_robotcar_root, tmp_path):  # noqa: F811
    module = rc_builder if kind == "robotcar" else ns_builder
    ref_root, ref_tree = reference[kind, layout]
    marker = layouts.RNW_ROBOTCAR.marker if (kind, layout) == ("robotcar", "rnw") else \
        layouts.rnw_nuscenes("night").marker if layout == "rnw" else layouts.NIGHTBENCH.marker
    ops = _fs_ops_of_finishing(module, lambda: build(kind, layout, tmp_path / "count", synth_robotcar_root))
    names = [Path(p).name for _, p in ops]
    at_marker = names.index(marker) + 1
    at_resume_record = names.index("resume.json") + 1
    # first finishing write; the marker's rename; the first record deleted after it; the resume record deleted
    points = [1, at_marker, at_marker + 1, at_resume_record]
    assert len(set(points)) == 4 and ops[-1][1].endswith(layouts.LOCK_FILE)
    base = tmp_path / "base"
    _killed_at(module, lambda: build(kind, layout, base, synth_robotcar_root), 1)
    for k in points:
        out = tmp_path / f"k{k}"
        shutil.copytree(base, out, symlinks=True)
        _killed_at(module, lambda out=out: build(kind, layout, out, synth_robotcar_root, resume=True), k)
        root = out / SEQ if (kind, layout) == ("robotcar", "rnw") else out
        if k <= at_marker:  # no marker yet: no reader accepts the directory
            with pytest.raises(NightbenchError, match="unfinished nightbench build"):
                open_dataset(root)
        else:  # the marker is there: the dataset is complete, the build state is still to be removed
            assert open_dataset(root).manifest_hash == open_dataset(ref_root).manifest_hash
        build(kind, layout, out, synth_robotcar_root, resume=True)
        assert tree(root) == ref_tree, k


def test_force_resume_and_lock_protect_out(tmp_path):
    params, inputs = {"a": 1}, input_fingerprint({})
    user = tmp_path / "mine"
    user.mkdir()
    (user / "thesis.tex").write_text("years of work")
    for kw in ({"force": True, "resume": False}, {"force": False, "resume": True}, {"force": False, "resume": False}):
        with pytest.raises(NightbenchError) as e, BuildDir(user, layouts.NIGHTBENCH, parameters=params,
                                                           inputs=inputs, **kw):
            pass
        assert str(e.value).startswith(f"{user}: ")
    assert (user / "thesis.tex").read_text() == "years of work" and not (user / layouts.LOCK_FILE).exists()
    # a directory nightbench wrote can be forced; a held lock refuses a second build at once
    ours = tmp_path / "ours"
    with BuildDir(ours, layouts.NIGHTBENCH, resume=False, force=False, parameters=params, inputs=inputs):
        (ours / "gt").mkdir()
        with pytest.raises(NightbenchError, match=r"another nightbench process is writing into this directory "
                                                  r"\(pid "), \
                BuildDir(ours, layouts.NIGHTBENCH, resume=True, force=False, parameters=params, inputs=inputs):
            pass
    assert not (ours / layouts.LOCK_FILE).exists()
    with BuildDir(ours, layouts.NIGHTBENCH, resume=False, force=True, parameters=params, inputs=inputs):
        assert not (ours / "gt").exists()
    # temporary files of a killed writer are swept on resume
    (ours / "gt").mkdir()
    (ours / "gt" / ".1.npy.k2j3.tmp").write_bytes(b"half")
    with BuildDir(ours, layouts.NIGHTBENCH, resume=True, force=False, parameters=params, inputs=inputs):
        assert not (ours / "gt" / ".1.npy.k2j3.tmp").exists()


@pytest.mark.slow
def test_two_concurrent_builds_into_one_out_exactly_one_succeeds(synth_robotcar_root, tmp_path):  # noqa: F811
    out = tmp_path / "shared"
    go_r, go_w = os.pipe()
    children = []
    for i in range(2):
        pid = os.fork()
        if pid == 0:
            code = 1
            try:
                os.close(go_w)
                os.read(go_r, 1)  # start together
                build("robotcar", "nightbench", out, synth_robotcar_root)
                code = 0
            except NightbenchError as exc:
                (tmp_path / f"error{i}.txt").write_text(str(exc))
                code = 2
            finally:
                os._exit(code)
        children.append(pid)
    os.close(go_r)
    os.write(go_w, b"xx")
    os.close(go_w)
    codes = sorted(os.waitstatus_to_exitcode(os.waitpid(pid, 0)[1]) for pid in children)
    assert codes == [0, 2]
    (error,) = [p.read_text() for p in tmp_path.glob("error*.txt")]
    assert "another nightbench process is writing into this directory" in error or \
        "finished dataset is already here" in error
    assert open_dataset(out).split_ids("test")


def test_dask_options_without_the_dist_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with BuildDir(tmp_path / "o", layouts.NIGHTBENCH, resume=False, force=False, parameters={},
                  inputs=input_fingerprint({})) as out:
        with pytest.raises(NightbenchError, match=r"need Dask: pip install 'nightbench\[dist\]'"):
            run_frames(len, None, [("a", "x")], out, Execution(dask_local=2, progress=False))
    with pytest.raises(NightbenchError, match="either --dask-scheduler or --dask-local"):
        Execution(dask_scheduler="tcp://127.0.0.1:8786", dask_local=2)


def test_unreachable_scheduler_is_an_error_before_out_exists(synth_robotcar_root, tmp_path, monkeypatch):  # noqa: F811
    import socket

    from nightbench.builders import runner

    with socket.socket() as sock:  # a port that nothing listens on
        sock.bind(("127.0.0.1", 0))
        address = f"tcp://127.0.0.1:{sock.getsockname()[1]}"
    monkeypatch.setattr(runner, "CONNECT_TIMEOUT_S", 2.0)
    remote = Execution(dask_scheduler=address, progress=False)
    for kind in ("robotcar", "nuscenes"):
        with pytest.raises(NightbenchError, match="cannot reach the Dask scheduler") as err:
            build(kind, "nightbench", tmp_path / kind, synth_robotcar_root, remote)
        assert address in str(err.value) and not (tmp_path / kind).exists()


def test_both_build_commands_share_the_execution_options():
    from click.testing import CliRunner
    from nightbench.cli.main import cli

    for kind, required in (("robotcar", ["--raw", "r", "--calib", "c", "--preset", "rc-night", "--out", "o"]),
                           ("nuscenes", ["--dataroot", "d", "--out", "o"])):
        r = CliRunner().invoke(cli, ["build", kind, *required, "--dask-local", "2", "--dask-scheduler", "tcp://x:1"])
        assert r.exit_code == 2 and r.output == "error: give either --dask-scheduler or --dask-local, not both\n"
        help_text = CliRunner().invoke(cli, ["build", kind, "--help"]).output
        for option in ("--workers", "--dask-scheduler", "--dask-local", "--skip-bad", "--quiet", "--resume",
                       "--force"):
            assert option in help_text, (kind, option)


def test_file_system_errors_are_one_line(synth_robotcar_root, tmp_path):  # noqa: F811
    from click.testing import CliRunner
    from nightbench.cli.main import cli

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    r = CliRunner().invoke(cli, ["build", "robotcar", "--raw", str(synth_robotcar_root), "--calib",
                                 str(synth_robotcar_root), "--preset", "rc-night", "--out", str(blocker / "out"),
                                 "--min-speed", "0.02", "--test-fraction", "0.3", "--test-spacing", "0",
                                 "--test-gap", "0.05", "--min-gt-points", "1000", "--quiet"])
    assert r.exit_code == 2 and r.output.startswith("error: ") and r.output.count("\n") == 1, r.output
    assert "Not a directory" in r.output and str(blocker) in r.output
    assert blocker.read_text() == "not a folder"


def test_disk_full_during_a_build_and_a_read_only_eval_out(tmp_path, monkeypatch):
    """OSErrors in the middle of work: one line naming the file being written, exit 2, no temporary file left."""
    import errno

    import numpy as np
    from click.testing import CliRunner
    from nightbench.cli.main import cli

    real_fsync, calls = os.fsync, {"n": 0}

    def disk_fills_up(fd):
        calls["n"] += 1
        if calls["n"] == 6:
            raise OSError(errno.ENOSPC, "No space left on device")
        return real_fsync(fd)

    out, args = tmp_path / "ns", ["build", "nuscenes", "--dataroot", str(synthetic_dataroot()), "--version", VERSION,
                                  "--train-scenes", str(_ns_train_file()), "--out", str(tmp_path / "ns"), "--quiet"]
    with monkeypatch.context() as m:
        m.setattr(os, "fsync", disk_fills_up)
        r = CliRunner().invoke(cli, args)
    assert r.exit_code == 2 and r.output.count("\n") == 1, r.output
    assert r.output.startswith(f"error: {out}/") and r.output.endswith(": No space left on device\n")
    assert not list(out.rglob("*.tmp")) and not (out / "dataset.json").exists()
    # eval --out on a read-only file system: the rename of results.json is refused
    ds = build("nuscenes", "nightbench", tmp_path / "ds", tmp_path)
    pred = tmp_path / "pred"
    pred.mkdir()
    for i in open_dataset(ds).split_ids("test"):
        np.save(pred / f"{i}.npy", np.full((384, 768), 10.0, np.float32))
    real_replace = os.replace

    def read_only(src, dst, *a, **kw):
        if str(dst).startswith(str(tmp_path / "scores")):
            raise OSError(errno.EROFS, "Read-only file system")
        return real_replace(src, dst, *a, **kw)

    monkeypatch.setattr(os, "replace", read_only)
    r = CliRunner().invoke(cli, ["eval", "--dataset", str(ds), "--protocol", "rnw-nuscenes", "--pred", str(pred),
                                 "--out", str(tmp_path / "scores"), "--quiet"])
    assert r.exit_code == 2 and r.output.count("\n") == 1 and r.output.endswith(": Read-only file system\n"), r.output
    assert str(tmp_path / "scores") in r.output and not list((tmp_path / "scores").rglob("*.tmp"))
