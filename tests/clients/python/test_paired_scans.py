"""Paired scans from Python against a real cell-server: ``SensorService.StreamScan`` during a
linear move, through latency spikes of the latch link, and the ``Scan`` operation.

The acceptance check mirrors tests/server/cell/test_paired_scans.cpp from the outside: 2,000
profiles at 200 Hz while the tool moves in a straight line at 20 mm/s, with latched poses held
back 1 s and then 3 s by ``SimService.InjectRobotFault(ROBOT_FAULT_LATENCY_SPIKE)``. Every profile
must come, in order, without a gap, paired with its own pose; and each latched pose must be what
the robot reported around that instant. ``StreamRobotState`` gives every controller cycle
(250 Hz); the simulated arm's latch interpolates the encoder joints linearly between the two
cycles around the profile's mid-exposure t (t in (t[k-1], t[k]]) and reports the nominal forward
kinematics of them. So the latched joints must equal that interpolation to rounding, and the
latched T_base_wrist the same interpolation of the reported flange poses to far better than the
0.1 mm between neighbouring profiles: a pose one profile off fails.

Environment: ``CELL_SERVER`` and ``PYTHONPATH`` as for test_cellclient.py (CTest sets both).
"""

from __future__ import annotations

import bisect
import math
import os
import time
from pathlib import Path
from typing import Dict, Iterator, List, Optional, Sequence, Tuple

import grpc
import pytest

from cellclient import CellClient, CellError, make_pose, unpack_response
from cellclient.testing import running_server, Recorder, ServerProcess, write_mock_cell_config
from cell.v1 import geometry_pb2, robot_service_pb2, sensor_service_pb2

#: Simulated seconds per wall second: the 30 s of cell time below take about 6 s.
REAL_TIME_FACTOR = 5.0
RATE_HZ = 200.0
PROFILES = 2000
SPEED_MM_PER_S = 20.0  # profiles 0.1 mm apart
CYCLE_NS = 4_000_000  # the mock cell's controller cycle
#: The tool T_wrist_tool for the sweep: any tool does for the pairing checks; this one keeps the
#: sweep below clear of the table and within reach.
SWEEP_TOOL = (0.0, 60.0, 40.0, 1.0, 0.0, 0.0, 0.0)
#: The laser pointing straight down, its x along base +y: R = [[0,1,0],[1,0,0],[0,0,-1]].
DOWN = (0.0, math.sqrt(0.5), math.sqrt(0.5), 0.0)
SWEEP_START = (400.0, -160.0, 105.0)
SWEEP_END = (400.0, 160.0, 105.0)
#: [deg] latched joints vs the interpolation of the reported cycles (rounding only).
JOINT_TOLERANCE_DEG = 1e-9
#: [mm] latched flange position vs the interpolation of the reported flange positions: the
#: latch interpolates joints, not poses, so the two differ by the curvature of the arm's
#: kinematics over one 0.08 mm cycle, about 1e-6 mm; neighbouring profiles are 0.1 mm apart.
POSITION_TOLERANCE_MM = 1e-4
#: Quaternion distance |q1 - q2| (about half the angle [rad]); the orientation hardly changes.
ORIENTATION_TOLERANCE = 1e-6


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ServerProcess]:
    work = tmp_path_factory.mktemp("paired-scans")
    # Few points per profile: the pairing does not depend on them, and Python parses less.
    config = write_mock_cell_config(
        work / "mock-cell.toml", REAL_TIME_FACTOR, "[scanner]\npoints_per_profile = 160\n")
    # A lease timeout of 1 s: this test checks pairing, not the deadman, and its Python
    # threads read 2,250 messages per wall second on a small machine.
    with running_server(work, ["--mock-cell-config", str(config), "--lease-timeout-ms", "1000"]) as process:
        yield process


@pytest.fixture
def cell(server: ServerProcess) -> Iterator[CellClient]:
    with CellClient(server.address, timeout_s=10.0) as client:
        yield client


def nanoseconds(duration: object) -> int:
    return duration.seconds * 1_000_000_000 + duration.nanos  # type: ignore[attr-defined]


