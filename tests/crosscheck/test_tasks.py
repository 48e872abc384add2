"""Independent cross-check runs in worker processes (``crosscheck.scenarios.run_tasks``)."""

from __future__ import annotations

import math

import pytest

from crosscheck import scenarios as sc
from native_model.errors import NumericalError


def _fails(x):
    raise NumericalError(f"deliberate failure at {x}")


def test_worker_processes_give_the_results_of_the_serial_run_by_key():
    tasks = {("a", float(k)): (math.comb, (20 + k, 7)) for k in range(5)}
    lines = []
    serial = sc.run_tasks(tasks, jobs=1, progress=lines.append)
    parallel = sc.run_tasks(sc.longest_first(tasks), jobs=2, progress=lines.append)
    assert parallel == serial == {k: math.comb(*args) for k, (_, args) in tasks.items()}
    assert len(lines) == 10 and all(" done (" in line for line in lines)


def test_a_failing_task_fails_the_run_with_its_error():
    tasks = {("ok",): (math.comb, (5, 2)), ("bad",): (_fails, (1.5,))}
    for jobs in (1, 2):
        with pytest.raises(NumericalError, match="deliberate failure at 1.5"):
            sc.run_tasks(tasks, jobs=jobs, progress=lambda m: None)


def test_the_longest_tasks_start_first():
    keys = [("native steady cycle", 398.0, "none"), ("closed loop, native plant", "dynamic"),
            ("Exudyn steady cycle", 600.0), ("Exudyn steady cycle", 100.0), ("frozen frequencies",)]
    order = list(sc.longest_first({k: (None, ()) for k in keys}))
    assert order[0] == ("closed loop, native plant", "dynamic")
    assert order.index(("Exudyn steady cycle", 600.0)) < order.index(("Exudyn steady cycle", 100.0))
    assert order[-1] == ("native steady cycle", 398.0, "none")
