"""Whether a run uses the C hot paths of testbench/_speedups/.

``speedups`` is the extension module (built by ``pip install``), configured with the CRC table
and python-can's Message, or None: the extension is missing, or ``TESTBENCH_PURE_PYTHON=1`` asks
for the Python twins every C function has (the reference; tests/test_speedups.py checks that
both give the same logs).
"""

from __future__ import annotations

import os
from typing import TYPE_CHECKING, NamedTuple

if TYPE_CHECKING:
    # the type checker sees the extension's stub (_speedups.pyi); every use is behind a check
    # that it is not None, as at run time
    from . import _speedups as speedups
else:
    speedups = None
    if os.environ.get("TESTBENCH_PURE_PYTHON", "").lower() not in ("1", "true", "yes"):
        try:
            from . import _speedups as speedups
        except ImportError:  # a source tree that was never built: the Python twins run
            speedups = None
        else:
            import can

            from .can.e2e import CRC8_TABLE

            speedups.configure(CRC8_TABLE, can.Message)


def active() -> bool:
    return speedups is not None


class CPath(NamedTuple):
    """One C path of the extension: its name there, its Python twin ("module:qualname", the
    reference), and the tests that check the two give the same result ("file::test")."""

    name: str
    twin: str
    tests: tuple[str, ...]


_SPEEDUPS = "tests/test_speedups.py::"
_RUN = (
    _SPEEDUPS + "test_a_run_with_the_c_hot_paths_logs_what_the_python_twins_log",
    _SPEEDUPS + "test_a_system_run_with_the_c_hot_paths_logs_what_the_python_twins_log",
)

_STRETCHES = "tests/test_loops.py::test_stretches_of_steps_in_c_log_what_the_python_twin_logs"

