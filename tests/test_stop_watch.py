"""A signal ends a run within seconds even while its main thread sits in one long call that
Python's signal handlers cannot interrupt (a huge torch update or allocation; here, a user
environment's step blocked in C): the run keeps its last checkpoint and resumes from it."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from hdreprel.paths import domains_dir
from hdreprel.runs.loop import STOP_GRACE

TINY = [
    "--task", "1", "--steps", "600", "--collect-steps", "100", "--learning-starts", "128",
    "--batch-size", "32", "--buffer-size", "2000", "--eval-every", "300",
    "--eval-episodes", "2", "--checkpoint-every", "300", "--epsilon-decay-steps", "600",
    "--hidden", "32", "32", "--channels", "4", "8", "--quiet",
]  # fmt: skip

STUCK_ENV = '''
import ctypes
import os
from pathlib import Path

from hdreprel.envs.taxi import HybridTaxiEnv


class StuckTaxiEnv(HybridTaxiEnv):
    """Taxi, but once the file named by $STUCK_AFTER exists, a step never ends: it blocks in
    C (libc's sleep, called with the GIL released, where no Python signal handler runs)."""

    def step(self, action):
        armed = os.environ.get("STUCK_AFTER")
        if armed and Path(armed).exists():
            Path(armed).with_suffix(".stuck").touch()
            while True:  # a signal ends libc's sleep; the step goes on blocking
                ctypes.CDLL(None).sleep(3600)
        return super().step(action)
'''


def stuck_taxi(folder: Path) -> Path:
    """taxi.pl in ``folder`` with an environment that can be made to block inside a step."""
    (folder / "code").mkdir(parents=True)
    (folder / "code" / "stuck_taxi.py").write_text(STUCK_ENV)
    pl = folder / "stuck.pl"
    pl.write_text((domains_dir() / "taxi.pl").read_text())
    toml = (domains_dir() / "taxi.toml").read_text()
    toml = toml.replace(
        'entry_point = "hdreprel.envs.taxi:HybridTaxiEnv"',
        'entry_point = "stuck_taxi:StuckTaxiEnv"\npython_path = "code"',
    )
    pl.with_suffix(".toml").write_text(toml)
    return pl


def train(argv: list[str], env: dict[str, str] | None = None) -> subprocess.Popen[str]:
    return subprocess.Popen(
        [sys.executable, "-m", "hdreprel.cli", "train", *argv],
        stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip


def test_a_signal_inside_a_blocked_step_ends_the_run_at_once(tmp_path: Path) -> None:
    """SIGTERM here; SIGINT takes the same path (the second test sends it)."""
    signum = signal.SIGTERM
    pl = stuck_taxi(tmp_path / "domain")
    out = tmp_path / "run"
    latest = out / "checkpoints" / "latest.pt"
    env = {**os.environ, "STUCK_AFTER": str(latest)}
    child = train(["--domain", str(pl), "--out", str(out), *TINY], env=env)
    deadline = time.monotonic() + 300
    while not latest.with_suffix(".stuck").exists():
        assert child.poll() is None, child.communicate()[1]
        assert time.monotonic() < deadline, "the run never reached its blocking step"
        time.sleep(0.1)
    saved = latest.read_bytes()
    signalled = time.monotonic()
    child.send_signal(signum)
    _, err = child.communicate(timeout=STOP_GRACE + 30)
    took = time.monotonic() - signalled
    assert child.returncode == 128 + signum, err
    assert took < STOP_GRACE + 10, took
    (line,) = [ln for ln in err.splitlines() if ln.strip()]
    assert line == (
        f"hdreprel: stopped at once by signal {int(signum)}: the step in progress (a long call "
        f"inside torch or the environment) did not end within {STOP_GRACE:g} s of the signal; "
        f"the run keeps its last checkpoint; continue with: hdreprel train --out {out} "
        "--resume"
    )
    # nothing half-written: the checkpoint is the one saved before, no temporary file is left
    assert latest.read_bytes() == saved
    assert not list(out.rglob("*.tmp")) and not (out / "summary.json").exists()
    # and the run goes on from it, here without the block, to its end
    resumed = train(["--out", str(out), "--resume", "--quiet"])
    _, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err
    assert json.loads((out / "summary.json").read_text())["status"] == "finished"


def test_a_second_signal_ends_a_run_that_is_saving(tmp_path: Path) -> None:
    """The first SIGINT asks the loop to stop and save; a second one while it does ends it
    (a user pressing Ctrl-C twice), with the checkpoint files still whole."""
    out = tmp_path / "run"
    argv = ["--domain", "taxi", "--out", str(out), *TINY]
    argv[argv.index("600")] = "100000"
    child = train(argv)
    latest = out / "checkpoints" / "latest.pt"
    deadline = time.monotonic() + 300
    while not latest.exists():
        assert child.poll() is None and time.monotonic() < deadline
        time.sleep(0.1)
    child.send_signal(signal.SIGINT)
    child.send_signal(signal.SIGINT)
    _, err = child.communicate(timeout=STOP_GRACE + 60)
    # the second signal either found the loop saving (stopped at once) or came after the
    # save (an ordinary stop); either way the folder resumes
    assert child.returncode == 128 + signal.SIGINT, err
    assert "Traceback" not in err
    assert not list(out.rglob("*.tmp"))
    resumed = train(["--out", str(out), "--resume", "--steps", "1000", "--quiet"])
    _, err = resumed.communicate(timeout=600)
    assert resumed.returncode == 0, err
