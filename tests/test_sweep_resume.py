"""Sweeps that keep what they finished: the journal written as runs arrive, an interrupt that
keeps every finished run, --resume that runs the rest once, and a Dask cluster that loses a
worker (its runs are retried) or every worker (reported within the timeout). No test here depends
on the machine's speed: the interrupt and the worker kills happen at points the sweep waits at
(a test hook of the sweep, runs held by a worker until it is killed)."""
from __future__ import annotations

import itertools
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from l1_pneumatic_cosim import cli
from l1_pneumatic_cosim.sweep import read_csv_table
from l1_pneumatic_cosim.sweep import runs as sweep_runs
from l1_pneumatic_cosim.sweep.command import TEST_HOLD_ENV
from l1_pneumatic_cosim.sweep.store import JOURNAL, read_finished

ARGS = ["--controller", "pid", "--grid", "plant.M=8.5,17,25.5", "--grid", "plant.C_max=7e-9,1.3e-8",
        "--perturbation", "both", "--trajectory", "0.4pi", "--stop", "0.5"]     # 12 runs


def _sweep(fmu_dir, out, *extra, args=ARGS):
    return cli.main(["sweep", *args, "--workers", "1", "--no-progress", "--fmu-dir", str(fmu_dir), "--no-build",
                     "--out", str(out), *extra])


def _same_tables(a: Path, b: Path):
    """Two sweeps' files hold the same runs and results (the timing column aside)."""
    ra, rb = read_csv_table(a / "sweep.csv"), read_csv_table(b / "sweep.csv")
    assert len(ra) == len(rb) and list(ra[0]) == list(rb[0])
    for x, y in zip(ra, rb):
        for k in x:
            if k == "wall_s":
                continue
            if isinstance(x[k], float) and math.isnan(x[k]):
                assert math.isnan(y[k]), k
            else:
                assert x[k] == y[k], (k, x[k], y[k])
    if (a / "sweep.parquet").exists():
        import pyarrow.parquet as pq
        ta, tb = pq.read_table(a / "sweep.parquet"), pq.read_table(b / "sweep.parquet")
        assert ta.drop(["wall_s"]).equals(tb.drop(["wall_s"]))


@pytest.fixture
def counted_runs(monkeypatch):
    """The closed loops started in this process; interrupt_at = n raises KeyboardInterrupt
    (as Ctrl-C would) when the n-th starts."""
    state = {"runs": [], "interrupt_at": None}
    real = sweep_runs._simulate_master

    def wrapped(spec, record):
        state["runs"].append(spec.run_id())
        if len(state["runs"]) == state["interrupt_at"]:
            raise KeyboardInterrupt
        return real(spec, record)
    monkeypatch.setattr(sweep_runs, "_simulate_master", wrapped)
    return state


@pytest.mark.slow       # over a second: an end-to-end run
def test_interrupted_sweep_keeps_its_runs_and_resumes_to_the_uninterrupted_result(fmu_dir, tmp_path, capsys,
                                                                                   counted_runs):
    whole, part = tmp_path / "whole", tmp_path / "part"
    assert _sweep(fmu_dir, whole) == 0
    assert not (whole / JOURNAL).exists()                 # the final files replace the journal
    counted_runs.update(runs=[], interrupt_at=6)
    capsys.readouterr()
    assert _sweep(fmu_dir, part) == 130
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"cosim sweep: interrupted: 5 of 12 runs kept in {part / JOURNAL} (add --resume to continue)"
    assert not (part / "sweep.csv").exists()
    kept = read_csv_table(part / JOURNAL)
    assert [r["run"] for r in kept] == [0, 1, 2, 3, 4]
    # a run cut off mid-line (a killed writer) is not taken as finished
    with open(part / JOURNAL, "a") as f:
        f.write("5,pid,0.4pi,False,0.0,17,1.3e-8,0.0")
    # without --resume the interrupted sweep is not overwritten
    assert _sweep(fmu_dir, part) == 1
    assert "add --resume" in capsys.readouterr().err
    assert sum(len(v) for v in read_finished(part / JOURNAL).values()) == 5
    counted_runs.update(runs=[], interrupt_at=None)
    assert _sweep(fmu_dir, part, "--resume") == 0
    assert "5 already done, 7 to run" in capsys.readouterr().err
    finished = {r["run_id"] for r in kept}
    assert len(counted_runs["runs"]) == 7 and not finished & set(counted_runs["runs"])   # each run once
    _same_tables(whole, part)
    assert not (part / JOURNAL).exists()
    # resuming a finished sweep runs nothing; one of other arguments is refused, nothing lost
    counted_runs["runs"] = []
    assert _sweep(fmu_dir, part, "--resume") == 0 and counted_runs["runs"] == []
    _same_tables(whole, part)
    other = [a.replace("0.5", "0.4") for a in ARGS]
    assert _sweep(fmu_dir, part, "--resume", args=other) == 1
    assert "not part of this sweep" in capsys.readouterr().err
    _same_tables(whole, part)


