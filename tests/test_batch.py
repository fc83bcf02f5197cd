"""stabflow batch: many files, one pipeline; failures kept, resume, signals, executors."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from conftest import TEST_STAGES
from media import leftovers, probe, write_clip
from stabflow import batching
from stabflow.cli import main
from stabflow.errors import Stopped, UsageError

# A compensator that takes its time, so a batch can be stopped while a file is being written.
SLOW = '''
import time
import stabflow
from stabflow_plugins.warp import WarpCompensator


class Slow(WarpCompensator):
    name = "slow"
    description = "warp, 0.1 s a frame"

    def compensate(self, picture, warp):
        time.sleep(0.1)
        return super().compensate(picture, warp)


@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(Slow)
'''


# A compensator that holds its file in progress: at the fourth frame it says so (a file beside
# this plugin) and waits until the batch stops its worker (the stop that the local pool hands
# every worker, which the run also checks at every frame), 60 s at most.
BLOCKING = '''
import time
from pathlib import Path

import stabflow
from stabflow.batching import worker
from stabflow_plugins.warp import WarpCompensator


class Blocking(WarpCompensator):
    name = "blocking"
    description = "warp; at frame 3, blocks until the batch stops its worker"

    def compensate(self, picture, warp):
        self.frame = getattr(self, "frame", -1) + 1
        if self.frame == 3:
            Path(__file__).with_name("blocked").touch()
            deadline = time.monotonic() + 60
            while not worker._STOP.is_set() and time.monotonic() < deadline:
                time.sleep(0.01)
        return super().compensate(picture, warp)


@stabflow.hookimpl
def stabflow_register_stages(registry):
    registry.register(Blocking)
'''


@pytest.fixture
def tree(tmp_path):
    """An input tree: two good clips (one in a folder with a space and a non-ASCII name, in
    Matroska), an undecodable file and a text file a folder search must pass over."""
    root = tmp_path / "trip"
    (root / "day 2").mkdir(parents=True)
    write_clip(root / "beach.mp4")
    write_clip(root / "day 2" / "café.mkv", n_frames=12)
    (root / "broken.mp4").write_bytes(b"not a video at all" * 20)
    (root / "notes.txt").write_text("not a video")
    return root


def run_cli(*args):
    return CliRunner().invoke(main, ["batch", *map(str, args)], catch_exceptions=False)


def statuses(report: dict) -> dict:
    return {Path(f["input"]).name: f["status"] for f in report["files"]}


def test_a_tree_is_stabilized_and_a_bad_file_does_not_stop_the_others(tree, tmp_path,
                                                                       write_pipeline):
    out = tmp_path / "out"
    result = run_cli(write_pipeline(), tree, "--recursive", "-o", out, "-j", "2", "--json")
    assert result.exit_code == 1  # one file failed
    report = json.loads(result.output)
    assert statuses(report) == {"beach.mp4": "done", "café.mkv": "done", "broken.mp4": "failed"}
    failed = next(f for f in report["files"] if f["status"] == "failed")
    assert "broken.mp4" in failed["error"] and failed["output"].endswith("broken.mp4")
    done = next(f for f in report["files"] if f["input"].endswith("beach.mp4"))
    assert done["frames"] == 24 and done["fps"] > 0 and done["seconds"] > 0
    # The relative path and the container are kept; audio and every frame survive.
    mkv = probe(out / "day 2" / "café.mkv")
    assert mkv["format"] == "matroska,webm" and len(mkv["pts"]) == 12
    assert probe(out / "beach.mp4")["audio_samples"] == probe(tree / "beach.mp4")["audio_samples"]
    assert not (out / "broken.mp4").exists() and not leftovers(out)
    assert json.loads((out / batching.REPORT_NAME).read_text())["failed"] == 1


def test_resume_skips_what_is_up_to_date_and_redoes_the_rest(tree, tmp_path, write_pipeline):
    out, pipeline = tmp_path / "out", write_pipeline()
    first = batching.batch([tree], out, pipeline, recursive=True, jobs=1)
    assert first.count("done") == 2 and first.count("failed") == 1
    again = batching.batch([tree], out, pipeline, recursive=True, jobs=1, resume=True)
    assert {Path(f.input).name: f.status for f in again.files} == {
        "beach.mp4": "skipped", "café.mkv": "skipped", "broken.mp4": "failed"}
    os.utime(tree / "beach.mp4")  # a changed input is done again
    (out / "day 2" / "café.mkv").write_bytes(b"truncated")  # so is a damaged output
    changed = batching.batch([tree], out, pipeline, recursive=True, jobs=1, resume=True)
    assert {Path(f.input).name: f.status for f in changed.files} == {
        "beach.mp4": "done", "café.mkv": "done", "broken.mp4": "failed"}
    other = batching.batch([tree], out, pipeline, ["smoother.name=identity"], recursive=True,
                           jobs=1, resume=True)  # other settings: everything again
    assert other.count("skipped") == 0 and other.count("done") == 2


def test_an_output_folder_inside_the_input_tree_is_never_an_input(tree, write_pipeline):
    out = tree / "stable"
    for _ in range(2):
        report = batching.batch([tree], out, write_pipeline(), recursive=True, jobs=1,
                                overwrite=True)
        assert sorted(Path(f.input).name for f in report.files) == [
            "beach.mp4", "broken.mp4", "café.mkv"]


def test_dry_run_lists_and_writes_nothing_and_names_follow_the_template(tree, tmp_path,
                                                                        write_pipeline):
    out = tmp_path / "out"
    result = run_cli(write_pipeline(), tree / "*.mp4", "-o", out, "--dry-run",
                     "--name", "{stem}_stable.mkv")
    assert result.exit_code == 0
    assert f"{tree / 'beach.mp4'} -> {out / 'beach_stable.mkv'}" in result.output
    assert "café" not in result.output  # the glob does not cross folders
    assert not out.exists()


def test_clashing_names_and_bad_templates_are_refused_before_any_work(tree, tmp_path):
    (tree / "day 2" / "beach.mp4").write_bytes(b"x")
    out = tmp_path / "o"
    result = CliRunner().invoke(main, ["batch", str(tree), "-r", "-o", str(out), "--name",
                                       "{name}"])
    assert result.exit_code == 2 and "would both be written to" in result.output
    assert not out.exists()
    with pytest.raises(UsageError, match=r"--name '\{size\}': KeyError"):
        batching.plan([tree], out, "{size}")
    with pytest.raises(UsageError, match="no such file or folder"):
        batching.plan([tmp_path / "missing"], out)


def started_batch(tree, tmp_path, write_pipeline, stage, *options, **popen):
    """``stabflow batch`` of two files through the ``stage`` compensator (SLOW's "slow" or
    BLOCKING's "blocking"), with ``options``, as a process (``popen``: more Popen arguments),
    once the first file is in progress (its temporary output exists; blocking: it blocks)."""
    plugin = tmp_path / f"{stage}.py"
    plugin.write_text(SLOW if stage == "slow" else BLOCKING)
    out = tmp_path / "out"
    pipeline = write_pipeline(stages={"compensator": stage},
                              plugins=[str(TEST_STAGES), str(plugin)])
    process = subprocess.Popen(
        [sys.executable, "-m", "stabflow", "batch", str(pipeline), str(tree / "beach.mp4"),
         str(tree / "day 2" / "café.mkv"), "-o", str(out), "-q", *options],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen)

    def in_progress():
        if stage == "blocking":
            return (tmp_path / "blocked").exists()
        return out.exists() and leftovers(out)

    deadline = time.monotonic() + 120
    while not in_progress() and time.monotonic() < deadline:
        assert process.poll() is None, process.communicate()
        time.sleep(0.05)
    return process, out


def own_lines(stderr: str) -> list[str]:
    """stderr without FFmpeg's log lines (``[libx264 @ 0x...] ...``)."""
    return [line for line in stderr.splitlines() if not line.startswith("[")]


def assert_all_interrupted_and_nothing_left(out: Path) -> None:
    assert sorted(p.name for p in out.iterdir()) == [batching.REPORT_NAME]
    report = json.loads((out / batching.REPORT_NAME).read_text())
    assert set(statuses(report).values()) == {"interrupted"}


@pytest.mark.parametrize("group", [False, True], ids=["batch", "process-group"])
def test_sigterm_stops_the_batch_and_leaves_no_partial_output(tree, tmp_path, write_pipeline,
                                                              group):
    """SIGTERM to the batch, or to its whole process group (its workers too, as a service
    manager sends it), while a file is being written: that file and the one not started are
    interrupted and nothing but the report is left."""
    process, out = started_batch(tree, tmp_path, write_pipeline, "blocking", "-j", "1",
                                 start_new_session=True)
    if group:
        os.killpg(process.pid, signal.SIGTERM)
    else:
        process.send_signal(signal.SIGTERM)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 128 + signal.SIGTERM, stderr
    assert own_lines(stderr) == [f"stabflow: terminated (SIGTERM); the files that finished are "
                                 f"kept (see {out / batching.REPORT_NAME})"]
    assert_all_interrupted_and_nothing_left(out)


@pytest.mark.parametrize("executor", ["local", "dask"])
def test_a_file_being_measured_when_the_batch_stops_is_done_and_resume_skips_it(
        tmp_path, write_pipeline, executor):
    """Stopped while an output is measured (``metrics``), that file is complete: the report
    says done, its metrics that they were stopped, and the state records it, so ``resume``
    skips it. The file not yet started is interrupted."""
    if executor == "dask":
        pytest.importorskip("distributed")
    inputs, out, pipeline, stop = tmp_path / "in", tmp_path / "out", write_pipeline(), \
        threading.Event()
    inputs.mkdir()
    for name in ("a.mp4", "b.mp4"):  # 640x360: measuring takes a while longer than the run
        write_clip(inputs / name, n_frames=90, width=640, height=360)
    files = [inputs / "a.mp4", inputs / "b.mp4"]

    def stop_once_a_is_written():
        deadline = time.monotonic() + 120
        while not (out / "a.mp4").exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        stop.set()

    threading.Thread(target=stop_once_a_is_written, daemon=True).start()
    with pytest.raises(Stopped):
        batching.batch(files, out, pipeline, jobs=1, metrics=True, stop=stop, executor=executor)
    report = json.loads((out / batching.REPORT_NAME).read_text())
    assert statuses(report) == {"a.mp4": "done", "b.mp4": "interrupted"}
    assert report["files"][0]["metrics"] == {"error": batching.STOPPED}
    assert sorted(p.name for p in out.iterdir()) == sorted(
        ["a.mp4", batching.REPORT_NAME, batching.STATE_NAME])
    again = batching.batch(files, out, pipeline, jobs=1, resume=True)
    assert [f.status for f in again.files] == ["skipped", "done"]


def test_ctrl_c_stops_a_dask_batch_with_one_line_and_no_partial_output(tree, tmp_path,
                                                                       write_pipeline):
    """The terminal's Ctrl-C reaches the whole process group, the LocalCluster's workers too:
    they leave it to the batch, whose running files stop at their next frame."""
    pytest.importorskip("distributed")
    process, out = started_batch(
        tree, tmp_path, write_pipeline, "slow", "-j", "2", "--executor", "dask",
        start_new_session=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    os.killpg(process.pid, signal.SIGINT)
    _, stderr = process.communicate(timeout=60)
    assert process.returncode == 130, stderr
    lines = stderr.splitlines()
    assert lines[-1] == (f"stabflow: interrupted; the files that finished are kept (see "
                         f"{out / batching.REPORT_NAME})")
    # dask says nothing of cancelled tasks, workers killed or KeyboardInterrupts
    assert not [line for line in lines if "WARNING" in line or "ERROR" in line
                or "Traceback" in line], stderr
    assert_all_interrupted_and_nothing_left(out)


def test_a_dask_local_cluster_runs_the_same_jobs(tree, tmp_path, write_pipeline):
    pytest.importorskip("distributed")
    out = tmp_path / "out"
    report = batching.batch([tree], out, write_pipeline(), recursive=True, jobs=2,
                            executor="dask")
    assert {Path(f.input).name: f.status for f in report.files} == {
        "beach.mp4": "done", "café.mkv": "done", "broken.mp4": "failed"}
    assert len(probe(out / "beach.mp4")["pts"]) == 24


def test_an_existing_cluster_gets_as_many_files_at_once_as_its_workers_have_threads(
        tree, tmp_path, write_pipeline):
    distributed = pytest.importorskip("distributed")
    for index in range(3):
        write_clip(tree / f"more{index}.mp4", n_frames=8, audio=None)
    from stabflow.bus import Bus

    seen = []
    bus = Bus()
    bus.subscribe(lambda message: seen.append(len(message.current)), batching.FileProgress)
    with distributed.LocalCluster(n_workers=3, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        report = batching.batch([tree], tmp_path / "out", write_pipeline(), recursive=True,
                                executor="dask", scheduler=cluster.scheduler_address, bus=bus)
    assert report.count("done") == 5 and report.count("failed") == 1
    assert max(seen) == 3  # not this machine's core count


def test_the_example_script_writes_h265_with_the_audio_copied(tree, tmp_path):
    import runpy

    from media import require_encoders

    require_encoders("libx265")
    (tree / "broken.mp4").unlink()
    example = runpy.run_path(str(Path(__file__).parent.parent / "examples" / "batch_h265.py"))
    out = tmp_path / "stable"
    assert example["main"]([str(tree), str(out), "--jobs", "2"]) == 0
    written = probe(out / "day 2" / "café.mkv")
    assert ("video", "hevc") in written["streams"] and ("audio", "aac") in written["streams"]
    assert written["audio_samples"] == probe(tree / "day 2" / "café.mkv")["audio_samples"]
    assert example["main"]([str(tree), str(out)]) == 0  # again: everything skipped
    report = json.loads((out / batching.REPORT_NAME).read_text())
    assert report["skipped"] == 2


def test_metrics_measure_every_output_into_the_report(tree, tmp_path, write_pipeline):
    (tree / "broken.mp4").unlink()
    report = batching.batch([tree], tmp_path / "out", write_pipeline(), recursive=True, jobs=1,
                            metrics=True)
    for result in report.files:
        assert result.status == "done"
        assert result.metrics["frames_in"] == result.metrics["frames_out"] == result.frames
        assert {"itf_in", "itf_out", "jitter_out_px", "stability_out", "framing"} <= set(
            result.metrics)


def test_the_input_tree_is_never_written_to(tree, tmp_path, write_pipeline):
    """Nothing in the input folders is created, changed or removed, whatever becomes of each
    file: the tree's contents and times are compared."""
    def snapshot():
        return {p: (p.stat().st_mtime_ns, p.read_bytes() if p.is_file() else None)
                for p in sorted(tree.rglob("*"))}

    before = snapshot()
    report = batching.batch([tree], tmp_path / "out", write_pipeline(), recursive=True, jobs=2,
                            metrics=True)
    assert report.count("done") == 2 and report.count("failed") == 1
    assert snapshot() == before


def without_write_overrides():
    """In a child before exec: give up root's CAP_DAC_OVERRIDE and CAP_DAC_READ_SEARCH (from
    the bounding set, so that the program run has neither), which let root write where the
    permission bits say no."""
    import ctypes

    if os.geteuid() == 0:
        libc = ctypes.CDLL(None, use_errno=True)
        for capability in (1, 2):
            if libc.prctl(24, capability, 0, 0, 0):  # PR_CAPBSET_DROP
                raise OSError(ctypes.get_errno(), "prctl(PR_CAPBSET_DROP)")


def require_read_only(folder: Path) -> None:
    """Skip unless a process without those capabilities is refused a new file in ``folder``."""
    probe = subprocess.run([sys.executable, "-c", f"open({str(folder / 'probe')!r}, 'w')"],
                           preexec_fn=without_write_overrides, capture_output=True, text=True)
    if probe.returncode == 0:
        pytest.skip(f"{folder} cannot be made read-only here")
    if "PermissionError" not in probe.stderr:
        pytest.skip(f"cannot run without write permission: {probe.stderr[-200:]}")


def test_a_read_only_input_tree_is_stabilized(tree, tmp_path, write_pipeline):
    """Inputs on read-only media: the tree's folders and files lose their write permission,
    and the batch runs without the capabilities that let root write there anyway (a probe
    first checks that the tree is in fact read-only to it)."""
    out = tmp_path / "out"
    for path in sorted(tree.rglob("*"), reverse=True) + [tree]:
        path.chmod(0o555 if path.is_dir() else 0o444)
    try:
        require_read_only(tree)
        done = subprocess.run(
            [sys.executable, "-m", "stabflow", "batch", str(write_pipeline()), str(tree), "-r",
             "-o", str(out), "--json", "-j", "2"],
            preexec_fn=without_write_overrides, capture_output=True, text=True, timeout=240)
    finally:
        for path in [tree, *tree.rglob("*")]:
            path.chmod(0o755 if path.is_dir() else 0o644)
    assert done.returncode == 1, done.stderr  # broken.mp4 fails, the others do not
    assert statuses(json.loads(done.stdout)) == {"beach.mp4": "done", "café.mkv": "done",
                                                 "broken.mp4": "failed"}
    assert len(probe(out / "day 2" / "café.mkv")["pts"]) == 12


@pytest.mark.parametrize("where", ["read-only folder", "inside a read-only folder"])
def test_a_read_only_output_folder_is_one_clear_error_before_any_file(tree, tmp_path,
                                                                     write_pipeline, where):
    """The output folder (or the folder it is to be created in) has no write permission, and
    the batch runs without root's capabilities to write there anyway (a probe first checks
    that the folder is in fact read-only to it): one line naming the folder, exit 1, nothing
    written, no worker started."""
    locked = tmp_path / "locked"
    locked.mkdir()
    out = locked if where == "read-only folder" else locked / "out"
    pipeline = write_pipeline()
    locked.chmod(0o555)
    try:
        require_read_only(locked)
        done = subprocess.run(
            [sys.executable, "-m", "stabflow", "batch", str(pipeline), str(tree / "beach.mp4"),
             "-o", str(out)], preexec_fn=without_write_overrides, capture_output=True,
            text=True, timeout=240)
    finally:
        locked.chmod(0o755)
    assert done.returncode == 1, done.stderr
    assert own_lines(done.stderr) == [f"stabflow: error: {out}: the outputs cannot be written "
                                      f"there (Permission denied)"]
    assert list(locked.iterdir()) == []


def test_an_output_folder_below_a_file_is_one_clear_error(tree, tmp_path, write_pipeline):
    """The same failure as a read-only folder, without root's capabilities to drop: a folder
    of the output path is a file."""
    (tmp_path / "taken").write_text("a file, not a folder")
    out = tmp_path / "taken" / "out"
    result = run_cli(write_pipeline(), tree / "beach.mp4", "-o", out)
    assert result.exit_code == 1
    assert result.stderr.splitlines() == [f"stabflow: error: {out}: the outputs cannot be "
                                          f"written there (Not a directory)"]
    assert (tmp_path / "taken").read_text() == "a file, not a folder"


def test_dask_missing_is_one_clear_error_and_leaves_nothing(tree, tmp_path, monkeypatch):
    """Without dask.distributed installed (imports of dask and distributed fail here), the
    dask executor is refused with how to install it: exit 2, no output folder, no report."""
    monkeypatch.setitem(sys.modules, "dask", None)
    monkeypatch.setitem(sys.modules, "distributed", None)
    out = tmp_path / "out"
    result = run_cli(tree / "beach.mp4", "-o", out, "--executor", "dask")
    assert result.exit_code == 2
    assert result.stderr.splitlines() == [
        "stabflow: error: --executor dask needs dask.distributed, which is not installed "
        "(pip install 'stabflow[dask]')"]
    assert not out.exists()


def test_existing_outputs_are_refused_unless_overwrite_or_resume(tree, tmp_path,
                                                                 write_pipeline):
    """A second batch into the same folder replaces nothing by default: one line naming an
    existing output and how many there are, exit 2, before any file starts; --overwrite does
    every file again; --resume --dry-run lists which files would be skipped and which done."""
    out, pipeline = tmp_path / "out", write_pipeline()
    inputs = [tree / "beach.mp4", tree / "day 2" / "café.mkv", tree / "broken.mp4"]
    assert run_cli(pipeline, *inputs, "-o", out, "-q").exit_code == 1  # broken.mp4 fails
    written = {p: p.stat().st_mtime_ns for p in out.rglob("*")}

    again = run_cli(pipeline, *inputs, "-o", out)
    assert again.exit_code == 2
    assert again.stderr.splitlines() == [
        f"stabflow: error: {out / 'beach.mp4'}: already exists (2 of the 3 outputs do); use "
        f"--overwrite to replace them or --resume to skip those up to date"]
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == written  # nothing touched
    assert run_cli(pipeline, *inputs, "-o", out, "--dry-run").exit_code == 2

    os.utime(tree / "beach.mp4")  # changed since: --resume does it again
    planned = run_cli(pipeline, *inputs, "-o", out, "--resume", "--dry-run")
    assert planned.exit_code == 0
    *files, total = planned.stdout.splitlines()
    assert files == [f"{inputs[0]} -> {out / 'beach.mp4'}",
                     f"{inputs[1]} -> {out / 'café.mkv'} (up to date: skipped)",
                     f"{inputs[2]} -> {out / 'broken.mp4'}"]
    assert total.endswith(": 1 skipped, 2 planned")
    assert {p: p.stat().st_mtime_ns for p in out.rglob("*")} == written

    replaced = batching.batch(inputs, out, pipeline, jobs=1, overwrite=True)
    assert [f.status for f in replaced.files] == ["done", "done", "failed"]
    for output in (out / "beach.mp4", out / "café.mkv"):
        assert output.stat().st_mtime_ns > written[output]
    assert len(probe(out / "café.mkv")["pts"]) == 12


def test_the_workers_preload_the_pipelines_module_and_the_stages_lazy_imports():
    """The worker processes' server imports these ahead, skipping silently a name that fails:
    each must import, the first the module stabflow.Pipeline comes from."""
    import importlib

    import stabflow
    from stabflow.batching.worker import PipelineSpec, preload

    names = preload(PipelineSpec().load())
    assert importlib.import_module(names[0]).Pipeline is stabflow.Pipeline
    assert "stabflow_plugins.kalman.filterpy_kalman" in names  # the default smoother's
    for name in names:
        importlib.import_module(name)
