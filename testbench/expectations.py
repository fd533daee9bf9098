"""What ``expect:`` takes (a scenario's block, or a file given to ``testbench verify --expect``): the
metrics with their units, the safety events, the end states; and the check that an expectation
is well formed (``validate_expectations``), which the scenario's loader runs when it loads and
verify when it reads.  The checks themselves are verify's (``evaluate``)."""

from __future__ import annotations

import difflib
import math

from .errors import BadInput, shown_value
from .metrics import TRACKING_METRICS

# safety reactions: a run with one of these fails its verdict unless expect: events names the kind
# (deadline_miss: a hil step that started more than half a period late; a scenario states its budget
# as expect: events: {deadline_miss: {max: N}})
# foreign_datagram: a step in which the udp bus dropped datagrams from an address not its peers'
SAFETY_EVENTS = (
    "watchdog",
    "bus_overload",
    "instability",
    "tracking_limit",
    "nonfinite",
    "deadline_miss",
    "foreign_datagram",
)
STATUSES = ("ok", "failed", "interrupted")
# every kind of /events message the bench writes (docs/reference/log.md); expect: events names these
EVENT_KINDS = (
    *SAFETY_EVENTS,
    "impulse",
    "replan",
    "unreachable",
    "fault",
    "can_error",
    "can_summary",
    "fmu_log",
    "controller_ready",
    "failure",
    "interrupted",
    "node_died",
    "sync_timeout",
    "terminate_failed",
    "watchdog_cleared",
)

METRICS = {
    "status": "",
    "max_tracking_error": "rad",
    "rms_tracking_error": "rad",
    "final_tracking_error": "rad",
    "settling_time": "s",
    "mean_q_error": "rad",
    "mean_v_error": "rad/s",
    "target_q_error": "rad",
    "target_v_error": "rad/s",
    "max_torque": "N m",  # applied: the controller's command plus the impulses
    "max_commanded_torque": "N m",  # what the controller commanded (an actuator limit)
    "mean_stiffness": "N m/rad",  # the controller's k output, averaged over the run (compliance)
    "events": "count",
    "can_frame_period": "s",
}


def bounds(where: str, spec) -> tuple[float | None, float | None]:
    if not isinstance(spec, dict) or not spec or set(spec) - {"max", "min"}:
        raise BadInput(f"{where}: expected bounds like {{max: 0.01}} or {{min: 0, max: 1}}, got {shown_value(spec)}")
    for k, v in spec.items():
        if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v):
            raise BadInput(f"{where}.{k}: expected a finite number, got {shown_value(v)}")
    return spec.get("min"), spec.get("max")


class ExpectationError(BadInput):
    """An expectation that is not well formed; ``key``: where, under expect: (e.g. ("events", "watchdgo"))."""

    def __init__(self, message: str, key: tuple = ()) -> None:
        super().__init__(message)
        self.key = key


def did_you_mean(word, known) -> str:
    close = difflib.get_close_matches(str(word), list(known), n=1)
    return f"did you mean {close[0]!r}? " if close else ""


def validate_expectations(expect: dict, source: str) -> dict:
    """The expectations, checked for known metrics, event kinds and well-formed bounds
    (ExpectationError otherwise).  A null bound is no bound: it is removed (in place), so that a
    file extending a base, or --set expect.max_torque=null, takes an inherited bound away."""
    if not isinstance(expect, dict):
        raise ExpectationError(f"{source}: expectations are a mapping of metric names to bounds")
    _drop_nulls(expect)
    for name, spec in expect.items():
        _known(name, METRICS, f"{source}: unknown metric {shown_value(name)}", "known", (name,))
        if name == "events":
            if not isinstance(spec, dict):
                raise ExpectationError(
                    f"{source}: events: expected event kinds mapped to bounds, e.g. {{instability: {{max: 0}}}}",
                    (name,),
                )
            _drop_nulls(spec)
            for kind, b in spec.items():
                _known(kind, EVENT_KINDS, f"{source}: events.{kind}: unknown event kind", "kinds", (name, kind))
                try:
                    lo, hi = bounds(f"{source}: events.{kind}", b)
                except BadInput as e:
                    raise ExpectationError(str(e), (name, kind)) from None
                for k, v in (("min", lo), ("max", hi)):
                    if v is not None and not (v >= 0 and float(v).is_integer()):
                        raise ExpectationError(
                            f"{source}: events.{kind}.{k}: a count: expected a whole number >= 0, got {shown_value(v)}",
                            (name, kind),
                        )
        elif name == "status":
            if spec not in STATUSES:
                raise ExpectationError(
                    f"{source}: status: expected one of {', '.join(STATUSES)}, got {shown_value(spec)}", (name,)
                )
        else:
            try:
                if name in TRACKING_METRICS:
                    joint_bounds(f"{source}: {name}", spec)
                elif name == "can_frame_period":
                    _frame_periods(source, spec)
                else:
                    bounds(f"{source}: {name}", spec)
            except BadInput as e:
                raise ExpectationError(str(e), (name,)) from None
    return expect


def _drop_nulls(spec: dict) -> None:
    for key in [k for k, v in spec.items() if v is None]:
        del spec[key]


def _known(key, known, unknown: str, listed: str, path: tuple) -> None:
    """ExpectationError unless key is one of known: `unknown` and the known names (as `listed`)."""
    if key not in known:
        raise ExpectationError(f"{unknown} ({did_you_mean(key, known)}{listed}: {', '.join(known)})", path)


def _frame_periods(source: str, spec) -> None:
    if not isinstance(spec, dict) or not spec:
        raise BadInput(f"{source}: can_frame_period: expected frame IDs mapped to {{period: s, tol: s}}")
    for frame, b in spec.items():
        frame_id(f"{source}: can_frame_period", frame)
        if (
            not isinstance(b, dict)
            or set(b) != {"period", "tol"}
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0 for v in b.values())
        ):
            raise BadInput(f"{source}: can_frame_period.{frame}: expected {{period: s, tol: s}}, got {shown_value(b)}")


def joint_bounds(where: str, spec) -> tuple:
    """Bounds whose min and max are each a number (every joint) or a list (one per joint, null: none)."""
    if not isinstance(spec, dict) or not spec or set(spec) - {"max", "min"}:
        raise BadInput(
            f"{where}: expected bounds like {{max: 0.01}} or {{max: [0.01, 0.02, 0.01]}}, got {shown_value(spec)}"
        )
    for k, v in spec.items():
        for x in v if isinstance(v, list) else [v]:
            if x is not None and (not isinstance(x, (int, float)) or isinstance(x, bool) or not math.isfinite(x)):
                raise BadInput(
                    f"{where}.{k}: expected a finite number or a list of them (one per joint), got {shown_value(v)}"
                )
    return spec.get("min"), spec.get("max")


def frame_id(where: str, frame) -> int:
    """A CAN frame ID given as an integer or a string like "0x101"."""
    try:
        return frame if isinstance(frame, int) and not isinstance(frame, bool) else int(str(frame), 0)
    except ValueError:
        raise BadInput(
            f'{where}: {shown_value(frame)} is not a frame ID (an integer or a string like "0x101")'
        ) from None
