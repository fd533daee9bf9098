"""Writes the bench DBC (``bench.dbc`` beside this file): the frames plant and controllers exchange.

Per joint j = 1..6 (frame IDs: lower wins arbitration, so commands go first):

====================  ======  ==========  ====================================================
frame                 ID      sender      signals (Intel byte order, scaled integers)
====================  ======  ==========  ====================================================
``COMMAND_j``         0x100+  CONTROLLER  ``tau_j`` int32, 1 mN m (+-2.1e6 N m)
``SENSOR_j``          0x110+  PLANT       ``q_j`` int24, 1 urad (+-8.39 rad); ``v_j`` int24,
                                          10 urad/s (+-83.9 rad/s)
``FEEDFORWARD_j``     0x120+  GRAVITY     ``tau_ff_j`` int32, 1 mN m
``INERTIA_j``         0x130+  PLANT       ``m_j`` uint32, 1e-6 kg m^2 (to 4295 kg m^2)
``TARGET_j``          0x140+  TARGETS     ``q_target_j`` int24, 1 urad; ``v_target_j`` int24,
                                          10 urad/s
``TARGET_TIME``       0x14F   TARGETS     ``t_target`` uint32, 1 us (to 4295 s)
``SYNC``              0x080   PLANT       ``t_sync`` uint32, 1 us: the simulated time of the
                                          sensor frames just sent (hardware in the loop only)
====================  ======  ==========  ====================================================

Every frame is 8 bytes and carries end-to-end protection: ``counter`` (4 bits at bit 48) and
``checksum`` (8 bits at bit 56, CRC-8/SAE-J1850 over the frame ID and bytes 0-6; see e2e.py).
Quantization (half a step) sits well below the errors of interest: 0.5 urad against the 1e-4 rad
the bus may cost table1, 5 urad/s, 0.5 mN m.

``SYNC`` (ID 0x80, as CANopen's SYNC) closes each cycle of a hardware-in-the-loop run: a
controller node steps on it, with the time it carries (bus timestamps are wall-clock).

Cycle times: sync, sensor, command and feed-forward frames every 2 ms (``Cyclic``: the 500 Hz of the
seed's dt); inertia and target frames when a value changes and at least every 100 ms
(``CyclicAndSpontaneous``).  Run ``python -m testbench.can.dbcgen`` to rewrite the file; a test
checks the file is what this writes.
"""

from __future__ import annotations

from pathlib import Path

JOINTS = 6
BENCH_DBC = Path(__file__).with_name("bench.dbc")

# name, base id, sender, receivers, cycle ms, send type, signals (name, start, length, signed, scale, unit)
_FRAMES = [
    ("COMMAND", 0x100, "CONTROLLER", "PLANT", 2, "Cyclic", [("tau", 0, 32, True, 0.001, "N m")]),
    (
        "SENSOR",
        0x110,
        "PLANT",
        "CONTROLLER",
        2,
        "Cyclic",
        [("q", 0, 24, True, 1e-06, "rad"), ("v", 24, 24, True, 1e-05, "rad/s")],
    ),
    ("FEEDFORWARD", 0x120, "GRAVITY", "CONTROLLER", 2, "Cyclic", [("tau_ff", 0, 32, True, 0.001, "N m")]),
    ("INERTIA", 0x130, "PLANT", "CONTROLLER", 100, "CyclicAndSpontaneous", [("m", 0, 32, False, 1e-06, "kg m^2")]),
    (
        "TARGET",
        0x140,
        "TARGETS",
        "CONTROLLER",
        100,
        "CyclicAndSpontaneous",
        [("q_target", 0, 24, True, 1e-06, "rad"), ("v_target", 24, 24, True, 1e-05, "rad/s")],
    ),
]
_SEND_TYPES = ["Cyclic", "CyclicAndSpontaneous", "Spontaneous"]
_COMMENTS = {
    "COMMAND": "joint torque command, N m",
    "SENSOR": "measured joint position and velocity",
    "FEEDFORWARD": "gravity feed-forward torque g(q), N m",
    "INERTIA": "diagonal of the joint-space inertia matrix M(q), armature included",
    "TARGET": "active target state of joint",
}


def _fmt(x: float) -> str:
    return f"{x:.12g}"


