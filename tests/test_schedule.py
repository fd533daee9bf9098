"""CAN schedulability when a scenario loads (testbench/can/schedule.py): frame lengths, the
response-time analysis of Davis, Burns, Bril and Lukkien (2007), and the scenarios it refuses."""

from __future__ import annotations

import pytest
from conftest import ROOT, TABLE1
from conftest import run_cli_here as run_cli  # (no process boundary under test in these calls)

from testbench import scenario
from testbench.build import build_master
from testbench.can import schedule
from testbench.can.schedule import Stream, analyse, frame_bits
from testbench.errors import BadInput

WEN = ROOT / "scenarios" / "wen1990"


def test_worst_case_frame_lengths():
    assert frame_bits(8) == 135 and frame_bits(8, extended=True) == 160
    assert frame_bits(0) == 47 + 8  # 34 + 13 bits and 8 stuff bits
    assert [frame_bits(n) for n in range(9)] == sorted(frame_bits(n) for n in range(9))


def test_response_times_by_hand():
    """Three 8-byte frames every 1 ms at 1 Mbit/s: the highest waits for one lower-priority frame
    already on the wire, the lowest for the two above it."""
    streams = [Stream(f"F{i}", 0x100 + i, False, 8, 1_000_000) for i in range(3)]
    s = analyse("can0", 1_000_000, streams)
    assert s.load == pytest.approx(3 * 135 / 1000)
    assert [round(f.response_s * 1e6, 6) for f in s.frames] == [270.0, 405.0, 405.0]
    assert not s.misses and not s.over_capacity


def test_the_case_the_original_analysis_got_wrong():
    """Davis et al. (2007), section 3: C = 1 (ms) each, T = 2.5, 3.5, 3.5.  The lowest-priority
    message's second instance in the busy period responds in 3.5, not the 3.0 of the first."""
    C, T = [1000, 1000, 1000], [2500.0, 3500.0, 3500.0]  # bit times: tau_bit = 1 ms / 1000
    assert schedule._response(2, [0, 1], 0, C, T) == 3500
    assert schedule._response(0, [], 1000, C, T) == 2000  # blocked by one lower frame, then itself


def test_over_capacity_and_over_deadline():
    over = analyse("can0", 1_000_000, [Stream(f"F{i}", i, False, 8, 1_000_000) for i in range(8)])
    assert over.load > 1 and over.over_capacity
    with pytest.raises(BadInput, match=r"bus can0 is over capacity: its frames need 108 % of 1000 kbit/s"):
        schedule.check([over], "x.yaml")
    # 7 frames: 94.5 % of the bus, but the lowest waits for all: 945 us of a 900 us deadline
    tight = analyse(
        "can0",
        1_000_000,
        [Stream(f"F{i}", i, False, 8, 1_000_000) for i in range(6)] + [Stream("LATE", 9, False, 8, 900_000)],
    )
    assert not tight.over_capacity and [f.name for f in tight.misses] == ["LATE"]
    with pytest.raises(BadInput, match=r"frame LATE \(0x9\) misses its deadline: worst-case response 0.945 ms"):
        schedule.check([tight], "x.yaml")


def test_six_joints_at_1_khz_on_one_bus_are_refused_with_what_would_fix_it(built_fmus):
    r = run_cli("run", WEN / "puma560_pid.yaml", "--set", "dt=0.001", "--set", "can.buses={can0: ['*']}")
    assert r.returncode == 2 and "Traceback" not in r.stderr
    (line,) = r.stderr.strip().splitlines()
    assert "puma560_pid.yaml: bus can0 is over capacity" in line and "%" in line
    assert "a second bus" in line and "can.bitrate" in line and "can.allow_overload" in line
    r = run_cli("run", WEN / "analytic_pd_targets.yaml", "--set", "dt=0.001")
    assert r.returncode == 2 and "bus can0 is over capacity: its frames need 102 %" in r.stderr


def test_the_shipped_buses_fit_and_a_study_of_overload_says_so(built_fmus, tmp_path):
    master, _, _ = build_master(scenario.load(WEN / "puma560_pid.yaml"))
    loads = {s.bus: s.load for s in master.transport.schedules}
    assert set(loads) == {"drive", "aux"} and max(loads.values()) < 0.9
    # allowed: it runs, and the overload it causes is then the verdict's business
    r = run_cli(
        "run",
        WEN / "puma560_pid.yaml",
        "-o",
        tmp_path / "o.mcap",
        "--set",
        "dt=0.001",
        "--set",
        "can.buses={can0: ['*']}",
        "--set",
        "can.allow_overload=true",
        "--set",
        "duration=0.2",
        "--set",
        "targets=[]",
    )
    assert r.returncode == 1, r.stderr
    assert "FAIL  no unplanned safety reaction" in r.stdout and "bus_overload" in r.stdout


def test_a_babble_fault_implies_a_study_of_overload(built_fmus, tmp_path):
    loaded = scenario.load(TABLE1, ["can.faults=[{kind: babble, t: 1.0, until: 1.1}]"])
    build_master(loaded)  # no BadInput: the babbler is meant to overload the bus


def test_the_text_report_shows_the_analysis_beside_the_measured_load(built_fmus, tmp_path):
    r = run_cli("run", TABLE1, "-o", tmp_path / "t.mcap")
    line = next(x for x in r.stdout.splitlines() if x.startswith("CAN can0:"))
    assert "8780 frames sent" in line and "analysis: needs 14 %" in line and "SENSOR_1 0.405 of 2.000 ms" in line
