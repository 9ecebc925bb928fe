"""The execution clients against a real cell-server on the mock cell: the Python client's
``execute_path`` (waited for with progress, or its operation at once), ``get_run``,
``list_runs``, ``stream_tracking_error`` and ``plot_tracking_error``, the API's refusals, and
``cellctl run`` end to end (text, ``--json``, the PNG of ``--plot``, exit status, the ErrorInfo
reason).

One module fixture builds the cell the executions need, the cheapest real way: the fillet's edge
model learned 30 mm along the default part's edge (before the calibrations, as in
test_localisation: the look is planned with the drawing's mounting), the laser calibrated (3
field positions, 3 orientations) and the tool (the server's defaults), an 80 mm coarse path
taught from 6 mm along the edge and a fine path along it. The laser looks 20 mm ahead of the
tool, so the first 20 mm of a run have no tracking error: 80 mm leave 60 mm covered. The fine
path is executed at 10 mm/s (waited for, with progress), again without waiting while its
tracking error is streamed (the Python client and ``cellctl run watch`` at once), as a given
path, and by ``cellctl run execute``. The mock cell (mockcell.py) runs 20 times faster than real
time with its arm's kinematic errors off: the tests check the clients, not the tracking error's
size against the arm's errors (tests/server/api/test_server_execution.cpp); the bound on the RMS
here is loose.

Environment (set by CTest): ``CELL_SERVER`` and ``CELLCTL`` are the binaries under test;
``PYTHONPATH`` holds ``<build>/python`` and ``clients/python``.
"""

from __future__ import annotations

import io
import json
import math
import re
import subprocess
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterator, List, Sequence

import grpc
import pytest

import mockcell
from cellclient import CellClient, CellError, plot_tracking_error
from cellclient.testing import Recorder, ServerProcess, binary_from_env
from cell.v1 import (
    calibration_service_pb2, execution_service_pb2, execution_service_pb2_grpc, operation_pb2,
    teaching_service_pb2)
from mockcell import PNG_SIGNATURE, Part, cellctl, mock_cell_server, png_size, refused

#: Feature curve indices (0.1 mm apart): where the fillet model is learned, where the coarse
#: teach starts (6 mm along the edge, as the server's tests); the model's region [mm].
SAMPLE_INDEX = 300
TEACH_START_INDEX = 60
REGION_MM = (-12.0, 12.0)
#: The coarse path [mm]: long enough that more than half of it is covered (module docstring).
MAX_LENGTH_MM = 80.0
#: The speed of the executions [mm/s].
SPEED_MM_PER_S = 10.0
#: The RMS tracking error of a fine path on the mock cell without kinematic errors stays well
#: below this [mm].
MAX_RMS_MM = 0.2
#: cellctl's plot [px] (clients/cellctl/plot.h), and the Python client's (9.6 x 5.4 in at 100 dpi).
CELLCTL_PNG_SIZE = (960, 540)
PYTHON_PNG_SIZE = (960, 540)
INVALID_ARGUMENT = grpc.StatusCode.INVALID_ARGUMENT
FAILED_PRECONDITION = grpc.StatusCode.FAILED_PRECONDITION
NOT_FOUND = grpc.StatusCode.NOT_FOUND
SUCCEEDED = execution_service_pb2.RUN_STATUS_SUCCEEDED


@dataclass
class Taught:
    """The cell the executions run on (the module fixture)."""

    server: ServerProcess
    part: Part
    fillet: "teaching_service_pb2.EdgeModel"
    laser: "calibration_service_pb2.Calibration"
    tool: "calibration_service_pb2.Calibration"
    coarse: "teaching_service_pb2.TeachCoarsePathResult"
    fine: "teaching_service_pb2.TeachFinePathResult"


@dataclass
class Executed:
    """The fine path executed at SPEED_MM_PER_S, with what the progress callback saw."""

    result: "execution_service_pb2.ExecutePathResult"
    states: List["operation_pb2.Operation"]

    @property
    def run(self) -> "execution_service_pb2.Run":
        return self.result.run


