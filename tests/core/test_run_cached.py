"""consensus_env.backends.run_cached: one JSON file per task, reused when it was made from the
same task, recomputed otherwise; the results do not depend on the backend or the workers."""

import json
import math
import operator

import pytest

from consensus_env import backends


class Counting:
    """``fn`` that records the tasks it was called with (run in this process: ``workers=1``)."""

    def __init__(self):
        self.calls = []

    def __call__(self, task):
        self.calls.append(task)
        return {"square": task["x"] ** 2, **({"extra": task["extra"]} if "extra" in task else {})}


def _tasks(*xs):
    return {f"t{x}": {"x": x} for x in xs}


def test_first_run_computes_every_task_and_writes_task_and_result(tmp_path):
    fn, done = Counting(), []
    results, computed = backends.run_cached(
        fn, _tasks(3, 1, 2), tmp_path / "c", workers=1, on_done=lambda n, r: done.append((n, r))
    )
    assert list(results) == ["t3", "t1", "t2"] and results["t3"] == {"square": 9}
    assert computed == ["t3", "t1", "t2"] and done == [(n, results[n]) for n in computed]
    assert json.loads((tmp_path / "c" / "t1.json").read_text()) == {"task": {"x": 1}, "result": {"square": 1}}
    assert (tmp_path / "c" / "t1.json").read_text().endswith("}\n")


def test_a_rerun_reuses_and_recomputes_only_changed_missing_or_broken_files(tmp_path):
    out = tmp_path / "c"
    backends.run_cached(Counting(), _tasks(1, 2, 3, 4, 5), out, workers=1)
    (out / "t2.json").unlink()
    (out / "t3.json").write_text('{"task": {"x": 3}, "resu')  # a half-written file
    (out / "t4.json").write_text("[1, 2]")  # not this layout
    tasks = _tasks(1, 2, 3, 4, 5)
    tasks["t5"] = {"x": 5, "y": 0}  # the task changed
    fn = Counting()
    results, computed = backends.run_cached(fn, tasks, out, workers=1)
    assert computed == ["t2", "t3", "t4", "t5"] and fn.calls == [tasks[n] for n in computed]
    assert results == {f"t{x}": {"square": x * x} for x in (1, 2, 3, 4, 5)}
    fn = Counting()
    assert backends.run_cached(fn, tasks, out, workers=1) == (results, []) and fn.calls == []


def test_send_gives_the_worker_what_the_file_does_not_hold(tmp_path):
    fn = Counting()
    results, _ = backends.run_cached(
        fn, _tasks(2), tmp_path, send=lambda name, task: {**task, "extra": name}, workers=1
    )
    assert fn.calls == [{"x": 2, "extra": "t2"}] and results["t2"] == {"square": 4, "extra": "t2"}
    assert json.loads((tmp_path / "t2.json").read_text())["task"] == {"x": 2}
    assert backends.run_cached(fn, _tasks(2), tmp_path, workers=1)[1] == []  # the saved task is the plain one


def test_a_layout_of_its_own(tmp_path):
    """The benchmark's layout: the file is the result, which names its settings."""

    def fn(task):
        return {"settings": task, "value": math.sqrt(task["x"])}

    kw = dict(pack=lambda task, result: result, unpack=lambda task, data: data if data["settings"] == task else None)
    results, computed = backends.run_cached(fn, _tasks(4, 9), tmp_path, workers=1, **kw)
    assert json.loads((tmp_path / "t9.json").read_text()) == {"settings": {"x": 9}, "value": 3.0}
    assert backends.run_cached(fn, _tasks(4, 9), tmp_path, workers=1, **kw) == (results, [])
    assert backends.run_cached(fn, {"t4": {"x": 16}}, tmp_path, workers=1, **kw)[1] == ["t4"]


def test_json_options_apply_to_the_files(tmp_path):
    with pytest.raises(ValueError, match="Out of range float"):
        backends.run_cached(lambda t: float("nan"), {"a": 1}, tmp_path, json_kwargs={"allow_nan": False}, workers=1)
    assert not (tmp_path / "a.json").exists()


def test_one_task_object_under_two_names(tmp_path):
    task = {"x": 7}
    results, computed = backends.run_cached(Counting(), {"a": task, "b": task}, tmp_path, workers=1)
    assert sorted(computed) == ["a", "b"] and results == {"a": {"square": 49}, "b": {"square": 49}}


def test_a_process_pool_writes_what_one_process_writes(tmp_path):
    tasks = {f"n{k}": k for k in range(5)}
    one = backends.run_cached(operator.neg, tasks, tmp_path / "one", workers=1)
    two = backends.run_cached(operator.neg, tasks, tmp_path / "two", workers=2)
    assert one[0] == two[0] == {f"n{k}": -k for k in range(5)} and sorted(two[1]) == sorted(tasks)
    for name in tasks:
        assert (tmp_path / "one" / f"{name}.json").read_bytes() == (tmp_path / "two" / f"{name}.json").read_bytes()


def test_bad_backend_options_are_refused_before_anything_is_read(tmp_path):
    with pytest.raises(ValueError, match="backend must be one of"):
        backends.run_cached(operator.neg, {"a": 1}, tmp_path / "c", backend="slurm")
    with pytest.raises(ValueError, match="workers must be None or a positive integer, got 0"):
        backends.run_cached(operator.neg, {"a": 1}, tmp_path / "c", workers=0)
    assert not (tmp_path / "c").exists()
