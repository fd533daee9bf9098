"""The ECU variant of a controller FMU: the same model behind a CAN codec, on the bus as an
FMI-LS-BUS network FMU.

``build_ecu(spec, joints, dbc)`` builds, from a model folder (``fmus/<model>`` or anywhere) and a
DBC, an FMI 3 co-simulation FMU with event mode whose terminals speak FMI-LS-BUS CAN (docs/LS-BUS.md): one
for each bus (``can.buses``) its frames are on, ``CanChannel`` when they are on one, else named
after its bus:

- each input a DBC signal carries (named as the bench's network names it: ``q_1`` for the
  input ``q[1]``, ``t_target`` for ``t_target``) becomes a local the FMU writes itself from the
  frames it receives in ``Rx_Data``, checked as the bench's receivers check them (checksum,
  repeated counter, range; a rejected frame leaves the last good values);
- each output a DBC signal carries goes out in ``Tx_Data`` as the frames that carry it, with
  their end-to-end counter and checksum, right after initialization and then every cycle of the
  DBC (the first sent frame's cycle time: every frame is sent at each tick);
- its other inputs keep their start values; its outputs stay outputs (logged as the signal-level
  FMU's), with ``ecu_rx_frames``, ``ecu_rx_rejected`` and ``ecu_tx_frames`` beside them;
- ``extra/org.testbench/ecu-frames.json`` names the DBC frames it reads and sends, so that the bench
  sends it what it reads and no more.

The codec's layout is ``testbench.can.codec.FrameCodec``'s, written into the generated
``ecu_frames.h``; the C side is ``fmus/common/ecu.c`` (which includes the model's ``model.c`` with
its functions renamed) and ``ecu.h``.  The FMU is built into the cache under a folder named by the
DBC's digest, so two DBCs never share one.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
from dataclasses import replace
from pathlib import Path

from .can.codec import FrameCodec
from .can.config import load_dbc
from .can.secoc import SecocConfig
from .errors import BadInput
from .fmubuild import SOURCE_DIR, build_dir, build_spec
from .fmudescription import c_double_literal
from .fmuspec import Layout, ModelSpec, TerminalSpec, VariableSpec, model_identifier

TERMINAL = "CanChannel"
FRAMES_FILE = "org.testbench/ecu-frames.json"  # under the archive's extra/: the DBC frames it reads and sends
MIME = 'application/org.fmi-standard.fmi-ls-bus.can; version="1.0.0"'
BUFFER = 2048  # bytes of Rx_Data and Tx_Data


def _signal_name(s) -> str:
    """The DBC signal that carries a layout scalar, as the network names it (network.signal_for)."""
    return f"{s.block.name}_{s.joint + 1}" if s.joint is not None else s.block.name


def _codecs(db) -> dict[str, tuple[FrameCodec, str]]:
    """Signal name -> (the codec of the frame carrying it, the signal's name)."""
    out: dict[str, tuple[FrameCodec, str]] = {}
    for m in db.messages:
        codec = FrameCodec(m)
        for sig in codec.signals:
            out.setdefault(sig.name, (codec, sig.name))
    return out


def bus_of_frames(db, buses: dict[str, list[str]] | None) -> dict[str, str]:
    """Each DBC frame's bus, as the network assigns them (can.buses: bus -> frame-name globs, the
    first bus whose globs match); one bus, can0, when none are given."""
    buses = buses or {"can0": ["*"]}
    out = {}
    for m in db.messages:
        for name, patterns in buses.items():
            if any(fnmatch.fnmatchcase(m.name, p) for p in patterns):
                out[m.name] = name
                break
    return out


def terminal_names(used: list[str]) -> dict[str, str]:
    """The terminal for each bus the variant's frames are on: CanChannel when they are on one bus,
    else the bus's own name (a terminal a bus)."""
    return dict.fromkeys(used, TERMINAL) if len(used) == 1 else {b: b for b in used}


def secured_frames(db, secoc: SecocConfig | None, names) -> set[str]:
    """The frames among names that can.secoc secures."""
    if secoc is None:
        return set()
    return {n for n in names if any(fnmatch.fnmatchcase(n, p) for p in secoc.messages)}


def ecu_spec(
    spec: ModelSpec, joints: int, db, buses: dict[str, list[str]] | None = None, secoc: SecocConfig | None = None
) -> tuple[ModelSpec, dict[str, list], dict[str, list], dict[str, str]]:
    """The ECU variant's model description; the frames it reads and sends (frame name -> [(signal,
    input or output block, element)]); each of those frames' terminal.  With secured frames
    (can.secoc), parameters secoc_key (Binary) and secoc_trip, which the bench sets from the
    scenario's key and the run's trip counter, and the counts of frames failing MAC and freshness."""
    layout = Layout(spec, joints)
    carried = _codecs(db)
    on_bus = bus_of_frames(db, buses)
    rx: dict[str, list] = {}
    tx: dict[str, list] = {}
    local = set()
    for s in layout.scalars:
        if s.dim is not None or s.block.type != "Float64":
            continue
        found = carried.get(_signal_name(s))
        if found is None or found[0].name not in on_bus:
            continue  # (a frame on no bus reaches nobody: as if the DBC had not the signal)
        codec, signal = found
        if s.block.causality == "input":
            rx.setdefault(codec.name, []).append((signal, s.block.name, s.joint or 0))
            local.add(s.block.name)
        elif s.block.causality == "output":
            tx.setdefault(codec.name, []).append((signal, s.block.name, s.joint or 0))
    if not tx:
        raise BadInput(
            f"{spec.folder}: no output of {spec.name} has a signal in the DBC on a bus (as q[1] is q_1): its ECU "
            "variant would send nothing"
        )
    used = sorted({on_bus[f] for f in (*rx, *tx)})
    names = terminal_names(used)
    variables = [replace(v, causality="local") if v.name in local else v for v in spec.variables]
    terminals = []
    for b in used:
        t = f"{names[b]}."
        variables += [
            VariableSpec(
                t + "Rx_Data", "input", False, 0.0, type="Binary", max=BUFFER, clocks=t + "Rx_Clock", mime=MIME
            ),
            VariableSpec(
                t + "Tx_Data", "output", False, 0.0, type="Binary", max=BUFFER, clocks=t + "Tx_Clock", mime=MIME
            ),
            VariableSpec(t + "Rx_Clock", "input", False, 0.0, type="Clock", interval="triggered"),
            VariableSpec(t + "Tx_Clock", "output", False, 0.0, type="Clock", interval="triggered"),
        ]
        terminals.append(
            TerminalSpec(
                names[b],
                "org.fmi-ls-bus.network-terminal",
                "org.fmi-ls-bus.transceiver",
                tuple(t + m for m in ("Rx_Clock", "Rx_Data", "Tx_Clock", "Tx_Data")),
                f"CAN bus terminal (the bench's bus {b})",
            )
        )
    variables += [
        VariableSpec("ecu_rx_frames", "output", False, 0.0, description="frames it read from the bus"),
        VariableSpec("ecu_rx_rejected", "output", False, 0.0, description="frames it read and rejected"),
        VariableSpec("ecu_tx_frames", "output", False, 0.0, description="frames it sent"),
    ]
    if secured_frames(db, secoc, [*rx, *tx]):
        variables += [
            VariableSpec(
                "secoc_key",
                "parameter",
                False,
                0.0,
                type="Binary",
                max=64,
                description="SecOC: the key (set by the bench)",
            ),
            VariableSpec(
                "secoc_trip", "parameter", False, 0.0, description="SecOC: the run's trip counter (the bench's)"
            ),
            VariableSpec("ecu_rx_mac", "output", False, 0.0, description="secured frames whose MAC failed"),
            VariableSpec("ecu_rx_freshness", "output", False, 0.0, description="secured frames that were not fresh"),
        ]
    out = replace(
        spec,
        name=f"{spec.name}_ecu",
        description=f"{spec.description} (ECU variant: its frames over FMI-LS-BUS CAN)",
        variables=tuple(variables),
        event_mode=True,
        ecu=True,
        terminals=tuple(terminals),
    )
    return out, rx, tx, {f: names[on_bus[f]] for f in (*rx, *tx)}


def _c(x) -> str:
    """A C initializer's value: a flag as 0 or 1, a double exactly, the rest as written."""
    if isinstance(x, bool):
        return str(int(x))
    return c_double_literal(x) if isinstance(x, float) else str(x)


def _row(*values) -> str:
    return "    {" + ", ".join(map(_c, values)) + "},"


def _frames_h(
    layout: Layout,
    db,
    rx: dict[str, list],
    tx: dict[str, list],
    terminal: dict[str, str],
    secoc: SecocConfig | None = None,
    can_fd: bool = False,
) -> str:
    """ecu_frames.h: the terminals' value references and the frames' layouts for fmus/common/ecu.c
    (a secured frame's wire length and the SecOC bit lengths; its key and trip are parameters)."""
    lines = ["/* Generated by testbench.ecubuild from the DBC: do not edit. */", "#define MODEL_ECU_FRAMES 1"]
    secured = secured_frames(db, secoc, [*rx, *tx])
    lines.append(f"#define ECU_SECOC {int(bool(secured))}")
    if secured and secoc is not None:
        lines += [
            f"#define ECU_SECOC_MAC_BITS {secoc.mac_bits}",
            f"#define ECU_SECOC_FRESHNESS_BITS {secoc.freshness_bits}",
            f"#define ECU_SECOC_TRIP_BITS {secoc.trip_bits}",
        ]
    order = [t.name for t in layout.spec.terminals]
    rows = [_row(*(layout.base[f"{t}.{m}"] for m in ("Rx_Data", "Rx_Clock", "Tx_Data", "Tx_Clock"))) for t in order]
    lines.append(f"#define ECU_N_TERMINALS {len(order)}")
    lines.append("static const EcuTerminal ECU_TERMINALS[ECU_N_TERMINALS] = {\n" + "\n".join(rows) + "\n};")
    frames = []
    for kind, table in (("RX", rx), ("TX", tx)):
        for k, (name, signals) in enumerate(
            sorted(table.items(), key=lambda kv: db.get_message_by_name(kv[0]).frame_id)
        ):
            codec = FrameCodec(db.get_message_by_name(name))
            if name in secured and secoc is not None:  # (the layout only: trip 1 stands for the run's)
                codec.secure(replace(secoc, trip=secoc.trip or 1), can_fd)
            if codec.dlc > 8:
                raise BadInput(f"frame {name}: {codec.dlc} bytes; the ECU variant's codec reads frames of up to 8")
            slot = {sig: layout.base[block] + j for sig, block, j in signals}
            rows = []
            if kind == "RX":
                for r in codec.c_rx_signals(list(slot), list(slot.values())):
                    rows.append(
                        _row(
                            r.dst,
                            r.shift,
                            r.length,
                            r.signed,
                            r.mode,
                            r.divisor,
                            r.scale,
                            r.offset,
                            r.ranged,
                            r.minimum,
                            r.maximum,
                            r.big_endian,
                        )
                    )
            else:
                for t in codec.c_tx_signals(slot):
                    rows.append(
                        _row(
                            t.src,
                            t.shift,
                            t.length,
                            t.signed,
                            t.scale,
                            t.offset,
                            f"{t.raw_min}LL",
                            f"{t.raw_max}LL",
                            t.big_endian,
                        )
                    )
            lines.append(f"static const Ecu{kind.title()}Signal ECU_{kind}_{k}[] = {{\n" + "\n".join(rows) + "\n};")
            c = codec.counter
            crc = codec.checksum_byte if codec.checksum_byte is not None else -1
            frame = [f"{codec.frame_id}u", codec.is_extended_id, codec.dlc, codec.is_fd]
            frame += [c.shift, c.length, c.big_endian] if c is not None else [0, 0, 0]
            frame += [crc, codec.crc_seed, (codec.cycle_time_ms or 0) / 1000.0, order.index(terminal[name]), len(rows)]
            frame += [f"ECU_RX_{k}", 0] if kind == "RX" else [0, f"ECU_TX_{k}"]
            frame += [codec.wire_dlc, codec.secured is not None]
            frames.append((kind, _row(*frame)))
    for kind in ("RX", "TX"):
        rows = [f for k, f in frames if k == kind]
        lines.append(f"#define ECU_N_{kind} {len(rows)}")
        lines.append(
            f"static const EcuFrame ECU_{kind}[{max(1, len(rows))}] = {{\n" + ("\n".join(rows) or "    {0}") + "\n};"
        )
    cycles = {FrameCodec(db.get_message_by_name(n)).cycle_time_ms for n in tx}
    if len(cycles) > 1 or None in cycles or 0 in cycles:
        raise BadInput(
            f"the frames the ECU variant sends ({', '.join(sorted(tx))}) need one DBC cycle time, "
            f"not {sorted(map(str, cycles))}"
        )
    return "\n".join(lines) + "\n"


def _secoc_layout(secoc: SecocConfig | None, can_fd: bool) -> dict:
    """What of can.secoc the variant is built with (never the key nor the trip: parameters)."""
    if secoc is None:
        return {}
    bits = {"mac_bits": secoc.mac_bits, "freshness_bits": secoc.freshness_bits, "trip_bits": secoc.trip_bits}
    return {"secoc": {"messages": list(secoc.messages), **bits, "can_fd": can_fd}}


def ecu_fmu_path(
    spec: ModelSpec,
    joints: int,
    dbc: Path,
    buses: dict[str, list[str]] | None = None,
    secoc: SecocConfig | None = None,
    can_fd: bool = False,
) -> Path:
    layout = {**(buses or {}), **_secoc_layout(secoc, can_fd)}
    digest = hashlib.sha256(Path(dbc).read_bytes() + json.dumps(layout, sort_keys=True).encode()).hexdigest()[:12]
    where = hashlib.sha256(str(Path(spec.folder).resolve()).encode()).hexdigest()[:8]
    return build_dir() / "ecu" / f"{spec.name}-{where}-{digest}" / f"{model_identifier(spec.name + '_ecu', joints)}.fmu"


def build_ecu(
    spec: ModelSpec,
    joints: int,
    dbc: Path,
    buses: dict[str, list[str]] | None = None,
    force: bool = False,
    secoc: SecocConfig | None = None,
    can_fd: bool = False,
) -> Path:
    """The ECU variant of the model at joints with the DBC's codec, a terminal for each bus
    (can.buses) its frames are on, and the SecOC layout of can.secoc (can_fd: the bus runs CAN
    FD); built when its sources, the builder, the DBC, the buses or that layout change.
    BadInput when the DBC carries none of its outputs."""
    if joints not in spec.joints:
        raise BadInput(f"{spec.folder}: {spec.name} is built for {list(spec.joints)} joints, not {joints}")
    db = load_dbc(dbc)
    variant, rx, tx, terminal = ecu_spec(spec, joints, db, buses, secoc)
    generated = {"ecu_frames.h": _frames_h(Layout(variant, joints), db, rx, tx, terminal, secoc, can_fd)}
    # what it reads and sends, for the bench (the frames its bus must carry: testbench/can/network.py)
    frames = json.dumps({"reads": sorted(rx), "sends": sorted(tx)}, indent=1) + "\n"
    return build_spec(
        variant,
        joints,
        3,
        ecu_fmu_path(spec, joints, dbc, buses, secoc, can_fd),
        force=force,
        generated=generated,
        model_source=SOURCE_DIR / "common" / "ecu.c",
        extra={FRAMES_FILE: frames},
    )