def assert_run_of_fine_path(run: "execution_service_pb2.Run", taught: Taught) -> None:
    """What every run of the fine path at SPEED_MM_PER_S must show."""
    assert run.path == taught.fine.path.name and run.given_path_label == ""
    assert run.status == SUCCEEDED, (run.status, run.status_message)
    assert run.speed_mm_per_s == SPEED_MM_PER_S
    assert run.mode == execution_service_pb2.MOTION_MODE_BLENDED
    assert run.tool == execution_service_pb2.TOOL_SOURCE_CALIBRATION
    assert {taught.laser.name, taught.tool.name} <= set(run.calibrations), run.calibrations
    assert run.produced_by.startswith("operations/") and run.create_time.seconds > 0
    assert run.path_length_mm == pytest.approx(taught.fine.path.length_mm, abs=1.0)
    e = run.tracking_error
    assert e.sample_count > 0
    assert 0.0 < e.rms_mm < MAX_RMS_MM, e
    assert e.p50_mm <= e.p95_mm <= e.max_mm and e.rms_mm <= e.max_mm, e
    assert run.path_length_mm / 2 < e.covered_length_mm <= run.path_length_mm + 1e-9, e


def assert_series(run: "execution_service_pb2.Run") -> None:
    """The series is the summary's: its count, ordered by arc length along the path, its RMS and
    max."""
    samples = list(run.samples)
    e = run.tracking_error
    assert len(samples) == e.sample_count > 0
    s = [x.s_mm for x in samples]
    assert s == sorted(s), "samples not ordered by s_mm"
    assert -1e-6 <= s[0] and s[-1] <= run.path_length_mm + 1e-6, (s[0], s[-1])
    errors = [x.error_mm for x in samples]
    assert all(math.isfinite(v) and v >= 0.0 for v in errors)
    assert math.sqrt(sum(v * v for v in errors) / len(errors)) == pytest.approx(e.rms_mm, abs=1e-9)
    assert max(errors) == pytest.approx(e.max_mm, abs=1e-12)
    assert all(x.profile_sequence > 0 for x in samples)


def without_samples(run: "execution_service_pb2.Run") -> "execution_service_pb2.Run":
    copy = execution_service_pb2.Run()
    copy.CopyFrom(run)
    del copy.samples[:]
    return copy


def run_names(runs: Sequence["execution_service_pb2.Run"]) -> List[str]:
    return [r.name for r in runs]


# -- fixtures ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def taught(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Taught]:
    """The mock cell's server with the edge model, both calibrations and the two paths."""
    with mock_cell_server(tmp_path_factory.mktemp("execution")) as server:
        with CellClient(server.address, timeout_s=10.0) as cell:
            started = time.monotonic()
            part = Part(cell)
            mockcell.look_at(cell, part, SAMPLE_INDEX, "test-execution-look")
            fillet = cell.create_edge_model("fillet", *REGION_MM, edge_model_id="fillet")
            with cell.lease("test-execution"):
                laser = cell.calibrate_laser(
                    calibration_id="laser", field_positions=3, orientations=3).calibration
                tool = cell.calibrate_tool(calibration_id="tool").calibration
            calibrated = time.monotonic()
            mockcell.look_at(cell, part, TEACH_START_INDEX, "test-execution-look")
            with cell.lease("test-execution"):
                coarse = cell.teach_coarse_path(fillet.name, path_id="coarse",
                                                max_length_mm=MAX_LENGTH_MM)
                fine = cell.teach_fine_path(coarse.path.name, path_id="fine",
                                            speed_mm_per_s=20.0)
            print(f"[figure] set-up: calibrations {calibrated - started:.1f} s, paths "
                  f"{time.monotonic() - calibrated:.1f} s wall time; fine path "
                  f"{fine.path.pose_count} poses over {fine.length_mm:.1f} mm")
        yield Taught(server, part, fillet, laser, tool, coarse, fine)


@pytest.fixture
def cell(taught: Taught) -> Iterator[CellClient]:
    with CellClient(taught.server.address, timeout_s=10.0) as client:
        yield client


