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
from labrig.errors import UsageError

distributed = pytest.importorskip("distributed")  # in the test extra: CI runs these


class Submitted(distributed.diagnostics.plugin.SchedulerPlugin):
    """Counts the tasks that clients submit to the scheduler."""

    def __init__(self):
        self.tasks = 0

    def update_graph(self, scheduler, *, keys=(), **kwargs):
        self.tasks += len(keys)


@pytest.fixture(scope="module")
def pool_runs(tmp_path_factory):
    """The identified rig's runs on the local pool (two forked processes: their runs never touch this
    process), computed before any cluster's threads exist in this process."""
    p = RigParameters.identified()
    return sweep([p], RunCache(tmp_path_factory.mktemp("local")), workers=2)


@pytest.fixture(scope="module")
def cluster():
    """A light LocalCluster: one worker thread in this process (the machine's 2 cores are shared); its
    scheduler counts what is submitted to it (``cluster.submitted.tasks``)."""
    with distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0") as c:
        c.submitted = Submitted()
        c.scheduler.add_plugin(c.submitted)
        yield c


def test_a_local_cluster_gives_the_pool_results_and_submits_nothing_cached(tmp_path, pool_runs, cluster):
    p = RigParameters.identified()
    local = pool_runs
    response._cached_cycle.cache_clear()  # the cluster's worker (a thread here) computes afresh too
    seen = []
    with sweep_executor(scheduler=cluster.scheduler_address) as ex:
        before = cluster.submitted.tasks
        remote = sweep([p], RunCache(tmp_path / "remote"), executor=ex, progress=lambda d, n: seen.append((d, n)))
        first = cluster.submitted.tasks - before
        # a second sweep on the same cache (read from disk): every run is cached, no task reaches the cluster
        again = sweep([p], RunCache(tmp_path / "remote"), executor=ex)
        second = cluster.submitted.tasks - before - first
    n = len(_conditions())
    assert remote == local and again == local
    assert first == n and second == 0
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
def test_a_cluster_of_worker_processes_gives_the_same_runs_and_refuses_another_model(tmp_path, monkeypatch):
    """Two worker processes: the runs and their arguments cross process boundaries as on a real cluster; and
    workers whose model differs from this process' (here: this process' model version bumped) are refused
    before anything runs, since their runs would be cached under this model's keys."""
    from labrig.analysis.model import identify

    p = RigParameters.identified()
    local = sweep([p], RunCache(), workers=1)
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1, dashboard_address=":0") as c:
        with sweep_executor(scheduler=c.scheduler_address) as ex:
            assert sweep([p], RunCache(tmp_path), executor=ex) == local
        monkeypatch.setattr(identify, "MODEL_VERSION", identify.MODEL_VERSION + 1)
        with pytest.raises(UsageError, match=r"(\d) of the \1 Dask worker.*another labrig model") as refused:
            with sweep_executor(scheduler=c.scheduler_address):
                pass
        assert "\n" not in str(refused.value)


def _fake_run(params, coupler, clearance_mm, speed_rpm):
    """A run that costs nothing: peaks that grow with speed, clearance and friction (no model)."""
    from labrig.analysis.model.identify import BANDWIDTHS_HZ

    peak = speed_rpm * (1.0 + clearance_mm) * (1.0 + params.friction) * (2.0 if coupler == "steel-5mm" else 1.0)
    return {"accel_peak_m_s2": {f"{bw:.0f}": peak * bw / 1000.0 for bw in BANDWIDTHS_HZ},
            "strain_peak_microstrain": speed_rpm / 3.0, "impacts": 1, "impact_angles_deg": [345.0]}


def test_a_scheduler_lost_during_the_sweep_is_one_error_and_the_arrived_runs_stay_cached(tmp_path, monkeypatch):
    from labrig.analysis.model import identify
    from labrig.errors import LabrigError

    monkeypatch.setattr(identify, "run_point", _fake_run)
    c = distributed.LocalCluster(processes=False, n_workers=1, threads_per_worker=1, dashboard_address=":0")

    def close_after_three(done, total):
        if done == 3:
            c.close()

    with pytest.raises(LabrigError, match="lost the Dask scheduler") as lost:
        with sweep_executor(scheduler=c.scheduler_address) as ex:
            sweep([RigParameters.identified()], RunCache(tmp_path), executor=ex, progress=close_after_three)
    assert "\n" not in str(lost.value)
    assert 3 <= len(list(tmp_path.glob("*.json"))) < len(_conditions())


@pytest.mark.slow  # 4-5 s: ~800 tasks of dask's overhead
def test_the_command_on_a_cluster_reports_and_a_second_run_computes_nothing(tmp_path, cluster, monkeypatch):
    """The whole command (two stages and the sensitivities) through --scheduler, with runs that cost nothing
    (the cluster's worker is a thread of this process, so it runs the patched function)."""
    from labrig.analysis.model import identify

    monkeypatch.setattr(identify, "run_point", _fake_run)
    args = ["model", "identify", "--scheduler", cluster.scheduler_address, "--cache", str(tmp_path / "c")]
    first = CliRunner().invoke(app, [*args, "--json", str(tmp_path / "out.json")])
    assert first.exit_code == 0, first.output
    n = len(list((tmp_path / "c").glob("*.json")))
    assert f"{n} run(s) computed on {cluster.scheduler_address}" in first.output and n > 100
    assert cluster.submitted.tasks >= n  # the runs went to the cluster
    out = json.loads((tmp_path / "out.json").read_text())
    assert len(out["best"]) == 10 and set(out["sensitivities"]) == {"friction", "restitution", "bandwidth_hz"}
    before = cluster.submitted.tasks
    again = CliRunner().invoke(app, args)
    assert again.exit_code == 0 and "0 run(s) computed" in again.output, again.output
    assert cluster.submitted.tasks == before
    assert again.output.splitlines()[:11] == first.output.splitlines()[:11]  # the same ranking
