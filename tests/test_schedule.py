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


MULTIRATE = ROOT / "scenarios" / "systems" / "table1_multirate.yaml"


def _frames_by_id(log) -> dict[int, list[int]]:
    import json

    from testbench.log.index import read_topics

    _, topics = read_topics(log, ["/can/frames"])
    out: dict[int, list[int]] = {}
    for t, data in topics["/can/frames"]:
        out.setdefault(json.loads(data)["id"], []).append(t)
    return out


@pytest.mark.parametrize(
    "bitrate, dt",
    [(100_000, 0.001), (125_000, 0.001), (250_000, 0.0005), (500_000, 0.0002), (1_000_000, 0.001)],
    ids=["100k-1ms", "125k-1ms", "250k-0.5ms", "500k-0.2ms", "1M-1ms"],
)
def test_a_frame_longer_than_a_steps_bits_is_sent_across_steps_as_the_analysis_says(built_fmus, tmp_path, bitrate, dt):
    """At 100 kbit/s a 1 ms step carries 100 bits and an 8-byte frame needs 135: it goes on the wire
    when the bus is idle and takes the next step's bits too, as a real bus sends it (it was never
    sent: 330 lost, 3,064 deferred, while the analysis said the bus needs 18 %).  Run and analysis
    agree: every frame of the 1 Mbit/s run is sent, each no later than the analysis's worst-case
    response time (plus the step it is sent on) after it is sent at 1 Mbit/s, the measured load is
    the analysis's, and a schedulable bus has no overload event."""
    sets = [f"dt={dt}", "components.0.period=0.01", "components.1.period=0.01", "duration=2.0"]
    sets += ["targets=[{t: 0.5, q: [0.0]}, {t: 1.25, q: [1.37], v: [0.35]}, {t: 2.0, q: [-1.18]}]", "expect={}"]
    args = [x for s in sets for x in ("--set", s)]
    fast = tmp_path / "fast.mcap"
    assert run_cli("run", MULTIRATE, *args, "--set", "can.bitrate=1000000", "-o", fast).returncode == 0
    log = tmp_path / "slow.mcap"
    r = run_cli("run", MULTIRATE, *args, "--set", f"can.bitrate={bitrate}", "-o", log, "--json")
    import json

    out = json.loads(r.stdout)
    assert r.returncode == 0 and out["verdict"] == "pass", out.get("checks")
    bus = out["can"]["summary"]["buses"]["can0"]
    (analysis,) = out["can"]["schedule"]
    assert analysis["schedulable"] and bus["overflow"] == 0
    assert out["event_counts"].get("bus_overload", 0) == 0
    assert abs(bus["mean_load"] - analysis["load"]) < 0.05 * analysis["load"], (bus, analysis["load"])
    sent, reference = _frames_by_id(log), _frames_by_id(fast)
    master, _, _ = build_master(scenario.load(MULTIRATE, [*sets, f"can.bitrate={bitrate}"]))
    (bus_schedule,) = master.transport.schedules
    response: dict[int, float] = {}  # frame ID -> the analysis's worst-case response, ns
    for f in bus_schedule.frames:
        response[f.frame_id] = max(response.get(f.frame_id, 0.0), f.response_s * 1e9)
    end = 2.0e9
    assert set(sent) == set(reference)
    for frame_id, times in sent.items():
        bound = response[frame_id] + dt * 1e9  # (its worst response, and the step it waits for)
        due = [t for t in reference[frame_id] if t <= end - bound]  # (not still queued when the run ends)
        assert len(due) <= len(times) <= len(reference[frame_id]), frame_id  # none lost
        delays = [a - b for a, b in zip(times, due, strict=False)]
        # (from the second period on: the start sends every node's initial frames at once as well,
        # a burst beyond the analysis's periodic releases)
        steady = [d for d, t in zip(delays, due, strict=False) if t >= 10_000_000]
        assert min(delays) >= 0 and max(steady) <= bound, (frame_id, max(steady), bound)