@pytest.fixture(scope="module")
def executed(taught: Taught) -> Executed:
    states: List[operation_pb2.Operation] = []
    with CellClient(taught.server.address, timeout_s=10.0) as cell, cell.lease("test-execution"):
        started = time.monotonic()
        result = cell.execute_path("fine", run_id="fine-10", speed_mm_per_s=SPEED_MM_PER_S,
                                   progress=states.append)
        took = time.monotonic() - started
    e = result.run.tracking_error
    print(f"[figure] execution of {result.run.path_length_mm:.1f} mm at {SPEED_MM_PER_S} mm/s: "
          f"RMS {e.rms_mm:.4f} mm, max {e.max_mm:.4f} mm, p95 {e.p95_mm:.4f} mm, "
          f"{e.sample_count} samples over {e.covered_length_mm:.1f} mm, {took:.1f} s wall time, "
          f"cell time {result.run.cell_time.ToTimedelta()}")
    return Executed(result, states)


# -- execute_path ------------------------------------------------------------------------------


def test_execute_path_follows_the_fine_path(executed: Executed, taught: Taught) -> None:
    r = executed.result
    run = r.run
    assert run.name == "runs/fine-10" and run.localisation == ""
    assert_run_of_fine_path(run, taught)
    assert_series(run)
    assert 0 < run.first_profile_sequence <= run.last_profile_sequence
    assert r.profile_count > 0 and 0 < r.located_count <= r.profile_count
    assert run.tracking_error.sample_count <= r.located_count
    assert 0 <= r.unpaired_count <= r.profile_count
    assert run.cell_time.ToTimedelta().total_seconds() > run.path_length_mm / SPEED_MM_PER_S
    # The progress callback saw the operation to its end, its percent never going back.
    assert executed.states and executed.states[-1].done
    percents = [s.metadata.progress_percent for s in executed.states]
    assert percents == sorted(percents), percents
    assert all(s.metadata.kind == "execute_path" for s in executed.states)


def test_get_run_with_and_without_samples(executed: Executed, cell: CellClient) -> None:
    run = executed.run
    got = cell.get_run("fine-10")  # the bare id names it too
    assert got == cell.get_run(run.name)
    assert len(got.samples) == 0 and got.tracking_error == run.tracking_error
    assert got == without_samples(run)
    full = cell.get_run(run.name, include_samples=True)
    assert list(full.samples) == list(run.samples)
    assert_series(full)

    error = refused(cell.get_run, "no-such-run")
    assert (error.code, error.reason) == (NOT_FOUND, "NOT_FOUND"), error
    assert "runs/no-such-run" in error.message, error
    for malformed in ("Bad Name", "paths/fine", "runs/"):
        error = refused(cell.get_run, malformed)
        assert (error.code, error.reason, error.field) == (
            INVALID_ARGUMENT, "INVALID_RESOURCE_NAME", "name"), (malformed, error)


def test_list_runs_finds_it_and_filters_by_path(executed: Executed, taught: Taught,
                                                cell: CellClient) -> None:
    every = cell.list_runs()
    assert executed.run.name in run_names(every)
    assert all(len(r.samples) == 0 for r in every)
    listed = next(r for r in every if r.name == executed.run.name)
    assert listed == without_samples(executed.run)
    # Oldest first, every page.
    assert cell.list_runs(page_size=1) == every
    assert [r.create_time.ToMicroseconds() for r in every] == sorted(
        r.create_time.ToMicroseconds() for r in every)
    # Of one path, by id or name; a path never executed has none.
    of_fine = cell.list_runs("fine")
    assert executed.run.name in run_names(of_fine)
    assert {r.path for r in of_fine} == {taught.fine.path.name}
    assert cell.list_runs(taught.fine.path.name, page_size=1) == of_fine
    assert cell.list_runs(taught.coarse.path.name) == []
    error = refused(cell.list_runs, "Bad Name")
    assert (error.code, error.field) == (INVALID_ARGUMENT, "path"), error


