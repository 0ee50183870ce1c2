"""`coin-jax bench`: the JSON it writes (no timing assertions), and the peers as an independent
reference for coin_jax's optimum."""

import argparse
import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

from coin_jax import coin_solve, wrap_angle
from coin_jax import candidate_starts
from coin_jax.cli.bench import BenchConfig, add_parser as add_bench_parser, format_table
from coin_jax.cli.peers import peer_solve

ETA_TOL = 1e-7  # kg m: a peer and coin_jax at the same optimum agree on eta this closely
Q_TOL = 1e-4    # rad: ... and on every (wrapped) link angle

TINY = BenchConfig(train_samples=64, train_seeds=64, batches=(1, 100), batch_graded=16,
                   circle_tasks=5, random_tasks=5, multistart_tasks=2, multistart_starts=8,
                   reference_seeds=256, repeats=1, latency_repeats=1, processes=2,
                   float32_batch=100, spatial_samples=6, spatial_seeds=8, spatial_grid=(3, 4),
                   spatial_tasks=8, spatial_reference_tasks=2)


# the bench in a process of its own (its peers' pool, its float32 run and its synchronous-
# dispatch process start from a fresh JAX, whatever ran before in this worker); a crash there
# is then a failing test with its stderr, not a lost worker
_RUN_TINY = """
import json, sys
import jax
jax.config.update("jax_enable_x64", True)
from coin_jax.cli.bench import BenchConfig, run_bench
config = BenchConfig(**{key: tuple(value) if isinstance(value, list) else value
                        for key, value in json.loads(sys.argv[1]).items()})
with open(sys.argv[2], "w") as out:
    json.dump(run_bench(config, progress=False), out)
"""


@pytest.mark.slow
def test_bench_figures_are_complete_and_graded(tmp_path):
    config = json.dumps(dataclasses.asdict(TINY))
    run = subprocess.run([sys.executable, "-X", "faulthandler", "-c", _RUN_TINY, config,
                          str(tmp_path / "bench.json")], capture_output=True, text=True)
    assert run.returncode == 0, f"the bench process failed ({run.returncode}):\n{run.stderr[-4000:]}"
    result = json.loads((tmp_path / "bench.json").read_text())
    assert {"date", "machine", "versions", "planar4", "training", "spatial11",
            "load_average_1min"} <= result.keys()
    p4 = result["planar4"]
    assert p4["coin_us_per_task"].keys() == {"1", "100", "10000", "100000"}
    assert p4["coin_us_per_task"]["10000"] is None and p4["coin_us_per_task_reason"]["10000"]
    for key in ("single_task_us", "single_task_sync_dispatch_us", "single_task_api_us",
                "single_task_api_sync_dispatch_us", "compile_s"):
        assert p4[key] > 0
    # the graded tasks and the timed batch (a sample of its own tasks) reach the reference
    assert p4["global_rate"] == 1.0 and p4["batch"]["global_rate_graded_sample"] == 1.0
    assert p4["batch"]["converged_share"] == 1.0 and p4["tasks"]["batch_graded"] == 16
    assert 1.0 <= p4["starts_per_task"] < 2.0
    for peer in ("slsqp_warm", "ipopt_warm", "slsqp_multistart100"):
        figures = p4["peers"][peer]
        assert figures["latency_ms"] > 0 and figures["tasks_per_s"] > 0
        assert p4["speedup"][f"latency_vs_{peer}"] > 0
        assert p4["speedup"][f"throughput_vs_{peer}"] > 0
    for peer in ("slsqp_warm", "ipopt_warm"):  # from coin_jax's warm starts: the same optima
        assert p4["peers"][peer]["global_rate"] == 1.0
        assert p4["peers"][peer]["pool_global_rate"] == 1.0
    assert set(p4["latency_us"]) >= {"coin_jax_jitted", "coin_jax_api", "slsqp_warm"}
    assert p4["float32"]["converged_share"] == 1.0 and p4["float32"]["global_rate"] == 1.0
    assert {"samples", "seeds", "seconds", "first_call_seconds"} <= result["training"].keys()
    spatial = result["spatial11"]
    assert spatial["coin_us_per_task"] > 0 and 0.0 <= spatial["global_rate"] <= 1.0
    assert spatial["keyed"]["ms"] > 0 and 0.0 <= spatial["keyed"]["global_rate"] <= 1.0
    assert 0.0 <= spatial["keyed"]["reaches_coin_share"] <= 1.0
    table = format_table(result)
    for row in ("one jitted task", "synchronous CPU dispatch", "one task through coin_solve, sync",
                "compile", "slsqp_warm", "float32",
                "keyed", "load average"):
        assert row in table
    keyed_row = next(line for line in table.splitlines() if "keyed" in line)
    assert ("not graded" in keyed_row) == (spatial["tasks"] != 500)  # the target is for 500


def test_bench_subcommand_registers():
    parser = argparse.ArgumentParser()
    add_bench_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["bench", "--quick", "--json", "out.json", "--devices", "all"])
    assert args.quick and args.json == "out.json" and args.devices == "all" and callable(args.func)


@pytest.mark.parametrize("peer", ["slsqp", "ipopt"])
def test_peer_from_the_warm_start_reaches_coins_optimum(peer, planar4_table):
    pytest.importorskip({"slsqp": "scipy", "ipopt": "casadi"}[peer])
    beta = np.deg2rad([-15.0, 10.0, 35.0, 60.0])
    targets = np.concatenate([1.4 * np.stack([np.cos(beta), np.sin(beta)], -1),
                              [[0.9, 0.5], [0.6, -0.4]]])
    ours = coin_solve(planar4_table, targets)
    assert np.all(np.asarray(ours.status) == 0)
    theirs, _ = peer_solve(peer, planar4_table.arm, targets, np.asarray(candidate_starts(planar4_table, targets)[0]))
    assert np.all(theirs.status == 0)
    np.testing.assert_allclose(theirs.eta, ours.eta, atol=ETA_TOL)
    assert np.max(np.abs(wrap_angle(theirs.q - np.asarray(ours.q)))) < Q_TOL