def test_an_interrupt_before_the_first_run_leaves_nothing(fmu_dir, tmp_path, capsys, counted_runs):
    out = tmp_path / "new"
    counted_runs["interrupt_at"] = 1
    assert _sweep(fmu_dir, out) == 130
    assert capsys.readouterr().err.strip().splitlines()[-1] == "cosim sweep: interrupted before any run finished"
    assert not out.exists()


@pytest.mark.slow       # three sweeps, one resumed
def test_runs_are_matched_by_their_parameters_not_their_place(fmu_dir, tmp_path, counted_runs):
    """A resumed sweep whose grid lists the values in another order reuses the finished runs."""
    out = tmp_path / "o"
    counted_runs["interrupt_at"] = 3
    assert _sweep(fmu_dir, out) == 130
    done = {r["run_id"]: r for r in read_csv_table(out / JOURNAL)}
    counted_runs.update(runs=[], interrupt_at=None)
    reordered = [a.replace("8.5,17,25.5", "25.5,17,8.5") for a in ARGS]
    assert _sweep(fmu_dir, out, "--resume", args=reordered) == 0
    assert len(counted_runs["runs"]) == 10 and not set(done) & set(counted_runs["runs"])
    rows = read_csv_table(out / "sweep.csv")
    assert [r["plant.M"] for r in rows[::4]] == [25.5, 17.0, 8.5]
    for r in rows:
        if r["run_id"] in done:
            assert r["mean_abs_e"] == done[r["run_id"]]["mean_abs_e"] and r["run"] != done[r["run_id"]]["run"]


HELD_AT = 11             # the finished runs when the interrupt arrives (of 60: 30 masses x 2 trajectories)
#: `python -m l1_pneumatic_cosim ARGS` with Python's own SIGINT handler, even where SIGINT came ignored
SWEEP_WITH_SIGINT = ("import runpy, signal; signal.signal(signal.SIGINT, signal.default_int_handler); "
                     "runpy.run_module('l1_pneumatic_cosim', run_name='__main__', alter_sys=True)")