def test_plot_tracking_error_writes_a_png(executed: Executed, cell: CellClient,
                                          tmp_path: Path) -> None:
    run = cell.get_run(executed.run.name, include_samples=True)
    out = tmp_path / "fine-10.png"
    plot_tracking_error(run, out)
    data = out.read_bytes()
    assert data[:8] == PNG_SIGNATURE
    assert png_size(data) == PYTHON_PNG_SIZE
    # Into a file object too; without its samples the plot says so (still a PNG).
    buffer = io.BytesIO()
    plot_tracking_error(cell.get_run(executed.run.name), buffer)
    assert buffer.getvalue()[:8] == PNG_SIGNATURE


def test_plot_tracking_error_of_a_synthetic_run(tmp_path: Path) -> None:
    """No server: a run with a look-ahead stretch and a gap, and a run without samples."""
    run = execution_service_pb2.Run(name="runs/synthetic", path="paths/p", path_length_mm=80.0,
                                    status=SUCCEEDED, speed_mm_per_s=10.0)
    for k in range(200, 801):
        s = 0.1 * k
        if not 60.0 < s < 62.0:
            run.samples.add(s_mm=s, error_mm=0.03 + 0.02 * math.sin(s / 5.0))
    run.tracking_error.sample_count = len(run.samples)
    run.tracking_error.max_mm = max(x.error_mm for x in run.samples)
    for name, message in (("synthetic.png", run), ("empty.png", execution_service_pb2.Run())):
        plot_tracking_error(message, str(tmp_path / name))
        assert png_size((tmp_path / name).read_bytes()) == PYTHON_PNG_SIZE


def test_stream_tracking_error_during_an_execution(taught: Taught, cell: CellClient) -> None:
    """A second execution, not waited for: the Python client's stream and `cellctl run watch`
    both see every sample once, in order, and end with it. The simulated clock is paused before
    the start until both readers are connected, so that the execution cannot end before they are
    (on a busy machine it could between its start and a pause after it)."""
    with cell.lease("test-execution-stream"):
        cell.set_sim_clock(real_time_factor=0.0)
        try:
            operation = cell.execute_path("fine", run_id="fine-streamed",
                                          speed_mm_per_s=SPEED_MM_PER_S, wait=False)
            assert isinstance(operation, operation_pb2.Operation) and not operation.done
            assert operation.metadata.kind == "execute_path"
            watch = subprocess.Popen(
                [str(binary_from_env("CELLCTL")), "--address", taught.server.address, "run",
                 "watch", operation.name], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                text=True)
            streamed = Recorder(cell.stream_tracking_error(operation))
            time.sleep(1.0)  # wall time, for both readers to connect
        finally:
            cell.set_sim_clock(real_time_factor=mockcell.REAL_TIME_FACTOR)
        result = cell.await_operation(operation, execution_service_pb2.ExecutePathResult)
    streamed.wait_for(lambda _: False, timeout_s=30.0)  # until the stream ends
    assert streamed.ended
    streamed.check()
    out, err = watch.communicate(timeout=60)

    run = result.run
    assert run.name == "runs/fine-streamed" and run.produced_by == operation.name
    assert run.status == SUCCEEDED, run.status_message
    messages = streamed.items
    samples = [s for m in messages for s in m.samples]
    assert messages
    assert samples == list(run.samples), (len(samples), len(run.samples))
    assert all(m.path_length_mm == pytest.approx(run.path_length_mm, abs=1e-6) for m in messages)
    tool_s = [m.tool_s_mm for m in messages]
    assert tool_s == sorted(tool_s) and tool_s[-1] <= run.path_length_mm + 1e-6, tool_s
    # The tool follows the laser: a sample lies where the tool was or will be.
    assert all(m.samples[-1].s_mm <= m.tool_s_mm + 1e-6 for m in messages if m.samples)

    assert watch.returncode == 0, (out, err)
    printed = [float(v) for v in re.findall(r"^  s +(-?\d+\.\d{3}) mm  error \d+\.\d{4} mm$", out,
                                            re.M)]
    assert printed == [float(f"{s.s_mm:.3f}") for s in samples], out
    assert re.search(rf"^ended          {len(samples)} samples, the tool at \d+\.\d{{3}} of "
                     rf"\d+\.\d{{3}} mm$", out, re.M), out


