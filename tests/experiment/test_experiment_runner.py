"""The task runner: one task judged the same on any executor, retrieval once per front-end,
per-task diagnostics, self-contained picklable inputs."""

from __future__ import annotations

import pickle
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor

import pytest

from deformap.config import Config
from deformap import matching
from deformap.experiment import runner
from deformap.experiment.diagnostics import diagnostic_names, register_diagnostic, unregister_diagnostic
from deformap.experiment.runner import TaskInput, judge_task, run_tasks
from deformap.scheduling import InlineExecutor
from deformap.experiment.summary import method_means
from deformap.methods import method_names, naive, register_method, unregister_method
from deformap.testing.roads import road_pair

CONFIG = Config().replace(pca_dim=16, code_bits=8, seeds=3, keep=2, iterations=2, top_x=(1, 3))


def _task(seed: int, methods: tuple[str, ...] = ("naive", "single", "multiple")) -> TaskInput:
    rp = road_pair(150.0, shape="l", query_range=(0.2, 0.7), descriptor_noise=0.1, seed=seed)
    return TaskInput(id=f"t{seed}", query=rp.query, reference=rp.reference, config=CONFIG, methods=methods,
                     record={"id": f"t{seed}", "scenario": "uncertain"}, seed=seed)


def _quality(result: dict) -> dict:
    keys = ("precision", "recall", "f_measure", "hypotheses", "quality")
    return {m: {k: e[k] for k in keys} for m, e in result["methods"].items()}


def test_a_judged_task_has_every_method_at_every_x() -> None:
    result = judge_task(_task(1))
    assert result["id"] == "t1" and result["task"] == {"id": "t1", "scenario": "uncertain"} and result["seed"] == 1
    assert list(result["methods"]) == ["naive", "single", "multiple"]
    for name, entry in result["methods"].items():
        assert set(entry["f_measure"]) == {"1", "3"}
        assert len(entry["quality"]) == min(3, entry["hypotheses"])
        assert entry["seconds"] >= result["retrieval"]["seconds"]
        assert entry["method_cpu_seconds"] > 0.0
    assert result["methods"]["multiple"]["hypotheses"] == 3 + 2 * 2
    assert result["methods"]["multiple"]["origins"] == {"child": 4, "seed": 3}
    means = method_means([result, result], ["multiple"])["multiple"]
    assert means["median_method_cpu_seconds"] == result["methods"]["multiple"]["method_cpu_seconds"]
    assert result["retrieval"]["seeds"] == 3 and 0.0 <= result["retrieval"]["seed_precision"] <= 1.0
    assert list(result["front_ends"]) == ["paper"]
    assert set(result["diagnostics"]) == set(diagnostic_names())


def test_inputs_are_picklable_and_every_executor_gives_the_same_numbers() -> None:
    tasks = [_task(1), _task(2)]
    assert pickle.loads(pickle.dumps(tasks[0])).query.poses.tobytes() == tasks[0].query.poses.tobytes()
    inline = {r["id"]: _quality(r) for r in run_tasks(tasks, InlineExecutor())}
    with ThreadPoolExecutor(max_workers=2) as pool:
        threads = {r["id"]: _quality(r) for r in run_tasks(tasks, pool, in_flight=1)}
    with ProcessPoolExecutor(max_workers=2) as pool:
        processes = {r["id"]: _quality(r) for r in run_tasks(tasks, pool)}
    assert inline == threads == processes
    assert set(inline) == {"t1", "t2"}


@pytest.fixture()
def exact_method() -> Iterator[str]:
    @register_method("naive-exact", "naive on exhaustive retrieval (test only)", front_end=lambda c: "exact")
    def naive_exact(query, reference, retrieval, config=None):  # noqa: ANN001, ANN202
        return naive(query, reference, retrieval, config)

    try:
        yield "naive-exact"
    finally:
        unregister_method("naive-exact")


def test_retrieval_runs_once_per_distinct_front_end(exact_method: str, monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[str] = []
    real = matching.run_retrieval

    def counting(front_end, *args):  # noqa: ANN001, ANN202
        calls.append(front_end)
        return real(front_end, *args)

    monkeypatch.setattr(matching, "run_retrieval", counting)
    result = judge_task(_task(3, ("naive", "single", exact_method, "multiple")))
    assert calls == ["paper", "exact"]
    assert list(result["front_ends"]) == ["paper", "exact"]
    assert result["methods"][exact_method]["front_end"] == "exact"
    assert result["methods"]["single"]["front_end"] == "paper"
    assert result["retrieval"] == result["front_ends"]["paper"]


def test_a_registered_diagnostic_lands_in_every_result() -> None:
    @register_diagnostic("top_scores")
    def top_scores(judged):  # noqa: ANN001, ANN202
        return {m: (r[0].score if len(r) else None) for m, r in judged.ranked.items()}

    try:
        result = judge_task(_task(1, ("naive",)))
    finally:
        unregister_diagnostic("top_scores")
    assert result["diagnostics"]["top_scores"]["naive"] == result["methods"]["naive"]["top"]["score"]


def test_an_exception_reaches_the_caller_and_cancels_the_rest() -> None:
    judged: list[str] = []

    def flaky(task: TaskInput) -> dict:
        judged.append(task.id)
        if task.id == "t2":
            raise RuntimeError("boom")
        return {"id": task.id}

    tasks = (TaskInput(id=f"t{k}", query=None, reference=None, config=CONFIG, methods=()) for k in range(1, 6))  # type: ignore[arg-type]
    with pytest.raises(RuntimeError, match="boom"):
        list(run_tasks(tasks, InlineExecutor(), in_flight=1, judge_fn=flaky))
    assert judged == ["t1", "t2"]  # nothing after the failing task was started


def test_every_registered_method_by_default_in_the_demo_inputs() -> None:
    from deformap.demo import Task, task_input

    rp = road_pair(120.0, seed=4)
    inp = task_input(Task(id=0, query=rp.query, reference=rp.reference, covisible_query_poses=1), CONFIG)
    assert inp.methods == method_names()


def test_the_index_is_built_once_per_reference_map_across_tasks(monkeypatch: pytest.MonkeyPatch) -> None:
    # Two scenarios of one session pair: the same reference descriptors under two map names.
    from deformap.retrieval import registry as registry_module
    from deformap.retrieval.cache import IndexCache

    spec = registry_module.get_front_end("paper")
    builds: list[str] = []

    def counting(descriptors, config, name):  # noqa: ANN001, ANN202
        builds.append(name)
        return spec.build(descriptors, config, name)

    monkeypatch.setitem(registry_module._REGISTRY, "paper", spec.__class__(spec.name, spec.description, counting))
    monkeypatch.setattr(runner, "INDEX_CACHE", IndexCache())
    first = _task(4)
    second = TaskInput(id="t4-precise", query=first.query, reference=first.reference.replace(name="other"),
                       config=CONFIG, methods=first.methods, record={"id": "t4-precise"}, seed=4)
    other = _task(5)  # different descriptors: a build of its own
    results = list(run_tasks([first, second, other], InlineExecutor()))
    assert builds == [first.reference.name, other.reference.name]
    assert runner.INDEX_CACHE.builds == 2 and runner.INDEX_CACHE.hits == 1
    by_id = {r["id"]: r for r in results}
    assert _quality(by_id["t4"]) == _quality(by_id["t4-precise"])  # reuse changes no answer
    fresh = judge_task(_task(4))  # now a hit as well, and the same numbers as the first build
    assert _quality(fresh) == _quality(by_id["t4"]) and len(builds) == 2
