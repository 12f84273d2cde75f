"""The executor registry and the bench settings that choose one: names, addresses,
the command line and config.json round trip, a registered executor."""

from __future__ import annotations

import socket
from dataclasses import dataclass
from typing import ClassVar

import pytest

from dfm2.cli import build_parser, main
from dfm2.eval.common.cli import SuiteDefaults, suite_settings
from dfm2.eval.common.executors import (
    EXECUTORS,
    ExecutorKind,
    ProcessExecutor,
    check_executor,
    open_executor,
    register_executor,
    shared_executor,
)
from dfm2.eval.common.run_config import RunConfig
from dfm2.eval.warehouse.bench import BenchConfig, config_from_file, run_config


@dataclass(frozen=True)
class Settings:
    executor: str = "process"
    address: str | None = None
    workers: int = 1


@pytest.mark.parametrize(
    ("settings", "message"),
    [
        (Settings("nope"), r"^executor: unknown executor 'nope'; known: \['process', 'ray'"),
        (Settings(address="auto"), r"^address: the 'process' executor runs on this machine only"),
        (Settings("ray", address=""), r"^address: must be a non-empty string"),
        (Settings("ray", address=6379), r"^address: must be a non-empty string"),
    ],
)
def test_executor_settings_are_checked_by_name(settings: Settings, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        check_executor(settings)


def test_bench_configs_refuse_a_bad_executor_naming_it() -> None:
    with pytest.raises(ValueError, match="^executor: unknown executor 'dask'"):
        BenchConfig(trials=1, executor="dask")
    with pytest.raises(ValueError, match="a cluster address needs executor 'ray'"):
        BenchConfig(trials=1, address="10.0.0.1:6379")
    assert BenchConfig(trials=1, executor="ray", address="auto").address == "auto"


def test_the_cli_refuses_an_unknown_executor(capsys) -> None:
    assert main(["bench", "--executor", "nope", "--trials", "1"]) == 2
    assert "executor: unknown executor 'nope'" in capsys.readouterr().err


def test_the_executor_is_a_setting_and_the_address_this_machines(tmp_path) -> None:
    parse = build_parser().parse_args
    defaults = SuiteDefaults(trials=1, methods=("dfm2",), resolution="64x48")
    given = suite_settings(
        parse(["bench", "--executor", "ray", "--address", "auto"]), defaults, {"dfm2"}
    )
    assert (given["executor"], given["address"]) == ("ray", "auto")
    saved = run_config(BenchConfig(trials=1, methods=("dfm2",), executor="ray", address="auto"))
    assert saved.settings["executor"] == "ray" and saved.settings["address"] == "auto"
    saved.write(tmp_path)
    saved = RunConfig.read(tmp_path, "bench warehouse")
    again = suite_settings(parse(["bench"]), defaults, {"dfm2"}, saved)
    assert (again["executor"], again["address"]) == ("ray", None)
    config = config_from_file(saved, **again)
    assert (config.executor, config.address) == ("ray", None)


class Recording:
    """An executor of this test: runs work units here and records them."""

    parallel = False
    opened: ClassVar[list[tuple[int, int | None, str | None]]] = []

    def __init__(self, workers: int, pool_size: int | None, address: str | None) -> None:
        Recording.opened.append((workers, pool_size, address))

    def __enter__(self) -> Recording:
        return self

    def __exit__(self, *exc: object) -> None:
        pass

    def map(self, fn, *iterables):
        return [fn(*a) for a in zip(*iterables, strict=True)]

    def run(self, job, jobs, progress=None, lost=None):
        return [r for args in jobs for r in job(*args, report=progress)]


def _double(method: str, trials: tuple[int, ...], *, report=None) -> list[tuple[str, int]]:
    out = [(method, 2 * t) for t in trials]
    for r in out:
        if report is not None:
            report(r)
    return out


def test_a_registered_executor_is_chosen_by_name_and_shared_across_runs() -> None:
    register_executor("recording", ExecutorKind(Recording, takes_address=True))
    try:
        with pytest.raises(ValueError, match="already registered"):
            register_executor("recording", ExecutorKind(Recording))
        settings = Settings("recording", address="here", workers=3)
        check_executor(settings)
        Recording.opened.clear()
        with open_executor(settings, 2) as ex:
            seen: list = []
            assert ex.run(_double, [("a", (1, 2))], seen.append) == [("a", 2), ("a", 4)]
            assert seen == [("a", 2), ("a", 4)]
        with shared_executor("recording", 3, "here") as shared:
            for _ in range(2):  # two runs, one executor
                with open_executor(settings) as ex:
                    assert ex is shared
        assert Recording.opened == [(3, 2, "here"), (3, None, "here")]
    finally:
        del EXECUTORS["recording"]


def test_the_process_executor_refuses_an_address_and_runs_inline_without_a_pool() -> None:
    with pytest.raises(ValueError, match="^address: the process executor runs on this machine"):
        ProcessExecutor(2, address="auto")
    with ProcessExecutor(1) as ex:
        assert not ex.parallel
        assert ex.run(_double, [("b", (3,))]) == [("b", 6)]


def test_an_unreachable_cluster_is_refused_naming_the_address() -> None:
    from dfm2.eval.common.ray_executor import RayExecutor

    with socket.socket() as s:  # a port nothing listens on: bound, never listening
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
        with pytest.raises(
            ValueError, match=rf"^address: no Ray cluster answers at '127.0.0.1:{port}'"
        ):
            RayExecutor(2, address=f"127.0.0.1:{port}").__enter__()
