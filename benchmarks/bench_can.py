"""The cost of the CAN network, side by side in one process (issue: virtual CAN, Speed).

Runs table1 (analytic PD, 4250 steps of 2 ms) as ``testbench run`` does it, interleaved:
  none      direct wiring (bus: none)
  lockstep  every signal as DBC frames on the lockstep python-can bus (the default)
  virtual   the same on python-can's own virtual bus
each without a log and with full logging (every topic, /can/frames included), and reports the
median us per step of the stepping alone, the ratios to ``none`` and the real-time factors.

Breakdown, per frame (medians of timeit repeats): the C codec of testbench/_speedups/ (encode
+ accept with E2E) and the compiled Python one, against cantools' encode_message/decode_message
(strict and not); a send and a drain on the lockstep bus against send and recv(0) on
python-can's virtual bus; and the formatting and writing of one /can/frames log message (C and
Python).  SecOC (testbench/can/secoc.py), side by side: a COMMAND_1 frame secured (24-bit
freshness value, 32-bit HMAC-SHA256, 16 bytes of CAN FD) against the same frame unsecured, in C
and in Python, per frame (encode, protect, accept: the trailer and the MAC made and checked), and
table1 over CAN FD with COMMAND_1 secured against without, per step.
The runs use the C hot paths when the extension is built, as ``testbench run`` does;
``TESTBENCH_PURE_PYTHON=1`` measures the Python twins.  Run:
    python benchmarks/bench_can.py [--repeats N] [--json]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import tempfile
import timeit
from functools import partial
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import can
import cantools

from testbench import scenario
from testbench.build import build_master
from testbench.can.codec import FrameCodec
from testbench.can.dbcgen import BENCH_DBC
from testbench.can.node import c_tx_frame
from testbench.execution import CounterEvents, run_info
from testbench.log.logger import McapLogger
from testbench.log.rows import quoted_json
from testbench.speedups import speedups

sys.path.insert(0, str(ROOT / "benchmarks"))
from bench_master import _Clock  # (times the stepping alone)

SCENARIO = ROOT / "scenarios" / "allen2011" / "table1.yaml"


def table1(bus: str, log_dir: str | None, overrides: tuple[str, ...] = ()) -> tuple[float, int]:
    """Seconds per step and frames logged, with the observers testbench run attaches."""
    loaded = scenario.load(SCENARIO, [f"bus={bus}", *overrides])
    master, monitor, controller = build_master(loaded)
    clock = _Clock()
    master.observers += [
        clock,
        monitor,
        CounterEvents(
            controller, {"replans": "replan", "unreachable": "unreachable"}, extra=("k", "gamma", "f", "u", "branch")
        ),
    ]
    logger = None
    if log_dir is not None:
        logger = McapLogger(
            os.path.join(log_dir, f"{bus}.mcap"), run_info(loaded, master), monitor, controller=controller
        )
        master.observers.append(logger)
    status = master.run(loaded.n_steps)
    assert status.ok, status.reason
    return clock.seconds / clock.steps, (logger.counts["/can/frames"] if logger else 0)


def _median_us(fn, number: int = 20000, repeats: int = 5) -> float:
    return statistics.median(timeit.repeat(fn, number=number, repeat=repeats)) / number * 1e6


def breakdown() -> dict:
    db = cantools.database.load_file(str(BENCH_DBC))
    m = db.get_message_by_name("SENSOR_1")
    codec = FrameCodec(m)
    enc = codec.compile_encoder({"q_1": 0, "v_1": 1})
    dec = codec.compile_decoder(["q_1", "v_1"])
    vals = [1.2345678, -0.4321]
    data, _ = enc(vals, 3)
    payload = bytes(data)
    signals = {"q_1": vals[0], "v_1": vals[1], "counter": 3, "checksum": data[7]}
    out = {}
    if speedups is not None:
        import numpy as np

        class Budget(speedups.BusBudget):
            pass

        dlc, counter, checksum, seed = codec.c_layout()
        c_enc = c_tx_frame(codec, {"q_1": 0, "v_1": 1}, Budget(), "can0", 135)
        c_rx = speedups.RxFrame(dlc, codec.c_rx_signals(["q_1", "v_1"], [0, 1]), counter, checksum, seed, np.zeros(2))
        out["c_codec_encode_accept_us"] = _median_us(lambda: c_rx.accept(c_enc.encode(vals, 3)[0]))
    out.update(
        {
            "codec_encode_decode_us": _median_us(lambda: dec(enc(vals, 3)[0])),
            "cantools_strict_us": _median_us(
                lambda: db.decode_message(m.frame_id, db.encode_message(m.frame_id, signals)), number=5000
            ),
            "cantools_not_strict_us": _median_us(
                lambda: db.decode_message(
                    m.frame_id, db.encode_message(m.frame_id, signals, strict=False), decode_choices=False
                ),
                number=5000,
            ),
        }
    )
    msg = can.Message(arbitration_id=m.frame_id, data=payload, is_extended_id=False, timestamp=1.0)
    for interface in ("lockstep", "virtual"):
        kwargs = {"preserve_timestamps": True} if interface == "virtual" else {}
        a = can.Bus(interface=interface, channel=f"bench-{interface}", **kwargs)
        b = can.Bus(interface=interface, channel=f"bench-{interface}", **kwargs)
        if interface == "lockstep":

            def once(a=a, b=b):
                a.send(msg)
                b.drain()
        else:

            def once(a=a, b=b):
                a.send(msg)
                b.recv(0)

        out[f"{interface}_send_receive_us"] = _median_us(once)
        a.shutdown()
        b.shutdown()
    # one /can/frames message: what McapLogger does per frame (template, time, hex, write)
    import io

    from testbench.log.writer import McapWriter

    w = McapWriter(io.BytesIO())
    w.start()
    cid = w.register_channel("/can/frames", "json", w.register_schema("f", "jsonschema", b"{}"))
    template = b'{"t":%s,"bus":"can0","id":272,"dlc":8,"data":"%s","sender":"plant"}'
    from binascii import hexlify

    out["frame_log_us"] = _median_us(
        lambda: w.add_messages(cid, [(1_000_000, template % (b"0.001000000", hexlify(payload)))])
    )
    if speedups is not None:  # 50 frames a batch, as the logger takes them
        batch = [(msg, "can0", "plant")] * 50
        quoted = {}
        out["c_frame_log_us"] = (
            _median_us(lambda: w.add_messages(cid, speedups.format_frames(batch, quoted, quoted_json)), number=400) / 50
        )
    return out


def _unsecured(payload, counter: int):
    return payload


def _frame(encode, protect, accept, counters) -> None:
    """One frame encoded, secured (or not) and accepted, with the next counter."""
    k = next(counters)
    assert accept(protect(encode([12.5], k)[0], k)) == 0


def secoc_breakdown() -> dict:
    """Per frame, median us: COMMAND_1 encoded, secured and accepted, against unsecured (C, Python)."""
    import itertools

    import numpy as np

    from testbench.can.codec import ReceiverState
    from testbench.can.secoc import SecocConfig

    db = cantools.database.load_file(str(BENCH_DBC))
    m = db.get_message_by_name("COMMAND_1")
    plain, secured = FrameCodec(m), FrameCodec(m)
    secured.secure(SecocConfig(bytes(range(32)), Path("bench.key"), ("COMMAND_1",), trip=1), True)
    out: dict[str, float] = {}
    for name, codec in (("unsecured", plain), ("secured", secured)):
        enc = codec.compile_encoder({"tau_1": 0})
        acc = codec.compile_receiver(["tau_1"], [0], np.zeros(1), ReceiverState())
        protect = codec.secured.protect if codec.secured is not None else _unsecured
        out[f"python_{name}_us"] = _median_us(partial(_frame, enc, protect, acc, itertools.count()))
        if speedups is None:
            continue
        dlc, counter, checksum, seed = codec.c_layout()
        tx = c_tx_frame(codec, {"tau_1": 0}, speedups.BusBudget(), "can0", 135.0)
        rx = speedups.RxFrame(
            dlc, codec.c_rx_signals(["tau_1"], [0]), counter, checksum, seed, np.zeros(1), codec.c_secoc()
        )
        c_protect = tx.protect if codec.secured is not None else _unsecured
        out[f"c_{name}_us"] = _median_us(partial(_frame, tx.encode, c_protect, rx.accept, itertools.count()))
        assert rx.lost == 0 and (rx.fv_last > 0 or codec.secured is None)  # (every frame accepted)
    for lang in ("python", "c"):
        if f"{lang}_secured_us" in out:
            out[f"{lang}_secoc_cost_us"] = out[f"{lang}_secured_us"] - out[f"{lang}_unsecured_us"]
    return out


def secoc_runs(repeats: int, tmp: str) -> dict:
    """table1 over CAN FD, no log, COMMAND_1 secured against not, interleaved: median us a step."""
    key = Path(tmp) / "bench.key"
    key.write_text(bytes(range(32)).hex())
    fd = ("can.data_bitrate=4000000",)
    cases = {"fd": fd, "fd_secoc": (*fd, f"can.secoc={{key: {key}, messages: [COMMAND_1], trip: 1}}")}
    times: dict[str, list[float]] = {k: [] for k in cases}
    for _ in range(repeats):
        for k, overrides in cases.items():
            times[k].append(table1("lockstep", None, overrides)[0])
    return {k: statistics.median(v) * 1e6 for k, v in times.items()}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    cases = [(bus, log) for log in (False, True) for bus in ("none", "lockstep", "virtual")]
    times = {c: [] for c in cases}
    frames = 0
    with tempfile.TemporaryDirectory() as tmp:
        table1("lockstep", None)  # warm up: FMU build, imports
        for _ in range(args.repeats):
            for bus, log in cases:
                sec, n = table1(bus, tmp if log else None)
                times[(bus, log)].append(sec)
                frames = max(frames, n)
    med = {f"{bus}{'_log' if log else ''}": statistics.median(v) * 1e6 for (bus, log), v in times.items()}
    dt = 0.002
    out = {
        "median_us_per_step": med,
        "ratio_to_none": {k: med[k] / med["none" + ("_log" if k.endswith("_log") else "")] for k in med},
        "real_time_factor": {k: dt / (v * 1e-6) for k, v in med.items()},
        "frames_per_step": frames / 4250,
        "per_frame": breakdown(),
        "secoc_per_frame": secoc_breakdown(),
        "secoc_us_per_step": secoc_runs(args.repeats, tempfile.gettempdir()),
        "c_hot_paths": speedups is not None,
        "repeats": args.repeats,
    }
    if args.json:
        print(json.dumps(out))
        return 0
    print(
        f"table1, {args.repeats} interleaved repeats, {'C hot paths' if speedups else 'pure Python'}, "
        "median us per step (ratio to none; real-time factor):"
    )
    for k, v in med.items():
        print(f"  {k:<14} {v:8.1f}   ({out['ratio_to_none'][k]:.2f}x; {out['real_time_factor'][k]:.0f}x real time)")
    print(f"  frames per step: {out['frames_per_step']:.2f}")
    print("per frame, median us:")
    for k, v in out["per_frame"].items():
        print(f"  {k:<26} {v:6.2f}")
    print("SecOC, COMMAND_1 encoded (+ secured) and accepted, median us a frame:")
    for k, v in out["secoc_per_frame"].items():
        print(f"  {k:<26} {v:6.2f}")
    print("SecOC, table1 over CAN FD without a log, median us a step:")
    for k, v in out["secoc_us_per_step"].items():
        print(f"  {k:<26} {v:6.1f}")
    print(
        "  target lockstep_log / none_log <= 2.5: "
        f"{'met' if out['ratio_to_none']['lockstep_log'] <= 2.5 else 'NOT met'}"
    )
    rtf = out["real_time_factor"]["lockstep_log"]
    print(f"  target >= 200x real time with bus and full logging: {'met' if rtf >= 200 else 'NOT met'} ({rtf:.0f}x)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
