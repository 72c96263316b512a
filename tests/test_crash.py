"""SIGKILL an acquiring subprocess at random moments: every session opens (directly or after
`labrig recover`), loses at most 0.5 s, holds exactly what the simulator sent, and says interrupted."""
from __future__ import annotations

import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from labrig.drivers.simulator import RigSignals, SimConfig
from labrig.errors import SessionFormatError
from labrig.session import open_session, recover

FS = 1 / 0.000244


def _check_kill_trial(tmp_path: Path, trial: int, delay_s: float) -> None:
    out = tmp_path / f"crash{trial}.h5"
    journal = Path(str(out) + ".journal")
    proc = subprocess.Popen([sys.executable, "-m", "labrig", "acquire", "--simulate", "--duration", "60",
                             "--seed", str(trial), "--output", str(out), "--no-progress"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    deadline = time.monotonic() + 30
    while not journal.exists():
        assert proc.poll() is None, proc.stderr.read().decode()
        assert time.monotonic() < deadline, "acquisition did not start"
        time.sleep(0.01)
    t_start = time.monotonic()
    time.sleep(delay_s)
    os.kill(proc.pid, signal.SIGKILL)
    t_kill = time.monotonic()
    proc.wait()
    try:
        session = open_session(out)
    except SessionFormatError:
        recover(out)
        session = open_session(out)
    with session:
        if session.status == "interrupted" and session.n_samples < (t_kill - t_start - 0.5) * FS:
            # opened directly but behind the journal: recovery brings the rest back
            session.close()
            recover(out)
            session = open_session(out)
        assert session.status == "interrupted"
        acquired_by_kill = (t_kill - t_start) * FS
        assert session.n_samples >= acquired_by_kill - 0.5 * FS, (session.n_samples, acquired_by_kill)
        assert session.n_samples <= acquired_by_kill + 0.1 * FS
        expected = RigSignals(SimConfig(seed=trial)).counts(0, session.n_samples)
        raw = session.read(["accel", "strain_bridge"], raw=True)
        np.testing.assert_array_equal(raw["accel"], expected[:, 0])
        np.testing.assert_array_equal(raw["strain_bridge"], expected[:, 3])
        # the figure the issue reports (read with `pytest -s`): seconds lost by the kill
        print(f"\nSIGKILL-FIGURE trial={trial} kill_after_s={t_kill - t_start:.3f} "
              f"loss_s={(acquired_by_kill - session.n_samples) / FS:.3f}")


@pytest.mark.parametrize("trial", range(3))
def test_sigkill_at_random_moment(tmp_path, trial):
    _check_kill_trial(tmp_path, trial, random.Random(trial).uniform(0.05, 1.2))


@pytest.mark.slow
@pytest.mark.parametrize("trial", range(3, 50))
def test_sigkill_at_random_moment_many(tmp_path, trial):
    _check_kill_trial(tmp_path, trial, random.Random(trial).uniform(0.0, 3.0))
