"""A grid on a cluster: a lost node costs no run, +T runs need no shared file system, and the
local default never attaches to a cluster it was not given."""

from __future__ import annotations

import contextlib
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

from hdreprel.grids.experiment import Outcome, RunSpec, execute, final_networks
from hdreprel.grids.grid import load_grid
from hdreprel.runs.folder import LOCK_FILE
from hdreprel.train_flags import config_arguments

GRID = """
[grid]
agents = ["hdreprel"]
seeds = [0, 1]

[train]
eval_every = 500
eval_episodes = 1
checkpoint_every = 250
learning_starts = 250

[tasks.t1]
domain = "taxi"
task = "1"
steps = 1000
why = "long enough to lose a node in the middle"

[tasks.t2]
from = "t1"
domain = "taxi"
task = "2"
steps = 300
why = "a +T run: its source's networks come through the object store"
"""


def _grid(tmp_path: Path, text: str = GRID) -> Path:
    path = tmp_path / "grid.toml"
    path.write_text(text)
    return path


def _experiment(grid: Path, out: Path, *extra: str) -> subprocess.Popen[str]:
    env = {k: v for k, v in os.environ.items() if k != "RAY_ADDRESS"}
    results = out.with_name(out.name + "-results")
    command = [sys.executable, "-m", "hdreprel.cli", "experiment", str(grid), "--out", str(out),
               "--results", str(results), "--quiet", *extra]  # fmt: skip
    return subprocess.Popen(command, stderr=subprocess.PIPE, text=True, env=env)


def _metrics(out: Path, names: list[str]) -> dict[str, bytes]:
    return {n: (out / n / "metrics.csv").read_bytes() for n in names}


def _trainer(folder: Path) -> int | None:
    """The pid of the process training the run in ``folder`` (its lock file names it)."""
    try:
        return int((folder / LOCK_FILE).read_text())
    except (OSError, ValueError):
        return None


def _parent(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def test_a_lost_node_costs_no_run(tmp_path: Path) -> None:
    from ray.cluster_utils import Cluster

    grid = _grid(tmp_path, GRID.split("[tasks.t2]")[0])  # two runs: one on each node
    names = [r.name for r in load_grid(grid).runs]
    cluster = Cluster(initialize_head=True, head_node_args={"num_cpus": 1})
    try:
        worker = cluster.add_node(num_cpus=1)
        cluster.wait_for_nodes()
        faulty = tmp_path / "faulty"
        run = _experiment(grid, faulty, "--address", cluster.address)
        paused: dict[int, int] = {}  # trainer pid: the pid of its Ray worker
        try:
            # both runs train, one on each node: each trainer is paused at its first
            # checkpoint, so that neither can finish before the worker node goes, however
            # far apart the two started
            deadline = time.monotonic() + 300
            while len(paused) < len(names):
                assert run.poll() is None, run.communicate()[1]
                assert time.monotonic() < deadline, "no checkpoints"
                for n in names:
                    pid = _trainer(faulty / n)
                    first = faulty / n / "checkpoints" / "step_250.pt"
                    if pid is not None and pid not in paused and first.exists():
                        os.kill(pid, signal.SIGSTOP)
                        paused[pid] = _parent(pid)
                time.sleep(0.05)
            cluster.remove_node(worker, allow_graceful=False)
            # the lost node's Ray worker dies, and its paused trainer is sent SIGTERM
            while not any(_parent(pid) != worker_pid for pid, worker_pid in paused.items()):
                assert time.monotonic() < deadline, "the lost node's Ray worker lives on"
                time.sleep(0.1)
            for pid in paused:
                os.kill(pid, signal.SIGCONT)
            _, err = run.communicate(timeout=600)
        finally:
            for pid in paused:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGCONT)
            run.kill()
        assert run.returncode == 0, err
        assert "2 finished of 2 runs" in err
    finally:
        cluster.shutdown()
    # the same grid with no fault, on a local cluster of its own: the same curves
    clean = tmp_path / "clean"
    again = _experiment(grid, clean, "--num-cpus", "2")
    _, err = again.communicate(timeout=600)
    assert again.returncode == 0, err
    assert _metrics(faulty, names) == _metrics(clean, names)
    resumed = [n for n in names if "--resume" in (faulty / f"{n}.log").read_text()]
    assert len(resumed) == 1  # the run of the lost node went on from its checkpoint