def _signal(name: str, start: int, length: int, signed: bool, scale: float, unit: str, receivers: str) -> str:
    if signed:
        lo, hi = -(1 << (length - 1)) * scale, ((1 << (length - 1)) - 1) * scale
    else:
        lo, hi = 0.0, ((1 << length) - 1) * scale
    sign = "-" if signed else "+"
    return f' SG_ {name} : {start}|{length}@1{sign} ({_fmt(scale)},0) [{_fmt(lo)}|{_fmt(hi)}] "{unit}" {receivers}'


def _e2e(receivers: str) -> list[str]:
    return [_signal("counter", 48, 4, False, 1, "", receivers), _signal("checksum", 56, 8, False, 1, "", receivers)]


def _head(version: str, nodes: str) -> list[str]:
    """A DBC's first lines: its version, the symbols it uses, its nodes."""
    return [
        f'VERSION "{version}"',
        "",
        "NS_ :",
        "    CM_",
        "    BA_DEF_",
        "    BA_",
        "",
        "BS_:",
        "",
        f"BU_: {nodes}",
        "",
    ]


def dbc_text(joints: int = JOINTS) -> str:
    frames, comments, attrs = [], [], []

    def frame(
        fid: int, name: str, sender: str, receivers: str, cycle: int, send: str, sigs: list[str], comment: str
    ) -> None:
        frames.append("\n".join([f"BO_ {fid} {name}: 8 {sender}", *sigs, *_e2e(receivers)]))
        comments.append(f'CM_ BO_ {fid} "{comment}";')
        attrs.append(f'BA_ "GenMsgCycleTime" BO_ {fid} {cycle};')
        attrs.append(f'BA_ "GenMsgSendType" BO_ {fid} {_SEND_TYPES.index(send)};')

    for name, base, sender, receivers, cycle, send, sigs in _FRAMES:
        for j in range(1, joints + 1):
            lines = [
                _signal(f"{s}_{j}", start, length, signed, scale, unit, receivers)
                for s, start, length, signed, scale, unit in sigs
            ]
            frame(base + j - 1, f"{name}_{j}", sender, receivers, cycle, send, lines, f"{_COMMENTS[name]} {j}")
    frame(
        0x080,
        "SYNC",
        "PLANT",
        "CONTROLLER",
        2,
        "Cyclic",
        [_signal("t_sync", 0, 32, False, 1e-06, "s", "CONTROLLER")],
        "end of a bus cycle: the simulated time of the sensor frames sent before it, s",
    )
    frame(
        0x14F,
        "TARGET_TIME",
        "TARGETS",
        "CONTROLLER",
        100,
        "CyclicAndSpontaneous",
        [_signal("t_target", 0, 32, False, 1e-06, "s", "CONTROLLER")],
        "time of the active target, s (absolute)",
    )
    send_enum = ",".join(f'"{s}"' for s in _SEND_TYPES)
    return "\n".join(
        [
            *_head("testbench bench 1", "CONTROLLER PLANT GRAVITY TARGETS"),
            "\n\n".join(frames),
            "",
            'CM_ "Robot-arm controller testbench: plant, controller, gravity feed-forward and target frames. '
            'Generated by python -m testbench.can.dbcgen.";',
            *comments,
            'BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;',
            f'BA_DEF_ BO_ "GenMsgSendType" ENUM {send_enum};',
            'BA_DEF_DEF_ "GenMsgCycleTime" 0;',
            'BA_DEF_DEF_ "GenMsgSendType" "Cyclic";',
            *attrs,
            "",
        ]
    )


DRIVES_DBC = Path(__file__).resolve().parents[2] / "scenarios" / "systems" / "puma560_drives.dbc"