def test_stream_tracking_error_without_an_execution(executed: Executed, cell: CellClient) -> None:
    error = refused(list, cell.stream_tracking_error())
    assert error.code == NOT_FOUND, error
    # A finished execution, and an operation that is not one.
    error = refused(list, cell.stream_tracking_error(executed.run.produced_by))
    assert error.code == NOT_FOUND, error
    backup = cell.backup_database()
    error = refused(list, cell.stream_tracking_error(backup.name))
    assert error.code == NOT_FOUND, error
    cell.wait_operation(backup.name, timeout_s=30)
    error = refused(list, cell.stream_tracking_error("Bad Name"))
    assert (error.code, error.field) == (INVALID_ARGUMENT, "operation"), error


def test_execute_a_given_path(taught: Taught, cell: CellClient) -> None:
    poses = list(cell.get_path("fine").feature_poses)
    label = "the fine path, given"
    with cell.lease("test-execution-given"):
        result = cell.execute_path(given_path=(label, poses), edge_model="fillet",
                                   run_id="given", speed_mm_per_s=20.0)
    run = result.run
    print(f"[figure] given path: RMS {run.tracking_error.rms_mm:.4f} mm over "
          f"{run.tracking_error.covered_length_mm:.1f} mm")
    assert (run.name, run.path, run.given_path_label) == ("runs/given", "", label)
    assert run.status == SUCCEEDED, run.status_message
    assert run.path_length_mm == pytest.approx(taught.fine.path.length_mm, abs=1.0)
    assert_series(run)
    assert run.name not in run_names(cell.list_runs("fine"))
    assert run.name in run_names(cell.list_runs())


def test_bad_execute_requests_are_refused(executed: Executed, taught: Taught,
                                          cell: CellClient) -> None:
    count = len(cell.list_runs())
    # The lease is checked when the request is otherwise good.
    error = refused(cell.execute_path, "fine")
    assert (error.code, error.reason) == (FAILED_PRECONDITION, "LEASE_REQUIRED"), error
    with pytest.raises(ValueError):
        cell.execute_path()
    with pytest.raises(ValueError):
        cell.execute_path("fine", given_path=("both", []))
    with pytest.raises(ValueError):
        cell.execute_path("fine", mode="sideways")
    with cell.lease("test-execution-bad") as lease:
        for name in ("Bad Name", "referenceParts/fine", "paths/"):
            error = refused(cell.execute_path, name)
            assert (error.code, error.reason, error.field) == (
                INVALID_ARGUMENT, "INVALID_RESOURCE_NAME", "path"), (name, error)
        error = refused(cell.execute_path, "no-such-path")
        assert (error.code, error.reason) == (NOT_FOUND, "NOT_FOUND"), error
        assert "paths/no-such-path" in error.message, error
        error = refused(cell.execute_path, "fine", localisation="no-such-localisation")
        assert error.code == NOT_FOUND, error
        error = refused(cell.execute_path, "fine", speed_mm_per_s=1000.0)
        assert (error.code, error.field) == (INVALID_ARGUMENT, "speed_mm_per_s"), error
        assert "1000" in error.message, error
        poses = list(cell.get_path("fine").feature_poses)[:5]
        error = refused(cell.execute_path, given_path=("given", poses), localisation="somewhere")
        assert (error.code, error.field) == (INVALID_ARGUMENT, "localisation"), error

        # Enum values the proto does not define, sent as they are through the stub.
        with grpc.insecure_channel(taught.server.address) as channel:
            stub = execution_service_pb2_grpc.ExecutionServiceStub(channel)
            metadata = (("cell-lease-id", lease.lease_id),)
            for field, raw in (("mode", {"mode": 7}), ("tool", {"tool": 9})):
                request = execution_service_pb2.ExecutePathRequest(path="paths/fine", **raw)
                with pytest.raises(grpc.RpcError) as caught:
                    stub.ExecutePath(request, timeout=10.0, metadata=metadata)
                assert caught.value.code() == INVALID_ARGUMENT, caught.value
                error = CellError.from_rpc_error(caught.value)
                assert error.field == field, error
                assert str(raw[field]) in error.message, error
    assert len(cell.list_runs()) == count  # nothing executed, nothing stored


