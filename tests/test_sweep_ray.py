"""The sweep on a real local Ray instance (started and shut down here): rows stream back from Ray tasks
that import this checkout's code, and a task whose worker dies is retried by Ray once, then recorded."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ["RAY_USAGE_STATS_ENABLED"] = "0"
ray = pytest.importorskip("ray")

from app.cli import build_parser  # noqa: E402
from app.studies.sweep.command import tasks_from_args  # noqa: E402
from app.studies.sweep.ray_pool import RayPool  # noqa: E402
from app.studies.sweep.worker import CRASH_ENV  # noqa: E402
from controllers import CONTROLLER_NAMES  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory: pytest.TempPathFactory):
    # Ray starts without this session's PYTHONPATH and away from the checkout (its workers would put the
    # driver's directory on sys.path), so that only the pool's runtime_env can point them at this checkout:
    # where another copy of the package is installed, they would otherwise import that one.
    saved, cwd = os.environ.pop("PYTHONPATH", None), os.getcwd()
    os.chdir(tmp_path_factory.mktemp("elsewhere"))
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    finally:
        os.chdir(cwd)
        if saved is not None:
            os.environ["PYTHONPATH"] = saved
    yield
    ray.shutdown()


def test_ray_sweep_streams_rows_and_records_a_dead_worker(local_ray, monkeypatch: pytest.MonkeyPatch) -> None:
    tasks = tasks_from_args(build_parser().parse_args(["sweep", "--out", "unused", "--goals", "random:2",
                                                       "--duration", "0.5", "--seed", "5"]))  # fmt: skip
    doomed = tasks[2].key
    monkeypatch.setenv(CRASH_ENV, doomed)  # handed to the tasks in their runtime_env
    pool = RayPool(None, 2, list(CONTROLLER_NAMES))
    rows: list[dict] = []
    try:
        pool.start()
        assert pool.run(tasks, rows.append) is True
    finally:
        pool.close()
    assert ray.is_initialized()  # the pool used the instance it found and left it running
    by_key = {r["key"]: r for r in rows}
    assert len(tasks) == 8 and len(rows) == 8 and set(by_key) == {t.key for t in tasks}
    assert by_key[doomed]["status"] == "error" and "died" in by_key[doomed]["error"]
    ok = [r for k, r in by_key.items() if k != doomed]
    assert all(r["status"] == "ok" and r["steps"] == 500 and r["run_key"] == r["key"] for r in ok)
    assert all(r["worker.code"] == str(ROOT) and r["worker.pid"] != os.getpid() for r in ok)
    assert {r["controller"] for r in ok} | {by_key[doomed]["spec.controller"]} == set(CONTROLLER_NAMES)
