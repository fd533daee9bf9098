"""What a sweep writes beside its logs: ``summary.csv`` (one row a run), ``summary.json`` (the rows
with every per-joint metric and check) and a JUnit XML report (one testcase a run) that GitLab,
Jenkins and GitHub read."""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path
from xml.etree import ElementTree as ET

from .runner import METRICS


def _cell(x):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return ""
    return json.dumps(x) if isinstance(x, (list, dict)) else x


def write_csv(rows: list[dict], path: Path) -> None:
    """id, scenario, every varied key (in first-seen order), verdict, status, the metrics, events, reason."""
    varied: list[str] = []
    for r in rows:
        for k in r["values"]:
            if k not in varied:
                varied.append(k)
    kinds = sorted({k for r in rows for k in r.get("event_counts", {}) if k != "can_summary"})
    head = [
        "id",
        "scenario",
        *varied,
        "verdict",
        "status",
        *METRICS,
        *(f"events.{k}" for k in kinds),
        "wall_s",
        "resume",
        "log",
        "reason",
    ]
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(head)
        for r in rows:
            w.writerow(
                [
                    r["id"],
                    r["scenario"],
                    *(_cell(r["values"].get(k)) for k in varied),
                    r["verdict"],
                    r["status"],
                    *(_cell(r.get(m)) for m in METRICS),
                    *(r.get("event_counts", {}).get(k, 0) for k in kinds),
                    _cell(round(r["wall_s"], 4) if r.get("wall_s") is not None else None),
                    r.get("resume", ""),
                    r["log"],
                    r.get("reason", ""),
                ]
            )


def _json_safe(x):
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, list):
        return [_json_safe(v) for v in x]
    return x


def verdict_counts(rows: list[dict]) -> dict[str, int]:
    """Runs by verdict: passed, failed, interrupted (cut short by a second signal), not_run."""
    by = {"pass": 0, "fail": 0, "interrupted": 0, "not run": 0}
    for r in rows:
        by[r["verdict"]] = by.get(r["verdict"], 0) + 1
    return {
        "runs": len(rows),
        "passed": by["pass"],
        "failed": by["fail"],
        "interrupted": by["interrupted"],
        "not_run": by["not run"],
    }


def write_json(rows: list[dict], path: Path, interrupted: str = "") -> None:
    """The counts, whether the campaign was stopped early (and why) and every row."""
    path.write_text(
        json.dumps(
            _json_safe(
                {**verdict_counts(rows), "complete": not interrupted, "stopped": interrupted or None, "rows": rows}
            ),
            indent=1,
        )
        + "\n"
    )


def write_junit(rows: list[dict], path: Path) -> None:
    """One testsuite a scenario file, one testcase a run: a failed verdict is a failure with the
    failed checks; a run that crashed, timed out or did not load is an error; a run a stopped
    campaign did not finish is skipped.  A case's time is the run's wall time (a timed-out run's:
    how long it ran; a resumed one's: what its log recorded)."""
    suites = ET.Element("testsuites", name="testbench sweep")
    by_file: dict[str, list[dict]] = {}
    for r in rows:
        by_file.setdefault(r["scenario"], []).append(r)
    total = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0, "time": 0.0}
    for scenario, runs in by_file.items():
        suite = ET.SubElement(suites, "testsuite", name=Path(scenario).stem, file=scenario)
        counts = {"tests": 0, "failures": 0, "errors": 0, "skipped": 0, "time": 0.0}
        for r in runs:
            # the varied values name the case (the expectations varied with them are not names)
            values = ", ".join(f"{k}={json.dumps(v)}" for k, v in r["values"].items() if not k.startswith("expect."))
            case = ET.SubElement(
                suite,
                "testcase",
                classname=Path(scenario).stem,
                name=r["id"] + (f" [{values}]" if values else ""),
                time=f"{r.get('wall_s') or 0:.3f}",
            )
            counts["tests"] += 1
            counts["time"] += r.get("wall_s") or 0.0
            if r["verdict"] in ("not run", "interrupted"):
                ET.SubElement(case, "skipped", message=f"{r['verdict']}: {r.get('reason', '')}")
                counts["skipped"] += 1
            elif r["verdict"] != "pass":
                message = "; ".join(r["failures"]) or r.get("reason") or "failed"
                if r["status"] in ("crashed", "timeout", "bad input", "error"):
                    el = ET.SubElement(case, "error", message=message, type=r["status"])
                    counts["errors"] += 1
                else:
                    el = ET.SubElement(case, "failure", message=message, type="verdict")
                    counts["failures"] += 1
                el.text = "\n".join(r["failures"]) + (f"\nrun {r['status']}: {r['reason']}" if r.get("reason") else "")
            ET.SubElement(case, "system-out").text = f"log: {r['log']}"
        for k, v in counts.items():
            suite.set(k, f"{v:.3f}" if k == "time" else str(v))
            total[k] += v
    for k, v in total.items():  # (junit-10.xsd allows no skipped count on testsuites: each suite has its own)
        if k != "skipped":
            suites.set(k, f"{v:.3f}" if k == "time" else str(v))
    ET.ElementTree(suites).write(path, encoding="utf-8", xml_declaration=True)
