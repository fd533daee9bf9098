"""The benchmark scripts still run (one quick repetition; their timings are not asserted).  Slow
(pytest -m slow; .ci/run runs them after the suite) but bench_memory's, the suite's check that a
run leaves nothing behind in its process, and the floor loop's build."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from conftest import ROOT


def bench(script: str, *args: str, timeout: float | None = None, check: bool = True) -> tuple[dict, str, int]:
    """benchmarks/<script>.py run with args: (the JSON it prints, its stderr, its exit code);
    check: the exit code must be 0."""
    r = subprocess.run(
        [sys.executable, str(ROOT / "benchmarks" / f"{script}.py"), *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )
    if check:
        assert r.returncode == 0, r.stdout + r.stderr
    return json.loads(r.stdout), r.stderr, r.returncode


@pytest.mark.slow
def test_bench_master_runs_and_reports_the_four_cases(built_fmus):
    out = bench("bench_master", "--repeats", "1", "--json")[0]
    assert set(out["median_us_per_step"]) == {"a_bare_python", "b_master_no_log", "c_master_mcap", "d_fmpy_high_level"}
    assert all(v > 0 for v in out["median_us_per_step"].values())


@pytest.mark.slow
def test_bench_replan_runs(built_fmus):
    out = bench("bench_replan", "--problems", "500")[0]
    for model in ("analytic_pd", "analytic_pd_ramp"):
        assert out[model]["planner"]["problems"] == 500 and out[model]["planner"]["median_us"] > 0
    assert out["analytic_pd_ramp"]["planner"]["reachable"] == 500  # (every plan reaches its target)
    assert out["ramp_over_seed_median"] > 0


@pytest.mark.slow
def test_bench_puma_runs(built_fmus):
    out = bench("bench_puma", "--repeats", "1", "--json")[0]
    assert out["plant_step_median_us"] > 0 and out["scenario_real_time_factor_no_log"] > 0


@pytest.mark.slow
def test_bench_verify_runs(built_fmus):
    out = bench("bench_verify", "--minutes", "0.125", "--json")[0]
    assert out["verify_s"] > 0 and out["verify_with_max_torque_s"] > 0


@pytest.mark.slow
def test_bench_can_runs_and_reports_bus_against_no_bus(built_fmus):
    out = bench("bench_can", "--repeats", "1", "--json")[0]
    assert set(out["median_us_per_step"]) == {"none", "lockstep", "virtual", "none_log", "lockstep_log", "virtual_log"}
    assert out["frames_per_step"] > 2 and all(v > 0 for v in out["per_frame"].values())
    secoc = out["secoc_per_frame"]  # (secured against unsecured, side by side)
    assert {"python_secured_us", "python_unsecured_us"} <= set(secoc) and set(out["secoc_us_per_step"]) == {
        "fd",
        "fd_secoc",
    }


def test_the_machines_floor_loop_builds_and_counts_its_steps(tmp_path):
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        import bench_hil
    finally:
        sys.path.pop(0)
    out = bench_hil.floor_run(bench_hil.build_floor(tmp_path), 0.002, 0.2)
    assert out["steps"] == 100 and out["misses_over_1ms"] <= out["misses"] <= out["steps"]
    assert 0 <= out["p99_us"] <= out["max_us"] + 1 and isinstance(out["fifo"], bool)


@pytest.mark.slow
def test_bench_sweep_runs_the_three_cases(built_fmus):
    out = bench("bench_sweep", "--repeats", "1", "--runs", "4", "--memory-runs", "25", "--json")[0]
    assert out["runs"] == 4 and all(out[k] > 0 for k in ("baseline_s", "pool_1_worker_s", "pool_2_workers_s"))
    assert 0 < out["beyond_stepping"] < 1 and out["rss_mib_after_25"] > 50 and out["memory_runs"] == 25


@pytest.mark.slow
def test_bench_dask_runs_a_cluster_that_shares_nothing_beside_the_pool(built_fmus):
    out, stderr, code = bench("bench_dask", "--runs", "4", "--submit", "500", "--json", timeout=600, check=False)
    assert out["runs"] == 4 and out["dask_s"] > 0 and out["local_pool_s"] > 0, stderr
    assert out["files_bytes"] > 0 and out["log_bytes_per_run"] > 100_000 and 0 < out["task_bytes_per_run"] < 20_000
    assert code == (0 if out["target_rss_growth_le_1_2"] and out["target_submit_lt_1pct"] else 1)


@pytest.mark.slow
def test_bench_robustness_runs(built_fmus):
    out = bench("bench_robustness", "--repeats", "1", "--json")[0]
    assert set(out["loop_us_per_step"]) == {"in_process", "isolated"}
    assert all(v > 0 for v in out["fmu_call_us_per_step"].values()) and out["log_bytes"]["1s_chunks"] > 0


@pytest.mark.slow
def test_bench_peers_runs_every_peer_side_by_side(built_fmus):
    out = bench("bench_peers", "--steps", "2000", "--repeats", "1", "--json", timeout=300)[0]
    assert not out["errors"], out["errors"]
    ran = set(out["median_us_per_step"]) | set(out["not_installed"])
    assert ran == {"master", "master_sampled", "libcosim", "libcosim_pinned", "fmpy", "ctypes", "c_floor"}
    # the same loop, the same FMUs: the Gauss-Seidel cases end on the same state, bit for bit (the
    # master in stretches of steps and one step a call alike)
    finals = out["q_final"]
    assert finals["master"] == finals["master_sampled"] == finals["fmpy"] == finals["ctypes"] == finals["c_floor"]
    assert out["master_per_c_floor"] > 0


@pytest.mark.slow
def test_bench_system_runs_and_reports_each_figure(built_fmus):
    med = bench("bench_system", "--repeats", "1", "--json", timeout=600)[0]["median"]
    assert med["plant_ratio_puma560"] > 0 and med["puma560_drives_real_time_factor_no_bus"] > 0
    assert {"master_overhead_us_per_component_step_k3", "oscillation_monitor_us_per_step_dt_1ms"} <= set(med)
    assert med["ecu_ratio"] > 0


@pytest.mark.slow
def test_bench_hil_runs_the_repeated_protocol_and_reports_spreads(built_fmus):
    out = bench("bench_hil", "--duration", "2", "--runs", "2", "--json", timeout=300)[0]
    assert len(out["runs"]) == 2 and out["rate_hz"] == 500
    for run in out["runs"]:  # each a rehearsal of Table I's first 2 s
        # (a p99 of 0: below the histogram's resolution, which a quiet machine reaches; not negative)
        assert run["status"] == "ok" and run["steps"] == 1000 and run["commands_lost"] == 0
        assert run["max_us"] >= run["p99_us"] >= 0
    s = out["summary"]["p99_us"]
    # (0: below the histogram's resolution, which a quiet machine reaches)
    assert 0 <= s["min"] <= s["median"] <= s["max"]


def test_bench_memory_finds_the_rss_flat_over_runs_in_one_process(built_fmus):
    # A run used to leave 0.9 MiB behind: 18 MiB over the 20 runs after this warm-up. The
    # benchmark's own target (2 MiB after 20 runs, over 500) is for its full length: over 20 runs
    # the RSS moves in 1 MiB arena steps whatever is alive, so here the RSS is held to a third of
    # the old leak and the exact signal is the count of objects the collector tracks, which the
    # old leak raised by hundreds a run.
    out = bench("bench_memory", "--runs", "30", "--warmup", "10", "--target-mib", "6", "--json", timeout=600)[0]
    assert out["runs"] == 30 and out["rss_last_mib"] > 0 and out["target_mib"] == 6
    assert out["growth_mib"] <= out["target_mib"], out
    assert out["gc_objects_last"] - out["gc_objects_after_warmup"] <= 20, out
