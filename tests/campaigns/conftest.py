"""Fixtures of the campaign tests: a closed-form test scenario whose runs can raise, hang or
kill their process, and a Dask cluster started as separate processes on localhost."""

import os
import socket
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pytest.importorskip("pyarrow")

SCENARIO_MODULE = "campaign_test_scenarios.closed_form"
SCENARIO = textwrap.dedent('''
    """A stand-in scenario for the campaign tests: a closed form instead of a closed loop."""
    import os
    import time
    from dataclasses import dataclass

    import numpy as np

    from drake_mpfc.scenarios.base import Result


    @dataclass(frozen=True)
    class Config:
        x0: tuple[float, float] = (0.0, 0.0)
        fault: str = "none"
        """none, raise, hang (sleeps 10 min) or exit (os._exit(3))."""
        noise: float = 0.0
        seed: int = 0

        def __post_init__(self):
            if self.fault not in ("none", "raise", "hang", "exit"):
                raise ValueError(f"unknown fault {self.fault!r}")


    def run(config, out_dir=None, duration=None, progress=True):
        if config.fault == "raise":
            raise RuntimeError("deliberate failure of the test scenario")
        if config.fault == "hang":
            time.sleep(600)
        if config.fault == "exit":
            os._exit(3)
        start = time.perf_counter()
        error = float(np.hypot(*config.x0))
        noisy = error + config.noise * np.random.default_rng(config.seed).normal()
        return Result({"final_path_error": noisy,
                       "path_end_time": None if config.x0[0] > 1.5 else 1.0 + config.x0[1],
                       "solver": {"failures": int(config.x0[0] > 0.5),
                                  "solve_ms_median": 1e3 * (time.perf_counter() - start)},
                       "seed": config.seed})
''')


@pytest.fixture(scope="session")
def scenario_path(tmp_path_factory):
    """A folder holding `SCENARIO_MODULE`, on sys.path and on the workers' PYTHONPATH."""
    folder = tmp_path_factory.mktemp("scenario")
    package, name = SCENARIO_MODULE.split(".")
    (folder / package).mkdir()
    (folder / package / "__init__.py").write_text("")
    (folder / package / f"{name}.py").write_text(SCENARIO)
    sys.path.insert(0, str(folder))
    old = os.environ.get("PYTHONPATH")
    os.environ["PYTHONPATH"] = os.pathsep.join([str(folder)] + ([old] if old else []))
    yield folder
    sys.path.remove(str(folder))
    if old is None:
        del os.environ["PYTHONPATH"]
    else:
        os.environ["PYTHONPATH"] = old


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def dask_cluster(scenario_path):
    """`dask scheduler` and two `dask worker` processes on localhost (stopped afterwards);
    yields the scheduler's address."""
    from distributed import Client

    package_root = str(Path(__file__).resolve().parents[2])
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        [package_root, os.environ["PYTHONPATH"]]))
    address = f"tcp://127.0.0.1:{_free_port()}"
    dask = str(Path(sys.executable).with_name("dask"))
    procs = [subprocess.Popen([dask, "scheduler", "--host", "127.0.0.1", "--port",
                               address.rsplit(":", 1)[1], "--no-dashboard"], env=env,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        time.sleep(1.0)
        for _ in range(2):
            procs.append(subprocess.Popen(
                [dask, "worker", address, "--nthreads",
                 "1", "--nworkers", "1", "--no-dashboard"], env=env,
                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for proc in reversed(procs):
            proc.terminate()
        for proc in reversed(procs):
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
