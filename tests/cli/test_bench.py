"""`coin-jax bench`: the JSON it writes (no timing assertions), and the peers as an independent
reference for coin_jax's optimum."""

import argparse
import json

import numpy as np
import pytest

from coin_jax import coin_solve, wrap_angle
from coin_jax import candidate_starts
from coin_jax.cli.bench import BenchConfig, add_parser as add_bench_parser, format_table, run_bench
from coin_jax.cli.peers import peer_solve

ETA_TOL = 1e-7  # kg m: a peer and coin_jax at the same optimum agree on eta this closely
Q_TOL = 1e-4    # rad: ... and on every (wrapped) link angle

TINY = BenchConfig(train_samples=16, train_seeds=64, batches=(1, 100), circle_tasks=3,
                   random_tasks=2, multistart_tasks=2, multistart_starts=4, reference_seeds=128,
                   repeats=1, single_repeats=2, spatial_samples=6, spatial_seeds=8,
                   spatial_grid=(3, 4), spatial_tasks=8, spatial_reference_tasks=2)


@pytest.mark.slow
def test_bench_writes_every_key(tmp_path):
    result = run_bench(TINY, progress=False)
    result = json.loads(json.dumps(result))  # JSON-ready
    assert {"date", "machine", "versions", "planar4", "training", "spatial11"} <= result.keys()
    p4 = result["planar4"]
    assert p4["coin_us_per_task"].keys() == {"1", "100", "10000", "100000"}
    assert p4["coin_us_per_task"]["10000"] is None and p4["coin_us_per_task_reason"]["10000"]
    for key in ("single_task_us", "compile_s", "global_rate"):
        assert p4[key] is not None
    assert {"median", "max"} <= p4["iterations"].keys()
    for peer in ("slsqp_warm", "slsqp_multistart100", "ipopt_warm"):
        assert {"ms_per_task", "global_rate"} <= p4["peers"][peer].keys()
        assert f"vs_{peer}" in p4["speedup"]
    assert {"samples", "seeds", "seconds"} <= result["training"].keys()
    spatial = result["spatial11"]
    assert spatial["coin_us_per_task"] > 0 and 0.0 <= spatial["global_rate"] <= 1.0
    assert "one jitted task" in format_table(result)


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
