"""FMUs loaded from several threads at once (a Dask worker with several threads keeps instance
sets per thread): fmpy loads a library with the process's working directory changed to the
library's folder and back, so the master's loads take turns and put the working directory back,
also when a load fails (l1_pneumatic_cosim.master.instance.fmpy_loading). The model descriptions,
validated by lxml against the XML Schema, are read one thread at a time as well
(l1_pneumatic_cosim.master.instance.read_description)."""
from __future__ import annotations

import os
import threading
import time

import fmpy.fmi1
import pytest

from l1_pneumatic_cosim.errors import CosimError
from l1_pneumatic_cosim.master import instance
from l1_pneumatic_cosim.master.instance import FMUInstance


@pytest.fixture
def watched_loads(monkeypatch):
    """fmpy's LoadLibrary wrapped: each call records whether the loading lock is held, the
    working directory fmpy set, and how many loads were inside at once (the wrapper lingers a
    little so that loads without the lock would overlap)."""
    record = {"locked": [], "cwd": [], "inside": 0, "most": 0}
    guard = threading.Lock()
    real = fmpy.fmi1.cdll.LoadLibrary

    def load(path):
        with guard:
            record["inside"] += 1
            record["most"] = max(record["most"], record["inside"])
            record["locked"].append(instance._LOADING.locked())
            record["cwd"].append(os.getcwd())
        try:
            time.sleep(0.02)
            return real(path)
        finally:
            with guard:
                record["inside"] -= 1
    monkeypatch.setattr(fmpy.fmi1.cdll, "LoadLibrary", load)
    return record


def in_threads(make, n: int) -> tuple[list, list]:
    """make(i) for i < n, each in a thread of its own, all started before any is joined:
    (what they made, what they raised)."""
    made, errors = [], []

    def run(i):
        try:
            made.append(make(i))
        except Exception as e:  # noqa: BLE001 - reported by the caller
            errors.append(e)
    threads = [threading.Thread(target=run, args=(i,)) for i in range(n)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return made, errors


def test_loads_from_several_threads_take_turns_and_leave_the_working_directory(plant_fmu, l1_fmu, watched_loads,
                                                                                tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    made, errors = in_threads(lambda i: FMUInstance(f"r{i}", plant_fmu if i % 2 else l1_fmu), 4)
    for m in made:
        m.close()
    assert not errors and len(made) == 4
    assert watched_loads["locked"] == [True] * 4 and watched_loads["most"] == 1
    assert all(cwd != str(tmp_path) for cwd in watched_loads["cwd"])    # fmpy did move, inside the lock
    assert os.getcwd() == str(tmp_path)


def test_a_load_that_fails_leaves_the_working_directory_as_it_was(plant_fmu, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)

    def refuse(path):
        raise OSError("not loadable here")
    monkeypatch.setattr(fmpy.fmi1.cdll, "LoadLibrary", refuse)
    with pytest.raises(CosimError, match="cannot load PneumaticActuator.fmu"):
        FMUInstance("plant", plant_fmu)
    # fmpy left the process in the library's folder, which the failed instance then deleted
    assert os.getcwd() == str(tmp_path)
    assert not instance._LOADING.locked()


def test_model_descriptions_from_several_threads_are_read_one_at_a_time(plant_fmu, l1_fmu, monkeypatch):
    """Every read happens with the reading lock held (two schema validations at once once left a
    Dask worker thread spinning in libxml2), and the descriptions come out whole."""
    held = []
    real = instance.read_model_description

    def read(path, *args, **kwargs):
        held.append(instance._READING.locked())
        return real(path, *args, **kwargs)
    monkeypatch.setattr(instance, "read_model_description", read)
    made, errors = in_threads(lambda i: instance.FMUDescription(f"r{i}", plant_fmu if i % 2 else l1_fmu), 6)
    assert not errors and len(made) == 6 and held == [True] * 6
    assert {d.model_name for d in made} == {"PneumaticActuator", "L1FuzzyController"}
    assert not instance._READING.locked()