@pytest.mark.slow
def test_ctrl_c_on_a_pool_keeps_the_finished_runs(fmu_dir, tmp_path):
    """A real SIGINT to the sweep's process group (what Ctrl-C sends) during a 2-process pool.
    The sweep's test hook ($COSIM_SWEEP_TEST_HOLD) holds it after its HELD_AT-th run, with the
    pool's processes alive, until the signal arrives: a sweep that ends before the signal (a
    busy machine) cannot happen."""
    out, held = tmp_path / "s", tmp_path / "held"
    args = ["sweep", "--controller", "pid", "--grid", "plant.M=5:30:30", "--stop", "2", "--workers", "2",
            "--no-progress", "--fmu-dir", str(fmu_dir), "--no-build", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent)}
    env.pop(TEST_HOLD_ENV, None)
    # Python's SIGINT handler in the sweep: a test runner started as a background job passes
    # SIGINT on ignored, and an ignored SIGINT would never reach the sweep's Python. The child sets
    # it itself (a preexec_fn is unsafe in this threaded process: the child could deadlock)
    p = subprocess.Popen([sys.executable, "-c", SWEEP_WITH_SIGINT, *args], start_new_session=True, text=True,
                         env={**env, TEST_HOLD_ENV: f"{HELD_AT}:{held}"},
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    journal = out / JOURNAL
    try:
        deadline = time.monotonic() + 300               # only against a hang: the sweep waits for us
        while not held.exists() and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert held.exists(), f"the sweep did not reach its hold (exit status {p.poll()})"
        assert len(read_csv_table(journal)) == HELD_AT       # the finished runs are in the journal
        os.killpg(p.pid, signal.SIGINT)
        _, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()
    assert p.returncode == 130, err
    assert len(read_csv_table(journal)) == HELD_AT       # every finished run kept, none half-written
    assert err.strip().splitlines()[-1].startswith(f"cosim sweep: interrupted: {HELD_AT} of 60 runs kept in ")
    assert "Traceback" not in err
    done = subprocess.run([sys.executable, "-m", "l1_pneumatic_cosim", *args, "--resume"], env=env, text=True,
                          capture_output=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert f"{HELD_AT} already done, {60 - HELD_AT} to run" in done.stderr
    rows = read_csv_table(out / "sweep.csv")
    assert [r["run"] for r in rows] == list(range(60)) and len({r["run_id"] for r in rows}) == 60


@pytest.mark.slow
def test_sigterm_stops_a_sweep_as_ctrl_c_does(fmu_dir, tmp_path):
    """SIGTERM to the sweep's own process (what `timeout` or a batch scheduler sends) while the
    test hook holds it: interrupted, exit 130, the finished runs kept, nothing staged left behind
    (Python's default would end it at once, leaving staging folders)."""
    out, held = tmp_path / "s", tmp_path / "held"
    args = ["sweep", "--controller", "pid", "--grid", "plant.M=5:30:30", "--stop", "0.5", "--workers", "2",
            "--no-progress", "--fmu-dir", str(fmu_dir), "--no-build", "--out", str(out)]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parent.parent), TEST_HOLD_ENV: f"{HELD_AT}:{held}"}
    p = subprocess.Popen([sys.executable, "-m", "l1_pneumatic_cosim", *args], text=True, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 300               # only against a hang: the sweep waits for us
        while not held.exists() and p.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert held.exists(), f"the sweep did not reach its hold (exit status {p.poll()})"
        p.send_signal(signal.SIGTERM)
        _, err = p.communicate(timeout=300)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    assert p.returncode == 130, err
    assert err.strip().splitlines()[-1].startswith(f"cosim sweep: interrupted: {HELD_AT} of 60 runs kept in ")
    assert len(read_csv_table(out / JOURNAL)) == HELD_AT and "Traceback" not in err
    assert not [q for q in tmp_path.rglob("*") if "staging" in q.name]


def test_pool_processes_leave_ctrl_c_to_the_parent():
    """What keeps a worker's traceback out of an interrupted sweep, wherever the signal finds
    the worker (mid-run or waiting between two runs): SIGINT is ignored in the pool's processes."""
    from l1_pneumatic_cosim.sweep.parallel import map_runs
    assert map_runs(signal.getsignal, [signal.SIGINT] * 4, workers=2, chunksize=1) == [signal.SIG_IGN] * 4


# --- Dask: a lost worker, no worker left --------------------------------------------------------------
#
# The workers are `dask worker` processes started here (they import held_simulate from this file).
# A worker started with $COSIM_TEST_HOLD = "K:FOLDER" finishes its first K runs; every later run
# it starts writes a file in FOLDER (the worker holds a run) and waits there until the worker is
# killed. A test kills a worker when it is known to hold a run, however fast the machine.

HOLD_ENV = "COSIM_TEST_HOLD"
_started_here = itertools.count()


def held_simulate(spec, record=False):
    """The real run, or on a worker started with $COSIM_TEST_HOLD a run held until the worker
    is killed (see above)."""
    hold = os.environ.get(HOLD_ENV)
    if hold:
        finish, _, folder = hold.partition(":")
        if next(_started_here) >= int(finish):
            (Path(folder) / f"{os.getpid()}-{spec.run_id()}").touch()
            deadline = time.monotonic() + 300           # only against a stray worker: it is killed
            while time.monotonic() < deadline:
                time.sleep(0.05)
            raise RuntimeError("a held run was not ended by a kill")
    return sweep_runs.simulate(spec, record)


def _dask_specs(fmu_dir):
    from l1_pneumatic_cosim.loop import Scenario
    from l1_pneumatic_cosim.sweep import expand, parse_grid, sweep_specs
    specs, _ = sweep_specs("pid", expand([parse_grid("plant.M=8:26:8")]), base=Scenario(stop=0.3),
                           fmu_dir=fmu_dir)
    return specs                                          # 16 runs


def _start_workers(address, n, hold=None):
    here = Path(__file__).resolve().parent             # the workers import held_simulate from this file
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(here.parent), str(here)])}
    env.pop(HOLD_ENV, None)
    if hold is not None:
        env[HOLD_ENV] = hold
    return [subprocess.Popen([sys.executable, "-m", "dask", "worker", address, "--no-nanny", "--nthreads", "1",
                              "--no-dashboard"], env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            for _ in range(n)]


@pytest.fixture
def scheduler():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(n_workers=0, dashboard_address=None, silence_logs=50) as cluster:
        workers = []
        yield cluster.scheduler_address, workers
        for w in workers:
            w.kill()
            w.wait()


def _wait_for_workers(address, n):
    import distributed
    with distributed.Client(address, set_as_default=False) as c:
        c.wait_for_workers(n)                          # however long the workers take to start


@pytest.mark.slow
def test_dask_lost_worker_runs_are_retried_once_each(fmu_dir, scheduler, tmp_path):
    """Worker 1 holds every run it gets until it is killed: its runs can only come from worker 0."""
    address, workers = scheduler
    held = tmp_path / "held"
    held.mkdir()
    workers += _start_workers(address, 1) + _start_workers(address, 1, hold=f"0:{held}")
    _wait_for_workers(address, 2)
    specs = _dask_specs(fmu_dir)
    want = sweep_runs.run_grid(specs, workers=1)
    arrived = []

    finished = threading.Event()

    def kill_once_it_holds_a_run():                    # however long that takes: the run waits for the kill
        while not any(held.iterdir()) and not finished.is_set():
            time.sleep(0.01)
        workers[1].kill()                              # a worker process dies while it holds a run
    killer = threading.Thread(target=kill_once_it_holds_a_run, daemon=True)
    killer.start()
    try:
        got = sweep_runs.run_grid(specs, dask=address, simulate=held_simulate, chunksize=1,
                                  on_result=lambda i, row: arrived.append(i))
    finally:
        finished.set()
    killer.join()
    assert any(held.iterdir()), "worker 1 never held a run"
    assert workers[1].wait(timeout=60) != 0
    assert sorted(arrived) == list(range(16))          # every run reported exactly once
    for a, b in zip(want, got):
        assert {k: v for k, v in a.items() if k != "wall_s"} == {k: v for k, v in b.items() if k != "wall_s"}


@pytest.mark.slow
def test_dask_cluster_without_workers_is_reported_in_time(fmu_dir, scheduler, tmp_path):
    """The only worker finishes one run, holds the next, and is killed when the first arrives."""
    from l1_pneumatic_cosim.sweep.parallel import DASK_TIMEOUT, ClusterLost
    address, workers = scheduler
    workers += _start_workers(address, 1, hold=f"1:{tmp_path}")
    _wait_for_workers(address, 1)
    specs = _dask_specs(fmu_dir)
    arrived, killed = [], []

    def on_result(i, row):
        arrived.append(i)
        if len(arrived) == 1:
            workers[0].kill()                          # the last worker goes
            killed.append(time.monotonic())
    with pytest.raises(ClusterLost, match=r"no worker for 2 s \(1 of 16 runs finished\)"):
        sweep_runs.run_grid(specs, dask=address, simulate=held_simulate, chunksize=1, on_result=on_result,
                            dask_timeout=2.0)
    waited = time.monotonic() - killed[0]
    # at least the timeout given; below the default (60 s), which would take at least that long
    # however loaded the machine: no bound here that a slow machine could cross
    assert len(arrived) == 1 and 2.0 <= waited < DASK_TIMEOUT