def test_a_transfer_run_starts_from_networks_that_came_through_the_object_store(
    tmp_path: Path,
) -> None:
    grid = load_grid(_grid(tmp_path, GRID.replace("steps = 1000", "steps = 500")))
    source_run, transfer_run = grid.run("t1/hdreprel-s0"), grid.run("t2/hdreprel-s0")
    here = tmp_path / "here"
    source = execute(
        RunSpec(source_run.name, str(here / source_run.name), str(here / "s.log"),
                source_run.config.to_json(), feeds_transfer=True)
    )  # fmt: skip
    assert source.status == "finished", source.message
    assert set(source.networks) == {"config.json", "checkpoints/latest.pt"}
    assert source.networks == final_networks(here / source_run.name)
    # elsewhere, with no path to the source's folder: only the networks the Outcome carries
    there = tmp_path / "there"
    shipped = Outcome(source.name, "finished", networks=source.networks)
    spec = RunSpec(transfer_run.name, str(there / transfer_run.name), str(there / "t.log"),
                   transfer_run.config.to_json(), transfer=True)  # fmt: skip
    (here / source_run.name).rename(tmp_path / "gone")
    done = execute(spec, shipped)
    assert done.status == "finished", done.message
    assert "--from" in (there / "t.log").read_text()
    assert [p.name for p in (there / "t2").iterdir()] == ["hdreprel-s0"]  # the copy is gone
    # the same as a +T run from the folder itself
    (tmp_path / "gone").rename(here / source_run.name)
    folder = tmp_path / "direct"
    subprocess.run(
        [sys.executable, "-m", "hdreprel.cli", "train", "--out", str(folder), "--quiet",
         "--from", str(here / source_run.name),
         *config_arguments(transfer_run.config)],
        check=True, capture_output=True,
    )  # fmt: skip
    shipped_run = there / transfer_run.name
    assert (folder / "metrics.csv").read_bytes() == (shipped_run / "metrics.csv").read_bytes()


def test_a_transfer_run_whose_source_networks_are_gone_is_skipped(tmp_path: Path) -> None:
    grid = load_grid(_grid(tmp_path))
    run = grid.run("t2/hdreprel-s0")
    spec = RunSpec(run.name, str(tmp_path / run.name), str(tmp_path / "t.log"),
                   run.config.to_json(), transfer=True)  # fmt: skip
    outcome = execute(spec, Outcome("t1/hdreprel-s0", "finished"))
    assert outcome.status == "skipped" and "final networks are not there" in outcome.message
    assert not (tmp_path / run.name).exists()


def test_the_local_default_never_attaches_to_a_running_cluster(tmp_path: Path) -> None:
    # a cluster started with `ray start`, with no CPU: a grid that attached to it would wait
    # for a CPU forever (ray.init with no address finds it through /tmp/ray)
    log = tmp_path / "ray-start.log"
    with open(log, "w") as out:
        head = subprocess.Popen(
            [str(Path(sys.executable).with_name("ray")), "start", "--head", "--block",
             "--num-cpus", "0", "--include-dashboard", "false", "--port", "0"],
            stdout=out, stderr=subprocess.STDOUT, start_new_session=True,
        )  # fmt: skip
    try:
        address_file = Path("/tmp/ray/ray_current_cluster")
        deadline = time.monotonic() + 120
        while True:
            found = re.search(r"--address='([^']+)'", log.read_text())
            if found and address_file.exists() and address_file.read_text().strip() == found[1]:
                break
            assert head.poll() is None and time.monotonic() < deadline, log.read_text()
            time.sleep(0.5)
        one_run = GRID.split("[tasks.t2]")[0].replace("1000", "300").replace("[0, 1]", "[0]")
        done = _experiment(_grid(tmp_path, one_run), tmp_path / "runs", "--num-cpus", "1")
        _, err = done.communicate(timeout=300)
        assert done.returncode == 0, err
        assert "1 finished of 1 runs" in err
    finally:
        os.killpg(head.pid, signal.SIGTERM)  # --block stops the whole cluster with it
        head.wait(timeout=120)