# -- cellctl run -------------------------------------------------------------------------------


def test_cellctl_run_execute(taught: Taught, cell: CellClient) -> None:
    run = cellctl(taught.server, "run", "execute", "fine", "--speed", str(SPEED_MM_PER_S),
                  "--id", "cellctl-run")
    assert run.returncode == 0, (run.stdout, run.stderr)
    out = run.stdout
    # Not a terminal: a plain progress line per stage and 10 %, first.
    assert re.match(r"^.+ \d+%\n", out), out
    assert re.search(r"^operation      operations/\S+  execute_path  \d+\.\d{3} s$", out,
                     re.M), out
    stored = cell.get_run("cellctl-run")
    assert_run_of_fine_path(stored, taught)
    e = stored.tracking_error
    for line in ("run            runs/cellctl-run\n", "executed       paths/fine\n",
                 "localisation   -\n", "mode           blended\n",
                 "speed          10.000 mm/s\n", "status         succeeded\n",
                 f"produced by    {stored.produced_by}\n",
                 f"tracking error {e.sample_count} samples, covering "
                 f"{e.covered_length_mm:.3f} of {stored.path_length_mm:.3f} mm\n",
                 f"  rms          {e.rms_mm:.4f} mm\n", f"  max          {e.max_mm:.4f} mm\n",
                 f"  p50          {e.p50_mm:.4f} mm\n", f"  p95          {e.p95_mm:.4f} mm\n"):
        assert line in out, (line, out)
    assert re.search(r"^tool           calibration  \[.+\] mm  q=\(.+\)  \(T_wrist_tool\)$", out,
                     re.M), out
    assert re.search(r"^profiles taken \d+, \d+ with the feature located, \d+ without pose$",
                     out, re.M), out
    end = cell.get_cell_state().last_lease_end
    assert end.client_name == "test-cellctl", end