def drives_dbc_text(joints: int = JOINTS) -> str:
    """The CAN FD network of scenarios/systems/puma560_drives.yaml: 1 Mbit/s arbitration, the data
    phase at can.data_bitrate, every frame every 1 ms (the controller's rate), E2E (counter and
    CRC-8 in the last two bytes).  The drive bus carries the controller's commands (one frame for
    the six drives), each drive's encoder and the arm's velocity; the aux bus the gravity
    feed-forward and the trajectory."""
    frames, comments, attrs = [], [], []

    def frame(
        fid: int, name: str, length: int, sender: str, receivers: str, sigs: list[str], comment: str, fd: bool = True
    ) -> None:
        e2e = [
            _signal("counter", 8 * (length - 2), 4, False, 1, "", receivers),
            _signal("checksum", 8 * (length - 1), 8, False, 1, "", receivers),
        ]
        frames.append("\n".join([f"BO_ {fid} {name}: {length} {sender}", *sigs, *e2e]))
        comments.append(f'CM_ BO_ {fid} "{comment}";')
        attrs.append(f'BA_ "GenMsgCycleTime" BO_ {fid} 1;')
        if fd:
            attrs.append(f'BA_ "VFrameFormat" BO_ {fid} 14;')  # StandardCAN_FD (with bit-rate switch)

    drives = ",".join(f"DRIVE{j}" for j in range(1, joints + 1))
    # the rehearsal's cycle (testbench rehearse: the plant side's SYNC, a classic frame as the bench's)
    frame(
        0x080,
        "SYNC",
        8,
        "ARM",
        f"CTRL,{drives}",
        [_signal("t_sync", 0, 32, False, 1e-06, "s", f"CTRL,{drives}")],
        "end of a bus cycle: the simulated time of the plant side's frames sent before it, s",
        fd=False,
    )
    frame(
        0x100,
        "DRIVE_COMMAND",
        32,
        "CTRL",
        drives,
        [_signal(f"tau_{j}", 32 * (j - 1), 32, True, 0.001, "N m", drives) for j in range(1, joints + 1)],
        "joint torque commands of the six drives, N m",
    )
    for j in range(1, joints + 1):
        frame(
            0x110 + j - 1,
            f"ENCODER_{j}",
            8,
            f"DRIVE{j}",
            "CTRL",
            [_signal(f"q_enc_{j}", 0, 32, True, 1e-07, "rad", "CTRL")],
            f"joint {j} position from its motor encoder",
        )
    frame(
        0x120,
        "ARM_VELOCITY",
        32,
        "ARM",
        "CTRL",
        [_signal(f"v_{j}", 32 * (j - 1), 32, True, 1e-06, "rad/s", "CTRL") for j in range(1, joints + 1)],
        "joint velocities (resolver / tachometer), rad/s",
    )
    frame(
        0x130,
        "FEEDFORWARD",
        32,
        "GRAVITY",
        "CTRL",
        [_signal(f"tau_ff_{j}", 32 * (j - 1), 32, True, 0.001, "N m", "CTRL") for j in range(1, joints + 1)],
        "gravity feed-forward torque g(q), N m",
    )
    frame(
        0x140,
        "TRAJECTORY",
        64,
        "TRAJECTORY",
        "CTRL",
        [_signal(f"q_target_{j}", 32 * (j - 1), 32, True, 1e-07, "rad", "CTRL") for j in range(1, joints + 1)]
        + [
            _signal(f"v_target_{j}", 32 * (joints + j - 1), 32, True, 1e-06, "rad/s", "CTRL")
            for j in range(1, joints + 1)
        ],
        "the desired trajectory's position and velocity",
    )
    vformats = (
        '"StandardCAN","ExtendedCAN","reserved","J1939PG","reserved","reserved","reserved","reserved",'
        '"reserved","reserved","reserved","reserved","reserved","reserved","StandardCAN_FD","ExtendedCAN_FD"'
    )
    return "\n".join(
        [
            *_head("testbench puma560 drives 1", f"CTRL ARM GRAVITY TRAJECTORY {drives.replace(',', ' ')}"),
            "\n\n".join(frames),
            "",
            'CM_ "PUMA 560 with six drives on CAN FD. Generated by python -m testbench.can.dbcgen.";',
            *comments,
            'BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;',
            f'BA_DEF_ BO_ "VFrameFormat" ENUM {vformats};',
            'BA_DEF_DEF_ "GenMsgCycleTime" 0;',
            'BA_DEF_DEF_ "VFrameFormat" "StandardCAN";',
            *attrs,
            "",
        ]
    )


if __name__ == "__main__":
    BENCH_DBC.write_text(dbc_text())
    print(f"wrote {BENCH_DBC}")
    DRIVES_DBC.write_text(drives_dbc_text())
    print(f"wrote {DRIVES_DBC}")
