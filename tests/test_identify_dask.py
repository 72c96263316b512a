"""The identification sweep on a Dask cluster (issue 12 item 3): ``sweep_executor(scheduler=)`` and
``labrig model identify --scheduler ADDRESS``: the same runs as the local pool, the same cache, one line when
dask is missing or the scheduler does not answer."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest
from typer.testing import CliRunner

from labrig.analysis.model import response
from labrig.analysis.model.identify import RigParameters, RunCache, _conditions, sweep, sweep_executor
from labrig.cli import app

distributed = pytest.importorskip("distributed")  # in the test extra: CI runs these


@pytest.fixture(scope="module")
def cluster():
    """A light LocalCluster: one worker thread in this process (the machine's 2 cores are shared)."""
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0") as c:
        yield c


def test_a_local_cluster_gives_the_pool_results_and_submits_nothing_cached(tmp_path, cluster):
    p = RigParameters.identified()
    local = sweep([p], RunCache(tmp_path / "local"), workers=2)   # a forked pool: its runs never touch this process
    response._cached_cycle.cache_clear()                         # the cluster's worker computes afresh too
    seen = []
    with sweep_executor(scheduler=cluster.scheduler_address) as ex:
        client = ex._client
        with distributed.get_task_stream(client) as first:
            remote = sweep([p], RunCache(tmp_path / "remote"), executor=ex, progress=lambda d, n: seen.append((d, n)))
        # a second sweep on the same cache (read from disk): every run is cached, no task reaches the cluster
        with distributed.get_task_stream(client) as second:
            again = sweep([p], RunCache(tmp_path / "remote"), executor=ex)
    n = len(_conditions())
    assert remote == local and again == local
    assert len(first.data) == n and len(second.data) == 0
    assert len(list((tmp_path / "remote").glob("*.json"))) == n
    # progress as the local sweep shows it: 0, then each run as it arrives
    assert seen == [(i, n) for i in range(n + 1)]


def test_scheduler_without_dask_is_one_line_naming_the_extra(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # as if not installed: `import distributed` fails
    (tmp_path / "cache").mkdir()
    (tmp_path / "cache" / "old.json").write_text("{}")
    res = CliRunner().invoke(app, ["model", "identify", "--scheduler", "tcp://127.0.0.1:8786",
                                   "--cache", str(tmp_path / "cache")])
    assert res.exit_code == 2, res.output
    assert "labrig[cluster]" in res.output and len(res.output.strip().splitlines()) == 1, res.output
    assert [f.name for f in (tmp_path / "cache").iterdir()] == ["old.json"]


def test_an_unreachable_scheduler_is_one_line_exit_2_and_the_cache_is_kept(tmp_path):
    cache = tmp_path / "cache"
    cache.mkdir()
    (cache / "old.json").write_text(json.dumps({"kept": True}))
    r = subprocess.run([sys.executable, "-m", "labrig", "model", "identify", "--scheduler", "tcp://127.0.0.1:9",
                        "--connect-timeout", "1", "--cache", str(cache), "--json", str(tmp_path / "out.json")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "tcp://127.0.0.1:9" in lines[0] and "within 1 s" in lines[0], r.stderr
    assert r.stdout == "" and not (tmp_path / "out.json").exists()
    assert [f.name for f in cache.iterdir()] == ["old.json"] and json.loads((cache / "old.json").read_text())


def test_a_malformed_scheduler_address_is_one_line():
    res = CliRunner().invoke(app, ["model", "identify", "--scheduler", "no port here", "--cache", "/nonexistent/x"])
    assert res.exit_code == 2 and "tcp://HOST:PORT" in res.output and len(res.output.strip().splitlines()) == 1, \
        res.output


@pytest.mark.slow
def test_a_cluster_of_worker_processes_gives_the_same_runs(tmp_path):
    """Two worker processes: the runs and their arguments cross process boundaries as on a real cluster."""
    p = RigParameters.identified()
    local = sweep([p], RunCache(), workers=1)
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1, dashboard_address=":0") as c:
        with sweep_executor(scheduler=c.scheduler_address) as ex:
            assert sweep([p], RunCache(tmp_path), executor=ex) == local
