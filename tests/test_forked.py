"""testbench/hil/forked.py: a testbench command forked from a process that has the imports, as
``python -m testbench`` would run it: its output, exit code, signals and exit handlers its own.
Each case runs in a process of its own: a pytest-xdist worker has threads, and forks nothing."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

from conftest import ROOT, TABLE1


def _in_a_process(code: str) -> dict:
    r = subprocess.run(
        [sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, cwd=ROOT, timeout=120
    )
    assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_a_forked_command_says_and_exits_as_the_command_line_does(built_fmus):
    fresh = subprocess.run(
        [sys.executable, "-m", "testbench", "fmus", "path", "analytic_pd"], capture_output=True, text=True
    )
    bad = subprocess.run([sys.executable, "-m", "testbench", "run", "nothere.yaml"], capture_output=True, text=True)
    got = _in_a_process(
        """
        import atexit, json, sys
        from testbench.hil.forked import ForkedProcess, can_fork
        assert can_fork()
        atexit.register(lambda: sys.stderr.write("the parent's exit handler\\n"))
        sys.stdout.write("the parent's unflushed text")  # (not the child's to write)
        out = []
        for argv in (["fmus", "path", "analytic_pd"], ["run", "nothere.yaml"]):
            p = ForkedProcess("testbench", argv)
            out.append([p.stdout.read(), p.stderr.read(), p.wait(), p.pid])
        print()
        print(json.dumps(out))
        """
    )
    (ok_out, ok_err, ok_code, _), (bad_out, bad_err, bad_code, _) = got
    assert (ok_out, ok_code) == (fresh.stdout, fresh.returncode) == (ok_out, 0)
    assert "the parent's" not in ok_out + ok_err + bad_out + bad_err
    assert (bad_code, bad_err) == (bad.returncode, bad.stderr) and bad_code == 2 and "nothere.yaml" in bad_err


def test_a_forked_node_ends_on_sigterm_as_a_node_does_and_wait_times_out_as_popens(built_fmus):
    got = _in_a_process(
        f"""
        import json, subprocess
        from testbench.hil.forked import ForkedProcess
        p = ForkedProcess("testbench", ["node", "{TABLE1}", "--component", "controller",
                           "--bus", "udp:127.0.0.1:0,peers=127.0.0.1:9"])
        ready = p.stderr.readline()
        try:
            p.wait(0.2)
            timed_out = False
        except subprocess.TimeoutExpired:
            timed_out = True
        p.terminate()
        code = p.wait(30)
        print(json.dumps([ready, timed_out, code, p.stdout.read(), p.poll()]))
        """
    )
    ready, timed_out, code, said, again = got
    assert "testbench node: ready on udp:127.0.0.1:" in ready and timed_out
    assert code == again == 0 and json.loads(said.strip().splitlines()[-1])["reason"] == "stopped by SIGTERM"


def test_no_fork_beside_a_second_thread():
    got = _in_a_process(
        """
        import json, threading
        from testbench.hil.forked import can_fork
        alone = can_fork()
        stop = threading.Event()
        t = threading.Thread(target=stop.wait)
        t.start()
        beside = can_fork()
        stop.set(); t.join()
        print(json.dumps([alone, beside]))
        """
    )
    assert got == [True, False]
