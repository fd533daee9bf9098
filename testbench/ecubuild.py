"""The ECU variant of a controller FMU: the same model behind a CAN codec, on the bus as an
FMI-LS-BUS network FMU.

``build_ecu(spec, joints, dbc)`` builds, from a model folder (``fmus/<model>`` or anywhere) and a
DBC, an FMI 3 co-simulation FMU with event mode whose terminal ``CanChannel`` speaks FMI-LS-BUS CAN
(docs/LS-BUS.md):

- each input a DBC signal carries (named as the bench's network names it: ``q_1`` for the
  input ``q[1]``, ``t_target`` for ``t_target``) becomes a local the FMU writes itself from the
  frames it receives in ``Rx_Data``, checked as the bench's receivers check them (checksum,
  repeated counter, range; a rejected frame leaves the last good values);
- each output a DBC signal carries goes out in ``Tx_Data`` as the frames that carry it, with
  their end-to-end counter and checksum, right after initialization and then every cycle of the
  DBC (the first sent frame's cycle time: every frame is sent at each tick);
- its other inputs keep their start values; its outputs stay outputs (logged as the signal-level
  FMU's), with ``ecu_rx_frames``, ``ecu_rx_rejected`` and ``ecu_tx_frames`` beside them.

The codec's layout is ``testbench.can.codec.FrameCodec``'s, written into the generated
``ecu_frames.h``; the C side is ``fmus/common/ecu.c`` (which includes the model's ``model.c`` with
its functions renamed) and ``ecu.h``.  The FMU is built into the cache under a folder named by the
DBC's digest, so two DBCs never share one.
"""

from __future__ import annotations

import hashlib
from dataclasses import replace
from pathlib import Path

from .can.codec import FrameCodec
from .can.config import load_dbc
from .errors import BadInput
from .fmubuild import (
    SOURCE_DIR,
    Layout,
    ModelSpec,
    TerminalSpec,
    VariableSpec,
    build_dir,
    build_spec,
    c_double_literal,
    model_identifier,
)

TERMINAL = "CanChannel"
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


def ecu_spec(spec: ModelSpec, joints: int, db) -> tuple[ModelSpec, dict[str, list], dict[str, list]]:
    """The ECU variant's model description, and the frames it reads and sends: frame name ->
    [(signal, input or output block, element)]."""
    layout = Layout(spec, joints)
    carried = _codecs(db)
    rx: dict[str, list] = {}
    tx: dict[str, list] = {}
    local = set()
    for s in layout.scalars:
        if s.dim is not None or s.block.type != "Float64":
            continue
        found = carried.get(_signal_name(s))
        if found is None:
            continue
        codec, signal = found
        if s.block.causality == "input":
            rx.setdefault(codec.name, []).append((signal, s.block.name, s.joint or 0))
            local.add(s.block.name)
        elif s.block.causality == "output":
            tx.setdefault(codec.name, []).append((signal, s.block.name, s.joint or 0))
    if not tx:
        raise BadInput(
            f"{spec.folder}: no output of {spec.name} has a signal in the DBC (as q[1] is q_1): its ECU variant "
            "would send nothing"
        )
    variables = [replace(v, causality="local") if v.name in local else v for v in spec.variables]
    bus = f"{TERMINAL}."
    variables += [
        VariableSpec(
            bus + "Rx_Data", "input", False, 0.0, type="Binary", max=BUFFER, clocks=bus + "Rx_Clock", mime=MIME
        ),
        VariableSpec(
            bus + "Tx_Data", "output", False, 0.0, type="Binary", max=BUFFER, clocks=bus + "Tx_Clock", mime=MIME
        ),
        VariableSpec(bus + "Rx_Clock", "input", False, 0.0, type="Clock", interval="triggered"),
        VariableSpec(bus + "Tx_Clock", "output", False, 0.0, type="Clock", interval="triggered"),
        VariableSpec("ecu_rx_frames", "output", False, 0.0, description="frames it read from the bus"),
        VariableSpec("ecu_rx_rejected", "output", False, 0.0, description="frames it read and rejected"),
        VariableSpec("ecu_tx_frames", "output", False, 0.0, description="frames it sent"),
    ]
    terminal = TerminalSpec(
        TERMINAL,
        "org.fmi-ls-bus.network-terminal",
        "org.fmi-ls-bus.transceiver",
        tuple(bus + m for m in ("Rx_Clock", "Rx_Data", "Tx_Clock", "Tx_Data")),
        "CAN bus terminal",
    )
    out = replace(
        spec,
        name=f"{spec.name}_ecu",
        description=f"{spec.description} (ECU variant: its frames over FMI-LS-BUS CAN)",
        variables=tuple(variables),
        event_mode=True,
        ecu=True,
        terminals=(terminal,),
    )
    return out, rx, tx


def _c(x) -> str:
    """A C initializer's value: a flag as 0 or 1, a double exactly, the rest as written."""
    if isinstance(x, bool):
        return str(int(x))
    return c_double_literal(x) if isinstance(x, float) else str(x)


def _row(*values) -> str:
    return "    {" + ", ".join(map(_c, values)) + "},"


def _frames_h(layout: Layout, db, rx: dict[str, list], tx: dict[str, list]) -> str:
    """ecu_frames.h: the frames' layouts for fmus/common/ecu.c."""
    lines = ["/* Generated by testbench.ecubuild from the DBC: do not edit. */", "#define MODEL_ECU_FRAMES 1"]
    frames = []
    for kind, table in (("RX", rx), ("TX", tx)):
        for k, (name, signals) in enumerate(
            sorted(table.items(), key=lambda kv: db.get_message_by_name(kv[0]).frame_id)
        ):
            codec = FrameCodec(db.get_message_by_name(name))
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
            frame += [crc, codec.crc_seed, (codec.cycle_time_ms or 0) / 1000.0, len(rows)]
            frame += [f"ECU_RX_{k}", 0] if kind == "RX" else [0, f"ECU_TX_{k}"]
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


def ecu_fmu_path(spec: ModelSpec, joints: int, dbc: Path) -> Path:
    digest = hashlib.sha256(Path(dbc).read_bytes()).hexdigest()[:12]
    where = hashlib.sha256(str(Path(spec.folder).resolve()).encode()).hexdigest()[:8]
    return build_dir() / "ecu" / f"{spec.name}-{where}-{digest}" / f"{model_identifier(spec.name + '_ecu', joints)}.fmu"


def build_ecu(spec: ModelSpec, joints: int, dbc: Path, force: bool = False) -> Path:
    """The ECU variant of the model at joints with the DBC's codec (built when its sources, the
    builder or the DBC change); BadInput when the DBC carries none of its outputs."""
    if joints not in spec.joints:
        raise BadInput(f"{spec.folder}: {spec.name} is built for {list(spec.joints)} joints, not {joints}")
    db = load_dbc(dbc)
    variant, rx, tx = ecu_spec(spec, joints, db)
    generated = {"ecu_frames.h": _frames_h(Layout(variant, joints), db, rx, tx)}
    return build_spec(
        variant,
        joints,
        3,
        ecu_fmu_path(spec, joints, dbc),
        force=force,
        generated=generated,
        model_source=SOURCE_DIR / "common" / "ecu.c",
    )