def mid_exposure_ns(profile: "sensor_service_pb2.Profile") -> int:
    start = nanoseconds(profile.exposure_start_cell_time)
    end = nanoseconds(profile.exposure_end_cell_time)
    return start + (end - start) // 2  # as the driver: exposure_start + (end - start) / 2


def laser_pose(position: Sequence[float]) -> "geometry_pb2.Pose":
    return make_pose(*position, *DOWN)


def latest_sequence(cell: CellClient) -> int:
    try:
        return cell.get_latest_profile().profile.sequence
    except CellError as e:
        assert e.reason == "NO_PROFILE", e
        return 0


def wait_done(cell: CellClient, name: str, timeout_s: float = 120.0):
    op = cell.wait_operation(name, timeout_s=timeout_s)
    assert op.done, f"{name} not done after {timeout_s} s: {op}"
    return op


class CycleIndex:
    """The recorded controller cycles, searchable by cell time."""

    def __init__(self, states: Sequence["robot_service_pb2.RobotState"]) -> None:
        self.states = list(states)
        self.times = [nanoseconds(s.cell_time) for s in self.states]

    def around(self, t_ns: int) -> Optional[Tuple["robot_service_pb2.RobotState",
                                                  "robot_service_pb2.RobotState", float]]:
        """The cycles k-1 and k with t in (t[k-1], t[k]], and f = (t - t[k-1]) / cycle."""
        k = bisect.bisect_left(self.times, t_ns)
        if k == 0 or k == len(self.times):
            return None
        older, newer = self.states[k - 1], self.states[k]
        if newer.sequence != older.sequence + 1:
            return None
        return older, newer, (t_ns - self.times[k - 1]) / (self.times[k] - self.times[k - 1])


def lerp(a: Sequence[float], b: Sequence[float], f: float) -> List[float]:
    return [x + f * (y - x) for x, y in zip(a, b)]


def position(pose: "geometry_pb2.Pose") -> List[float]:
    return [pose.position.x_mm, pose.position.y_mm, pose.position.z_mm]


def quaternion(pose: "geometry_pb2.Pose") -> List[float]:
    q = pose.orientation
    return [q.w, q.x, q.y, q.z]


def quaternion_distance(a: Sequence[float], b: Sequence[float]) -> float:
    norm = math.sqrt(sum(x * x for x in b))
    b = [x / norm for x in b]
    return min(math.dist(a, b), math.dist(a, [-x for x in b]))


