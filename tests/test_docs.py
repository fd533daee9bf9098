"""The README and the guides tell the truth: every command of their shell blocks runs as written
and exits as its comment says (``# exit 1: ...``; 0 otherwise), every YAML block is a scenario
that runs and passes (a fragment, such as a sweep: block, is valid on top of Table I and its runs
derive; a block that starts ``# excerpt`` is a part of a larger file, shown only), and a Python
block is a pytest file that passes over the logs the commands wrote.  Each page runs alone, in its
own scratch folder (a guide's commands make the logs they read).

Synopses (``testbench run SCENARIO.yaml [-o LOG.mcap]``) are not commands.  The Quick start's
``pip install -e '.[test]' && ...`` lines are what CI and a fresh clone run: here only their
``testbench`` half runs (pytest inside pytest would recurse).  The commands run in order, in a
scratch folder that sees the checkout's scenarios/ and build/, so the logs one writes are there
for the next."""

from __future__ import annotations

import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import LOAD_EVENTS, ROOT, WEN1990_SWEEP, run_cli_here

README = ROOT / "README.md"
# the pages whose commands users copy: the README and the guides (docs/API.md's Python blocks are
# tests/test_api.py's; ANALYTIC_PD.md and WEN1990.md are studies, their commands benchmarks;
# CHECKS.md's commands are what .ci/run runs before the suite)
PAGES = [
    "README.md",
    "docs/SCENARIOS.md",
    "docs/CONTROLLERS.md",
    "docs/CAN.md",
    "docs/SYSTEMS.md",
    "docs/LS-BUS.md",
    "docs/CAMPAIGNS.md",
    "docs/HIL.md",
    "docs/FOXGLOVE.md",
    "docs/VERIFICATION.md",
    "docs/ROBUSTNESS.md",
    "docs/SPEED.md",
]


def blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of every fenced block."""
    return [(m.group(1), m.group(2)) for m in re.finditer(r"^```(\w*)\n(.*?)^```", text, re.S | re.M)]


def _split_comment(line: str) -> tuple[str, str]:
    """The command and its trailing comment (a # outside quotes, after white space)."""
    quote = None
    for i, ch in enumerate(line):
        if quote:
            quote = None if ch == quote else quote
        elif ch in "'\"":
            quote = ch
        elif ch == "#" and (i == 0 or line[i - 1].isspace()):
            return line[:i].rstrip(), line[i + 1 :].strip()
    return line.rstrip(), ""


def commands(body: str) -> list[tuple[str, str]]:
    """(command, comment) per command of a shell block: continuation lines joined."""
    out, pending, notes = [], "", []
    for raw in body.splitlines():
        cmd, note = _split_comment(raw)
        if note:
            notes.append(note)
        if cmd.endswith("\\"):
            pending += cmd[:-1] + " "
            continue
        cmd = (pending + cmd).strip()
        pending = ""
        if cmd:
            out.append((cmd, " ".join(notes)))
        notes = []
    return out


def is_synopsis(cmd: str) -> bool:
    """A usage line, not a command: optional parts in brackets, or a placeholder in capitals."""
    return (
        " [-" in cmd
        or (" [" in cmd and "..." in cmd)
        or re.search(r"\b(SCENARIO|LOG|FILE|DIR|FMU|SPEC|NAME|HOST|PORT|KEY|VALUE)\b", cmd) is not None
    )


def test_the_pages_have_what_this_test_reads():
    kinds = [k for page in PAGES for k, _ in blocks((ROOT / page).read_text())]
    assert kinds.count("sh") >= 12 and kinds.count("yaml") >= 4 and kinds.count("python") == 1
    assert len(README.read_text().splitlines()) <= 200  # (a newcomer's ten minutes)


def test_every_guide_is_run_here_or_said_why_not():
    guides = {p.name for p in (ROOT / "docs").glob("*.md")}
    assert guides - {Path(p).name for p in PAGES} == {"API.md", "ANALYTIC_PD.md", "WEN1990.md", "CHECKS.md"}


def scratch_folder(tmp_path_factory, name: str) -> Path:
    d = tmp_path_factory.mktemp(name)
    (d / "scenarios").symlink_to(ROOT / "scenarios")
    (d / "build").symlink_to(ROOT / "build")
    return d


# Commands the test runs shorter than the README writes them: the same campaign, fewer runs.  The
# Monte-Carlo study (1,500 runs of three controllers) would take over three minutes here; its full
# length is the campaign's own measurement (the figures the README quotes), not a check that the
# command runs as written: 4 draws of each controller are.
SHORTENED = {
    "testbench sweep scenarios/allen2011/impulses_mc.yaml": ["--set", "sweep.random.n=4"],
    # the two PUMA runs, 2.5 s each, judged on how they end and their safety reactions: both files'
    # runs at full length are judged by their expectations in tests/test_scenarios.py, and compare's
    # judging at full length by the Table I command above it
    "testbench compare scenarios/wen1990/base.yaml scenarios/wen1990/fig3_kp20_ki50.yaml": [
        "--set",
        "duration=2.5",
        "--only-status-and-safety",
    ],
}


# Commands a session fixture runs once, as the page writes them, for the slow tests that read what
# they wrote (tests/test_wen1990.py reads the sweep's logs): the page's test leaves them to
# test_the_shared_commands_run_as_their_pages_say, slow as they are (pytest -m slow; .ci/run).
SHARED = {WEN1990_SWEEP: "wen1990_sweep"}


# What a page's commands make beside the sources on purpose: `testbench new controller my_pd` is the
# user's new controller, their source to keep (as the README's my_first.yaml is theirs)
MADE_ON_PURPOSE = {"docs/CONTROLLERS.md": ("my_pd",)}


def _shortened(cmd: str, argv: list[str]) -> list[str]:
    for prefix, extra in SHORTENED.items():
        if cmd.startswith(prefix):
            return argv + extra
    return argv


# Commands whose process boundary is part of what they do run as subprocesses: real time and its
# node processes, a campaign's worker pool, the live server; pytest inside pytest.  The others run
# in this process through cli.main (the same exit code and output, without an interpreter start
# and the imports each).
OWN_PROCESS = ("rehearse", "hil", "node", "sweep")


def _run(argv: list[str], cwd: Path) -> subprocess.CompletedProcess:
    if argv[0] == "testbench" and argv[1] not in OWN_PROCESS and "--live" not in argv:
        return run_cli_here(*argv[1:], cwd=cwd)
    tool = {
        "testbench": [sys.executable, "-m", "testbench"],
        "pytest": [sys.executable, "-m", "pytest", "-p", "no:cacheprovider"],
    }
    return subprocess.run(tool[argv[0]] + argv[1:], capture_output=True, text=True, cwd=cwd, timeout=600)


ACCURACY = ("mean_q_error", "mean_v_error", "max_tracking_error", "target_q_error", "target_v_error")


def failed_on_the_machines_load(argv: list[str], r: subprocess.CompletedProcess) -> bool:
    """A real-time command (rehearse, hil) whose verdict failed only on what a loaded machine makes
    it count: deadline misses over their budget, and as unplanned safety reactions only deadline
    misses, watchdog trips (a stall past the watchdog's periods) and bus overloads (frames a stall
    piled up), and the scenario's accuracy bounds where deadlines were missed (a stall of tens of ms,
    the host's steal, perturbs the loop: tests/test_hil.py judges accuracy only where none was
    missed).  Any other failed check, or a run that did not end ok, is not the load's."""
    if argv[1] not in ("rehearse", "hil") or r.returncode != 1 or "\nstatus ok;" not in "\n" + r.stdout:
        return False
    failed = [line[len("FAIL  ") :] for line in r.stdout.splitlines() if line.startswith("FAIL  ")]
    missed = any("deadline_miss" in check for check in failed)
    for check in failed:
        if check.startswith("events: deadline_miss"):
            continue
        if missed and check.split(" ", 1)[0] in ACCURACY:
            continue
        unplanned = "no unplanned safety reaction"
        if not check.startswith(unplanned):
            return False
        counted = check[len(unplanned) :].split("(expected", 1)[0].strip()
        if not {part.rsplit(" x", 1)[0] for part in counted.split(", ")} <= set(LOAD_EVENTS):
            return False
    return bool(failed)


def _expected_exit(note: str) -> int:
    return int(m.group(1)) if (m := re.search(r"\bexit (\d+)\b", note)) else 0


@pytest.mark.parametrize("page", PAGES)
def test_every_command_and_block_of_a_page_runs_as_it_says(page, tmp_path_factory, built_fmus):
    scratch = scratch_folder(tmp_path_factory, Path(page).stem.lower())
    text = (ROOT / page).read_text()
    failures, ran, skipped = [], 0, []
    vcan = Path("/sys/class/net/vcan0").exists()
    for n, (lang, body) in enumerate(blocks(text)):
        if lang == "yaml" and body.startswith("# excerpt"):
            continue
        if lang == "yaml" and not re.search(r"^(controller|components):", body, re.M):
            # a fragment (a sweep: block, ...): valid on top of Table I, and its runs derive
            from testbench import scenario
            from testbench.campaign import expand
            from testbench.errors import BadInput

            path = scratch / f"readme_fragment_{n}.yaml"
            path.write_text(f"base: {ROOT / 'scenarios' / 'allen2011' / 'table1.yaml'}\n{body}")
            try:
                if scenario.load(path).spec.sweep is not None:
                    expand(path)
            except BadInput as e:
                failures.append(f"YAML fragment {n}: {e}")
            ran += 1
        elif lang == "yaml":
            path = scratch / f"readme_block_{n}.yaml"
            path.write_text(body)
            r = _run(["testbench", "run", path.name, "-o", f"runs/readme_block_{n}.mcap"], scratch)
            ran += 1
            if r.returncode != 0:
                failures.append(f"YAML block {n}: exit {r.returncode}\n{r.stdout[-800:]}{r.stderr}")
        elif lang == "python":
            (scratch / "test_my_runs.py").write_text(body)
        elif lang == "sh":
            for cmd, note in commands(body):
                if cmd.startswith("pip install") and "&&" in cmd:
                    cmd = cmd.split("&&", 1)[1].strip()  # the install is CI's and the fresh clone's
                    if cmd == "pytest":
                        continue
                if is_synopsis(cmd):
                    continue
                argv = shlex.split(cmd)
                if "socketcan:vcan0" in argv and not vcan:
                    skipped.append(cmd)  # this kernel has no vcan (tests/test_hil.py says the same)
                    continue
                want = _expected_exit(note)
                if cmd in SHARED:
                    continue  # (run and checked by test_the_shared_commands_run_as_their_pages_say)
                r = _run(_shortened(cmd, argv), scratch)
                ran += 1
                if want == 0 and failed_on_the_machines_load(argv, r):
                    # Wall-clock deadlines are this machine's load, not the code: as docs/HIL.md says,
                    # the verdict then fails on what the load made it count, and on nothing else.
                    print(f"{cmd}: failed on what this machine's load made it count")
                    continue
                if r.returncode != want:
                    failures.append(
                        f"{cmd}\n  exit {r.returncode}, the README says {want}\n{r.stdout[-800:]}{r.stderr}"
                    )
                elif want != 0 and "Traceback" in r.stderr:
                    failures.append(f"{cmd}\n  a traceback\n{r.stderr}")
    assert not failures, "\n\n".join(failures)
    assert all("vcan0" in c for c in skipped)
    # What the commands left where they ran (a user's checkout): their outputs under runs/ only, no
    # figures, keys or exports beside the sources.  (This test's own files: the blocks it saved.)
    ours = {"scenarios", "build", "runs", "test_my_runs.py", "__pycache__", *MADE_ON_PURPOSE.get(page, ())}
    left = sorted(p.name for p in scratch.iterdir() if p.name not in ours and not p.name.startswith("readme_"))
    assert not left, f"{page}'s commands left {left} beside the checkout's sources (expected: under runs/)"


@pytest.mark.parametrize("cmd", [pytest.param(c, marks=getattr(pytest.mark, f)) for c, f in SHARED.items()])
def test_the_shared_commands_run_as_their_pages_say(cmd, request):
    """A SHARED command as its page writes it, run once a session by its fixture (slow: the
    seed's experiments at full length): its exit code is the one its page's comment gives, and
    no later command of its page reads what it wrote (the page's test runs those without it)."""
    r, made = request.getfixturevalue(SHARED[cmd])
    found = 0
    for page in PAGES:
        for _, body in (b for b in blocks((ROOT / page).read_text()) if b[0] == "sh"):
            listed = commands(body)
            for k, (line, note) in enumerate(listed):
                if line == cmd:
                    found += 1
                    assert r.returncode == _expected_exit(note), (
                        f"{cmd}: exit {r.returncode}\n{r.stdout[-800:]}{r.stderr}"
                    )
                    output = shlex.split(cmd)[-1]
                    assert not any(output in later for later, _ in listed[k + 1 :]), f"{page} reads {output} after"
    assert found and made.exists()


def test_the_shortened_and_shared_commands_are_still_the_pages_own():
    lines = [line for page in PAGES for line in (ROOT / page).read_text().splitlines()]
    assert all(any(line.startswith(p) for line in lines) for p in SHORTENED)
    assert all(any(line == cmd for line in lines) for cmd in SHARED)


def test_every_decision_has_a_status_and_is_in_the_index():
    folder = ROOT / "docs" / "decisions"
    index = (folder / "README.md").read_text()
    files = sorted(folder.glob("[0-9][0-9][0-9][0-9]-*.md"))
    assert len(files) >= 30
    numbers = [f.name[:4] for f in files]
    assert numbers == [f"{i:04d}" for i in range(1, len(files) + 1)], "numbered 0001, 0002, ... without gaps"
    for f in files:
        text = f.read_text()
        assert text.startswith("# ") and re.search(r"^- Status: \S", text, re.M), f"{f.name}: a title and a status"
        assert f"({f.name})" in index, f"{f.name} is not in docs/decisions/README.md"
        for other in re.findall(r"\((\d{4}-[a-z0-9-]+\.md)\)", text):
            assert (folder / other).is_file(), f"{f.name} links to {other}, which is not there"


# The README's Table I: each row's label and the compare row it is (scenario name, controller)
TABLE_I_ROWS = {
    "analytic PD, unperturbed": ("allen2011-table1", "analytic_pd"),
    "analytic PD, five 5000 N m impulses": ("allen2011-impulses", "analytic_pd"),
    "Hermite-spline PD": ("allen2011-table1", "hermite_pd"),
    "analytic PD about a moving setpoint (ours), unperturbed": ("allen2011-table1", "analytic_pd_ramp"),
    "analytic PD about a moving setpoint (ours), five impulses": ("allen2011-impulses", "analytic_pd_ramp"),
}


def same_as_printed(quoted: str, printed: str) -> bool:
    """A figure the README quotes is the one the command printed, to the digits printed; the last of
    them may differ by one: the figures are means of floats that another machine's compiler or
    libm may round a last bit differently, which moves a printed digit only across a rounding
    boundary (never more than one unit of the last place)."""
    from decimal import Decimal

    places = len(printed.partition(".")[2])
    if len(quoted.partition(".")[2]) != places:
        return False
    return abs(Decimal(quoted) - Decimal(printed)) <= Decimal(1).scaleb(-places)


def test_the_readmes_table_i_is_what_its_quoted_command_prints(tmp_path_factory, built_fmus):
    """The README's Table I rows (the seed's analytic PD with and without its impulses, the Hermite
    PD, ours about a moving setpoint) are the output of the compare command it quotes beside them,
    run here as quoted: every figure as printed (see same_as_printed), the seed's columns exactly,
    and the exit code the README gives."""
    text = README.read_text()
    m = re.search(r"\(`(testbench compare [^`]+)` prints these rows, and exits (\d)", text)
    assert m, "the README quotes the command its Table I comes from"
    cmd, want = " ".join(m.group(1).split()), int(m.group(2))
    table = text[text.index("| seed 000, Table I") : m.start()]
    quoted = {}
    for line in table.splitlines()[2:]:
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if len(cells) == 4:
            quoted[cells[0]] = cells[1:]
    assert set(quoted) == set(TABLE_I_ROWS), sorted(quoted)
    r = _run(shlex.split(cmd), scratch_folder(tmp_path_factory, "readme_table1"))
    assert r.returncode == want, r.stdout + r.stderr
    printed = {}
    for line in r.stdout.splitlines()[1:]:
        fields = line.split()
        if len(fields) >= 4 and fields[0].startswith("allen2011-"):
            printed[(fields[0], fields[1])] = fields[2:6] if fields[4][0].isdigit() else fields[2:4]
    for label, key in TABLE_I_ROWS.items():
        dq, dv, seed = quoted[label]
        got = printed[key]
        assert same_as_printed(dq, got[0]) and same_as_printed(dv, got[1]), (label, quoted[label], got)
        assert seed == (", ".join(got[2:]) if len(got) == 4 else ""), (label, seed, got)
