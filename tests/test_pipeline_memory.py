"""What keeps analyse_session's memory bounded: the clearance model in a forked child, the result rows in
doubling column stores (the large ones in their own memory maps), no HDF5 chunk cache for the one pass (issue 11, benchmarks/bench_analysis.py)."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from labrig.analysis.pipeline.conditions import _clearance_model, _isolated
from labrig.analysis.pipeline.streaming import _Columns, _Rows

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data" / "sim_277rpm_1mm_steel-5mm.h5"


def test_isolated_runs_in_a_child_and_returns_or_raises():
    assert _isolated(os.getpid, fork=True) != os.getpid()
    assert _isolated(os.getpid, fork=False) == os.getpid()
    assert _isolated(sorted, [3, 1, 2], fork=True) == [1, 2, 3]
    with pytest.raises(ValueError, match="invalid literal"):
        _isolated(int, "not a number", fork=True)


def test_clearance_model_in_the_child_equals_in_process():
    here = _clearance_model(415.0, 1.0, "steel-5mm")
    there = _isolated(_clearance_model, 415.0, 1.0, "steel-5mm", fork=True)
    assert isinstance(here, tuple) and here[0]  # impact angles found
    assert there == here


@pytest.mark.slow  # a fresh interpreter and a whole analysis: ~8 s on 2 shared cores
@pytest.mark.skipif(not SAMPLE.exists(), reason="sample session missing")
def test_analysis_does_not_load_numba_into_the_process():
    code = ("import sys, json; from labrig.analysis.pipeline import analyse_session; "
            f"r = analyse_session({str(SAMPLE)!r}); "
            "print(json.dumps(['numba' in sys.modules, r.predictions['model_deg']]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120)
    numba_loaded, model_deg = json.loads(out.stdout.strip().splitlines()[-1])
    assert model_deg, "the model comparison must still be made"
    assert not numba_loaded


def test_columns_equal_concatenate_across_growth_and_dtype_promotion():
    rng = np.random.default_rng(1)
    pieces = [{"a": rng.integers(0, 9, k), "b": rng.normal(size=k)} for k in (0, 3, 300, 1, 700, 5)]
    pieces.append({"a": rng.normal(size=4), "b": rng.normal(size=4)})  # int column meets floats: promoted
    store = _Columns()
    for p in pieces:
        store.add(p)
    got = store.arrays()
    for c in ("a", "b"):
        want = np.concatenate([p[c] for p in pieces])
        assert got[c].dtype == want.dtype
        np.testing.assert_array_equal(got[c], want)


def test_large_columns_in_memory_maps_equal_concatenate_and_stay_put():
    """Columns past 64 KB live in their own anonymous maps: the same values and dtypes as np.concatenate,
    trimmed to the rows without a copy, and arrays handed out stay as they were when more rows come."""
    import mmap

    rng = np.random.default_rng(2)
    pieces = [{"a": rng.integers(0, 2**40, k), "b": rng.normal(size=k)} for k in (5000, 20000, 1, 40000)]
    store = _Columns()
    for p in pieces[:3]:
        store.add(p)
    first = store.arrays()
    root = first["b"]
    while isinstance(root, np.ndarray):
        root = root.base
    assert isinstance(root, memoryview) and isinstance(root.obj, mmap.mmap) and first["b"].size == 25001
    want_first = {c: np.concatenate([p[c] for p in pieces[:3]]) for c in ("a", "b")}
    store.add(pieces[3])
    got = store.arrays()
    for c in ("a", "b"):
        want = np.concatenate([p[c] for p in pieces])
        assert got[c].dtype == want.dtype and got[c].flags.writeable
        np.testing.assert_array_equal(got[c], want)
        np.testing.assert_array_equal(first[c], want_first[c])


def test_mapped_columns_are_private_across_a_fork():
    """A forked child writing into a result column does not change the parent's (as with malloc's memory)."""
    from labrig.analysis.pipeline.streaming import _long_lived_empty

    col = _long_lived_empty(100_000, np.float64)
    col[:] = 1.0
    pid = os.fork()
    if pid == 0:  # the child
        col[:] = 2.0
        os._exit(0)
    os.waitpid(pid, 0)
    assert col.min() == col.max() == 1.0


def test_rows_drop_revolutions_and_refuse_changed_columns():
    rows = _Rows()
    assert not rows and rows.frame().empty
    rows.add({"revolution": np.array([1, 2, 3]), "x": np.array([1.0, 2.0, 3.0])}, drop=np.array([2]))
    rows.add({"revolution": np.array([4]), "x": np.array([4.0])})
    df = rows.frame()
    assert df["revolution"].tolist() == [1, 3, 4] and df["x"].tolist() == [1.0, 3.0, 4.0]
    assert df.index.tolist() == [0, 1, 2]
    from labrig.errors import AnalysisError

    with pytest.raises(AnalysisError, match="changed columns"):
        rows.add({"revolution": np.array([5]), "y": np.array([5.0])})


def test_cli_leaves_the_chunk_size_to_analyse_session(monkeypatch, tmp_path):
    import labrig.analysis.pipeline as pipeline
    from labrig import cli_analyze

    seen = []
    monkeypatch.setattr(pipeline, "analyse_session", lambda file, **kw: seen.append(kw) or _NoWarnings())
    monkeypatch.setattr(cli_analyze, "_partial", lambda file: False)
    cli_analyze._analyse(tmp_path / "x.h5", None)
    cli_analyze._analyse(tmp_path / "x.h5", 5000)
    assert seen == [{}, {"chunk_samples": 5000}]
    assert cli_analyze.ChunkOpt.default is None


class _NoWarnings:
    warnings: list = []


def test_a_pool_worker_computes_the_model_in_process():
    """A multiprocessing.Pool worker is daemonic and may not have children: _isolated computes in place there
    (it raised "daemonic processes are not allowed to have children")."""
    import multiprocessing

    with multiprocessing.get_context("spawn").Pool(1) as pool:
        assert pool.apply_async(_isolated_in_worker).get(timeout=120) == (False, True, 6)


def _isolated_in_worker():
    import multiprocessing

    # a fresh (spawned) worker: numba not loaded, one thread, so only being daemonic can stop the fork
    return "numba" in sys.modules, multiprocessing.current_process().daemon, _isolated(sum, [1, 2, 3])