def test_stream_scan_pairs_every_profile_through_latency_spikes(cell: CellClient) -> None:
    wall_start = time.monotonic()
    with cell.lease("pytest-paired-scans") as lease:
        cell.set_tool(SWEEP_TOOL)
        wait_done(cell, cell.move_to(base_tool_pose=laser_pose(SWEEP_START),
                                     speed_fraction=0.5).name)
        before = latest_sequence(cell)

        # Every controller cycle, and every paired profile from now on; with each sample the
        # newest cycle's time then, to see how late the poses came.
        states = Recorder(cell.stream_robot_state())
        arrival_cell_ns: Dict[int, int] = {}

        def note_arrival(sample: "sensor_service_pb2.StreamScanResponse") -> None:
            if states.items:
                arrival_cell_ns[sample.profile.sequence] = nanoseconds(
                    states.items[-1].state.cell_time)

        scans = Recorder(cell.stream_scan(max_messages=PROFILES), on_item=note_arrival)
        time.sleep(0.5)  # the server opens the scan reader when the call arrives
        move = cell.move_to(base_tool_pose=laser_pose(SWEEP_END), linear=True,
                            speed_mm_per_s=SPEED_MM_PER_S)
        # Scan at cruise speed only, so that neighbouring profiles have clearly different poses.
        assert states.wait_for(
            lambda items: bool(items)
            and items[-1].state.tcp_speed_mm_per_s > 0.98 * SPEED_MM_PER_S, timeout_s=30.0), \
            "the linear move never reached its cruise speed"
        cell.start_profile_scanner(RATE_HZ)
        scan_start_ns = nanoseconds(cell.get_sim_clock().cell_time)
        spikes: List[Tuple[int, int]] = []  # (latency_ms, injected at [ns])
        for latency_ms, after_s in ((1000, 2.0), (3000, 5.0)):
            while nanoseconds(cell.get_sim_clock().cell_time) < scan_start_ns + after_s * 1e9:
                time.sleep(0.005)
            cell.inject_robot_fault("LATENCY_SPIKE", latency_ms=latency_ms, window_ms=500)
            spikes.append((latency_ms, nanoseconds(cell.get_sim_clock().cell_time)))
        while latest_sequence(cell) < before + PROFILES:
            assert time.monotonic() - wall_start < 120, "the scanner did not reach 2000 profiles"
            time.sleep(0.005)
        cell.stop_profile_scanner()
        # The 3 s spike holds back every pose behind it too (the link is FIFO).
        assert scans.wait_for(lambda items: len(items) >= PROFILES, timeout_s=60.0), (
            f"{len(scans.items)} of {PROFILES} samples; stream error: {scans.error}")
        done = wait_done(cell, move.name)
        unpack_response(done, robot_service_pb2.MoveToResult)
        lease.check()
    received = scans.stop()
    scans.check()
    recorded = states.stop()
    assert states.error is None or (
        isinstance(states.error, CellError) and states.error.code == grpc.StatusCode.CANCELLED)

    # The robot states: every cycle, none dropped.
    cycles = [m.state for m in recorded]
    assert sum(m.dropped_cycles for m in recorded) == 0
    gaps = [(a.sequence, b.sequence) for a, b in zip(cycles, cycles[1:])
            if b.sequence != a.sequence + 1]
    assert gaps == [], f"robot state gaps: {gaps[:5]}"
    assert all(t1 - t0 == CYCLE_NS for t0, t1 in zip(
        (nanoseconds(c.cell_time) for c in cycles),
        (nanoseconds(c.cell_time) for c in cycles[1:])))

    # Every profile, in order, from the first the scanner exposed, each with its own pose.
    assert len(received) == PROFILES
    sequences = [s.profile.sequence for s in received]
    assert sequences == list(range(before + 1, before + 1 + PROFILES)), "order, gap or loss"
    missing = [s.profile.sequence for s in received if s.pose_missing]
    assert missing == [], f"{len(missing)} profiles without pose, first {missing[:5]}"
    index = CycleIndex(cycles)
    worst_joint = worst_position = worst_orientation = 0.0
    smallest_step_deg = smallest_step_mm = math.inf
    previous: Optional[Tuple[List[float], List[float]]] = None
    for sample in received:
        profile, pose = sample.profile, sample.latched_pose
        assert sample.HasField("latched_pose"), profile.sequence
        assert pose.sequence == profile.sequence
        t = mid_exposure_ns(profile)
        assert nanoseconds(pose.cell_time) == t, f"profile {profile.sequence}: latch time"
        around = index.around(t)
        assert around is not None, f"no recorded cycles around profile {profile.sequence}"
        older, newer, f = around
        joints = lerp(older.joint_positions_deg, newer.joint_positions_deg, f)
        flange = lerp(position(older.base_wrist_pose), position(newer.base_wrist_pose), f)
        turn = lerp(quaternion(older.base_wrist_pose), quaternion(newer.base_wrist_pose), f)
        assert len(pose.joint_positions_deg) == 6
        worst_joint = max(worst_joint, max(
            abs(a - b) for a, b in zip(pose.joint_positions_deg, joints)))
        worst_position = max(worst_position, math.dist(position(pose.base_wrist_pose), flange))
        worst_orientation = max(
            worst_orientation, quaternion_distance(quaternion(pose.base_wrist_pose), turn))
        if previous is not None:
            smallest_step_deg = min(smallest_step_deg, max(
                abs(a - b) for a, b in zip(joints, previous[0])))
            smallest_step_mm = min(smallest_step_mm, math.dist(flange, previous[1]))
        previous = (joints, flange)
    summary = (f"worst joint {worst_joint:.2e} deg, position {worst_position:.2e} mm, "
               f"orientation {worst_orientation:.2e}; smallest step between neighbours "
               f"{smallest_step_deg:.2e} deg, {smallest_step_mm:.4f} mm")
    assert worst_joint <= JOINT_TOLERANCE_DEG, summary
    assert worst_position <= POSITION_TOLERANCE_MM, summary
    assert worst_orientation <= ORIENTATION_TOLERANCE, summary
    # A pairing one profile off would be far outside the tolerances.
    assert smallest_step_deg > 1000 * JOINT_TOLERANCE_DEG, summary
    assert smallest_step_mm > 100 * POSITION_TOLERANCE_MM, summary

    # The spikes were felt: poses behind the 3 s one reached the client at least ~3 s late
    # (measured against the newest controller cycle the client had then, which lags a little).
    delays_s = {seq: (arrival_cell_ns[seq] - mid_exposure_ns(s.profile)) / 1e9
                for seq, s in zip(sequences, received) if seq in arrival_cell_ns}
    assert max(delays_s.values()) > 2.5, f"worst delay {max(delays_s.values()):.2f} s"
    # Poses latched within the 1 s spike's 500 ms window (it opened before `spikes[0]` was read).
    in_small_window = [d for seq, d in delays_s.items()
                       if 0 <= mid_exposure_ns(received[seq - before - 1].profile) - spikes[0][1]
                       < 0.3e9]
    assert in_small_window and max(in_small_window) > 0.8, "the 1 s spike was not felt"
    print(f"\n{PROFILES} profiles paired in order; {summary}; worst delay "
          f"{max(delays_s.values()):.2f} s; {len(cycles)} cycles recorded; "
          f"wall {time.monotonic() - wall_start:.1f} s")