# Every C path and its twin; tests/test_speedups.py fails for a C name not listed here, a twin
# that does not exist, or a listed test that is not there.  (Whole-run tests compare the logs of
# a run with the C paths and with the twins, byte for byte.)
REGISTRY: tuple[CPath, ...] = (
    CPath("configure", "testbench.speedups:speedups", ()),  # (set-up: the CRC table and can.Message, no path)
    CPath("make_message", "can:Message", (_SPEEDUPS + "test_a_c_made_message_is_an_ordinary_python_can_message",)),
    CPath("BusBudget", "testbench.can.budget:BitBudget", _RUN),
    CPath(
        "close_budgets",
        "testbench.can.budget:py_close_budgets",
        (_SPEEDUPS + "test_the_c_budget_closing_is_its_python_twin",),
    ),
    CPath(
        "TxFrame",
        "testbench.can.codec:FrameCodec.compile_encoder",
        (_SPEEDUPS + "test_the_c_encoder_gives_the_python_encoders_bytes",),
    ),
    CPath("TxNode", "testbench.can.node:CanNode.transmit", _RUN),
    CPath(
        "RxFrame",
        "testbench.can.codec:FrameCodec.compile_receiver",
        (_SPEEDUPS + "test_the_c_receiver_gives_the_python_receivers_codes_values_and_counts",),
    ),
    CPath("RxNode", "testbench.can.node:CanNode.receive", _RUN),
    CPath(
        "format_frames",
        "testbench.log.rows:py_format_frames",
        ("tests/test_rows.py::test_the_c_frame_formatter_writes_the_python_formatters_json",),
    ),
    CPath(
        "pack_frames",
        "testbench.log.child:py_pack_frames",
        ("tests/test_child.py::test_frames_go_down_as_records_and_come_back_as_they_were",),
    ),
    CPath(
        "unpack_frames",
        "testbench.log.child:py_unpack_frames",
        ("tests/test_child.py::test_frames_go_down_as_records_and_come_back_as_they_were",),
    ),
    CPath(
        "pack_messages",
        "testbench.log.writer:McapWriter.add_messages",
        ("tests/test_rows.py::test_the_c_packer_writes_the_python_writers_file_across_chunk_boundaries",),
    ),
    CPath(
        "snapshot",
        "testbench.log.logger:McapLogger._dump_per_step",
        ("tests/test_rows.py::test_json_rows_write_the_bytes_orjson_writes_a_message_at_a_time", *_RUN),
    ),
    CPath(
        "RowTemplate",
        "testbench.log.logger:McapLogger._dump_per_step",
        ("tests/test_rows.py::test_json_rows_write_the_bytes_orjson_writes_a_message_at_a_time",),
    ),
    CPath(
        "RowCells",
        "testbench.log.logger:McapLogger._dump_per_step",
        ("tests/test_rows.py::test_json_rows_write_the_bytes_orjson_writes_a_message_at_a_time",),
    ),
    CPath(
        "RowBatch",
        "testbench.log.logger:McapLogger._dump_per_step",
        ("tests/test_rows.py::test_json_rows_write_the_bytes_orjson_writes_a_message_at_a_time",),
    ),
    CPath(
        "parse_rows",
        "testbench.log.columns:py_read_rows",
        (
            "tests/test_rows.py::test_the_c_row_reader_reads_what_orjson_reads",
            _SPEEDUPS + "test_the_c_row_reader_reads_the_runs_logs_as_orjson_does",
        ),
    ),
    CPath(
        "UdpPort",
        "testbench.can.port:PyUdpPort",
        ("tests/test_port.py::test_the_c_port_and_its_python_twin_make_the_same_of_the_same_datagrams",),
    ),
    CPath(
        "PortSender",
        "testbench.can.port:PyUdpPort.sender",
        ("tests/test_port.py::test_a_local_send_loops_back_to_every_queue_but_its_own_and_counts_its_bits",),
    ),
    CPath(
        "sleep_until",
        "testbench.hil.pacing:Machine.sleep_until",
        ("tests/test_pacing.py::test_sleep_until_wakes_at_its_absolute_deadline_in_c_and_in_python",),
    ),
    CPath(
        "PaceClock",
        "testbench.hil.pacing:Pacer.wait",
        ("tests/test_pacing.py::test_the_c_clock_waits_and_measures_as_its_python_twin",),
    ),
    CPath(
        "SyncFrame",
        "testbench.hil.sync:SyncSender.sample",
        (
            "tests/test_sync.py::test_sync_in_c_is_its_python_twin",
            "tests/test_hil.py::test_the_plant_side_steps_in_stretches_and_its_sync_is_what_the_codec_reads",
            "tests/test_system_node.py::test_a_system_rehearses_through_the_c_cycle_and_through_its_python_twins",
        ),
    ),
    CPath(
        "SyncWait",
        "testbench.hil.system_node:StepOnSync.before_step",
        ("tests/test_system_node.py::test_a_system_rehearses_through_the_c_cycle_and_through_its_python_twins",),
    ),
    CPath(
        "NodeCycle",
        "testbench.hil.node:ControllerNode.run",
        ("tests/test_node.py::test_the_c_cycle_of_the_controller_node_sends_what_its_python_twin_sends",),
    ),
    CPath(
        "hmac_sha256",
        "hmac:new",
        (
            "tests/test_secoc.py::test_hmac_sha256_of_c_and_of_python_give_rfc_4231s_values",
            "tests/test_secoc.py::test_hmac_sha256_of_c_is_pythons_on_random_keys_and_messages_across_block_boundaries",
            "tests/test_secoc.py::test_the_c_and_python_codecs_secure_alike_and_reject_every_flipped_bit",
        ),
    ),
    CPath("decode_frames", "testbench.viz.topics:FoxgloveTopics._decode_py", _RUN),
    CPath(
        "FmiStepper",
        "testbench.components.fmu.stepper:FmiHotPath._step_python",
        ("tests/test_fmu_types.py::test_typed_ports_in_the_c_stepper_log_what_the_python_twin_logs", *_RUN),
    ),
    CPath("StepPlan", "testbench.loops:loop_python", (*_RUN, _STRETCHES)),
    # a hook's per-step part in a stretch; the twins: each hook's own per-step code (the log's
    # rows, the monitors' tests, the bus budgets), which the whole runs compare against
    CPath("StepTap", "testbench.log.rows:JsonRows.sample", (*_RUN, _STRETCHES)),
    CPath(
        "TrackingErrors",
        "testbench.metrics:TrackingMonitor.sample",
        (_SPEEDUPS + "test_the_c_tracking_errors_and_trajectory_are_their_python_twins",),
    ),
    CPath(
        "exp_square",
        "testbench.components.trajectory:ExpSquareTrajectory._set_python",
        (_SPEEDUPS + "test_the_c_tracking_errors_and_trajectory_are_their_python_twins",),
    ),
    CPath(
        "RateWatch",
        "testbench.monitors:PyRateWatch",
        (_SPEEDUPS + "test_rate_watch_in_c_is_its_python_twin_nan_and_zero_rates_included",),
    ),
    CPath("all_finite", "numpy:isfinite", (_SPEEDUPS + "test_the_c_finite_check_is_its_python_twin",)),
    CPath(
        "install_crash_message",
        "faulthandler:enable",
        ("tests/test_isolate.py::test_a_crash_in_this_process_says_so_in_one_line_and_leaves_a_readable_log",),
    ),
)