def test_cellctl_run_list_and_show(executed: Executed, taught: Taught, cell: CellClient,
                                   tmp_path: Path) -> None:
    server = taught.server
    listed = cellctl(server, "run", "list")
    assert listed.returncode == 0, listed.stderr
    names = re.findall(r"^(runs/\S+)  ", listed.stdout, re.M)
    assert names == run_names(cell.list_runs()), listed.stdout
    e = executed.run.tracking_error
    assert re.search(rf"^runs/fine-10  paths/fine  succeeded  10\.0 mm/s  rms {e.rms_mm:.4f} mm  "
                     rf"max {e.max_mm:.4f} mm  {e.sample_count} samples  \S+$", listed.stdout,
                     re.M), listed.stdout
    of_fine = cellctl(server, "run", "list", "--path", "paths/fine")
    assert of_fine.returncode == 0, of_fine.stderr
    assert re.findall(r"^(runs/\S+)  paths/fine  ", of_fine.stdout, re.M) == run_names(
        cell.list_runs("fine")), of_fine.stdout
    none = cellctl(server, "run", "list", "--path", "coarse")
    assert (none.returncode, none.stdout) == (0, "(no runs)\n"), none
    as_json = cellctl(server, "--json", "run", "list", "--path", "fine")
    assert as_json.returncode == 0, as_json.stderr
    assert [r["name"] for r in json.loads(as_json.stdout)["runs"]] == run_names(
        cell.list_runs("fine"))

    png = tmp_path / "fine-10.png"
    shown = cellctl(server, "run", "show", "fine-10", "--plot", str(png))
    assert shown.returncode == 0, shown.stderr
    out = shown.stdout
    for line in ("run            runs/fine-10\n", "executed       paths/fine\n",
                 f"  rms          {e.rms_mm:.4f} mm\n", f"  max          {e.max_mm:.4f} mm\n",
                 f"wrote {png}  (tracking error along the path, {e.sample_count} samples)\n"):
        assert line in out, (line, out)
    assert "samples        " not in out, out  # the series only with --samples
    data = png.read_bytes()
    assert data[:8] == PNG_SIGNATURE and png_size(data) == CELLCTL_PNG_SIZE

    with_samples = cellctl(server, "run", "show", "runs/fine-10", "--samples")
    assert with_samples.returncode == 0, with_samples.stderr
    assert f"samples        {e.sample_count}\n" in with_samples.stdout, with_samples.stdout
    rows = re.findall(r"^ +(-?\d+\.\d{3}) +(\d+\.\d{4}) +-?\d+\.\d{3} +\d+$",
                      with_samples.stdout, re.M)
    assert [float(s) for s, _ in rows] == [float(f"{x.s_mm:.3f}") for x in executed.run.samples]
    shown_json = cellctl(server, "--json", "run", "show", "fine-10", "--samples")
    assert shown_json.returncode == 0, shown_json.stderr
    got = json.loads(shown_json.stdout)["run"]
    assert got["name"] == "runs/fine-10" and len(got["samples"]) == e.sample_count
    plain_json = cellctl(server, "--json", "run", "show", "fine-10")
    assert plain_json.returncode == 0, plain_json.stderr
    plain = json.loads(plain_json.stdout)["run"]
    assert plain["name"] == "runs/fine-10" and plain.get("samples", []) == []

    missing = cellctl(server, "run", "show", "no-such-run")
    assert missing.returncode == 1, missing.stdout
    assert missing.stderr.startswith("cellctl: NOT_FOUND: "), missing.stderr
    malformed = cellctl(server, "run", "show", "runs/Bad")
    assert malformed.returncode == 1, malformed.stdout
    assert "(reason INVALID_RESOURCE_NAME, field name)" in malformed.stderr, malformed.stderr


def test_cellctl_run_refusals(executed: Executed, taught: Taught, cell: CellClient) -> None:
    server = taught.server
    count = len(cell.list_runs())
    # Bad usage (2): words of the enums, --no-wait without a lease that outlives cellctl's.
    for usage in (("run", "execute", "fine", "--mode", "sideways"),
                  ("run", "execute", "fine", "--tool", "laser"),
                  ("run", "execute", "fine", "--speed", "fast"),
                  ("run", "execute", "fine", "--no-wait"),
                  ("run", "execute"),
                  ("run",)):
        run = cellctl(server, *usage)
        assert run.returncode == 2, (usage, run.stdout, run.stderr)
    assert "--mode" in cellctl(server, "run", "execute", "fine", "--mode", "x").stderr
    # The server's refusals (1), naming the field.
    bad = cellctl(server, "run", "execute", "paths/Bad Name")
    assert bad.returncode == 1, bad.stdout
    assert "cellctl: INVALID_ARGUMENT: " in bad.stderr, bad.stderr
    assert "(reason INVALID_RESOURCE_NAME, field path)" in bad.stderr, bad.stderr
    fast = cellctl(server, "run", "execute", "fine", "--speed", "1000")
    assert fast.returncode == 1, fast.stdout
    assert "field speed_mm_per_s)" in fast.stderr, fast.stderr
    unknown = cellctl(server, "run", "execute", "no-such-path")
    assert unknown.returncode == 1 and unknown.stderr.startswith("cellctl: NOT_FOUND: "), unknown
    unleased = cellctl(server, "--lease-id", "not-a-lease", "run", "execute", "fine")
    assert unleased.returncode == 1, unleased.stdout
    assert unleased.stderr.startswith("cellctl: FAILED_PRECONDITION: "), unleased.stderr
    assert len(cell.list_runs()) == count
    # Nothing runs: nothing to watch.
    idle = cellctl(server, "run", "watch")
    assert idle.returncode == 1, idle.stdout
    assert idle.stderr.startswith("cellctl: NOT_FOUND: "), idle.stderr