def test_scan_operation_and_stream_scan_agree(cell: CellClient) -> None:
    with cell.lease("pytest-scan-op"):
        cell.set_tool(SWEEP_TOOL)
        wait_done(cell, cell.move_to(base_tool_pose=laser_pose((400.0, -40.0, 105.0)),
                                     speed_fraction=0.5).name)
        with cell.stream_scan() as stream:
            scans = Recorder(stream)
            time.sleep(0.5)
            op = cell.scan(laser_pose((400.0, 40.0, 105.0)), speed_mm_per_s=40.0, rate_hz=100.0)
            assert op.metadata.kind == "scan"
            assert set(op.metadata.held_devices) >= {"robot", "scanner"}
            result = unpack_response(wait_done(cell, op.name), sensor_service_pb2.ScanResult)
            assert scans.wait_for(
                lambda items: bool(items) and items[-1].profile.sequence >= result.last_sequence,
                timeout_s=30.0), f"the stream did not reach profile {result.last_sequence}"
        received = [s for s in scans.stop()
                    if result.first_sequence <= s.profile.sequence <= result.last_sequence]
    # 80 mm at 40 mm/s and 100 Hz: about 200 profiles, plus the ramps.
    assert result.profile_count >= 190, result
    assert result.last_sequence - result.first_sequence + 1 == result.profile_count
    assert result.unpaired_count == 0 and result.dropped_count == 0, result
    assert [s.profile.sequence for s in received] == list(
        range(result.first_sequence, result.last_sequence + 1))
    assert not any(s.pose_missing for s in received)
    assert all(s.latched_pose.sequence == s.profile.sequence for s in received)
    ys = [s.latched_pose.base_wrist_pose.position.y_mm for s in received]
    assert ys == sorted(ys), "the flange did not move monotonically along +y"


def test_scan_needs_the_lease(cell: CellClient) -> None:
    with pytest.raises(CellError) as caught:
        cell.scan(laser_pose((400.0, 0.0, 105.0)))
    assert (caught.value.code, caught.value.reason) == (
        grpc.StatusCode.FAILED_PRECONDITION, "LEASE_REQUIRED")
