"""An environment whose code misbehaves (hangs, raises, exits, returns no dict) under ``hdreprel
check`` and the check before training: one line naming the user's file and line, the call,
the seed and the step, and a nonzero exit status, never a traceback, a hang or a false 0.
Numbers out of range for ``check`` and ``eval`` are refused naming the flag."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from hdreprel.cli import EXIT_BAD_INPUT, EXIT_DOMAIN, main
from hdreprel.envs.calls import HUNG_STATUS, UserCode, UserCodeError
from hdreprel.envs.check import MAX_STEPS
from hdreprel.paths import domains_dir

TASK = "deliver_coffee"
BODY_LINE = 7
"""The line of a variant's module that holds the second line of its body (the first is the
``def``): ``import numpy``, the import of OfficeEnv, two blank lines, the class line."""


def variant(folder: Path, module: str, body: str) -> tuple[Path, Path]:
    """The office domain in ``folder``, its environment a subclass of OfficeEnv in
    ``folder/module.py`` whose methods are ``body``; the .pl file and the module."""
    folder.mkdir(parents=True)
    pl = folder / "office.pl"
    pl.write_text((domains_dir() / "office.pl").read_text())
    py = folder / f"{module}.py"
    py.write_text(
        "import numpy as np\n"
        "from hdreprel.envs.office import OfficeEnv\n\n\n"
        f"class Variant(OfficeEnv):\n{body}"
    )
    toml = (domains_dir() / "office.toml").read_text()
    pl.with_suffix(".toml").write_text(
        toml.replace(
            'entry_point = "hdreprel.envs.office:OfficeEnv"',
            f'entry_point = "{module}:Variant"\npython_path = "."\nid = "test/{module}-v0"',
        )
    )
    return pl, py


def hdreprel(*argv: str, cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    """The command in a process of its own (a call that hangs or exits must not take the
    test's process with it)."""
    return subprocess.run(
        [sys.executable, "-m", "hdreprel.cli", *argv],
        capture_output=True, text=True, cwd=cwd, timeout=timeout, check=False,
    )  # fmt: skip


def only_line(err: str, says: str) -> str:
    """The one line of ``err`` that holds ``says``; no traceback anywhere."""
    lines = [ln for ln in err.splitlines() if says in ln]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def check(pl: Path, *more: str) -> list[str]:
    return ["check", str(pl), "--task", TASK, "--steps", "20", *more]


LOOPS = "    def step(self, action):\n        while True: pass\n"
SLEEPS = (
    "    def reset(self, *, seed=None, options=None):\n        import time; time.sleep(10**6)\n"
)
BLOCKED_IN_C = (  # a foreign call that the signal cannot interrupt: the watchdog's
    "    def step(self, action):\n"
    "        import ctypes, signal; signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGALRM}); "
    "ctypes.CDLL(None).sleep(1000)\n"
)


def test_a_step_that_loops_for_ever_is_stopped_at_the_call_limit(tmp_path: Path) -> None:
    pl, py = variant(tmp_path / "d", "looping_office", LOOPS)
    done = hdreprel(*check(pl, "--call-limit", "1"), cwd=tmp_path)
    assert done.returncode == EXIT_DOMAIN, done.stderr
    line = only_line(done.stderr, "did not return")
    assert line.startswith(f"{py}:{BODY_LINE}: task {TASK}, seed 0, step 1: env.step("), line
    assert line.endswith(": did not return within 1 s"), line
    assert f"office task {TASK}: 0 steps, 1 episode (seed 0): 1 disagreement" in done.stdout


def test_a_reset_that_sleeps_is_stopped_at_the_call_limit(tmp_path: Path) -> None:
    pl, py = variant(tmp_path / "d", "sleepy_office", SLEEPS)
    done = hdreprel(*check(pl, "--call-limit", "0.5"), cwd=tmp_path)
    assert done.returncode == EXIT_DOMAIN, done.stderr
    line = only_line(done.stderr, "did not return")
    assert line == (
        f"{py}:{BODY_LINE}: task {TASK}, seed 0, step 0: env.reset(seed=0): did not return "
        "within 0.5 s"
    )


def test_a_call_blocked_in_c_ends_the_process_with_the_one_line(tmp_path: Path) -> None:
    pl, py = variant(tmp_path / "d", "blocked_office", BLOCKED_IN_C)
    done = hdreprel(*check(pl, "--call-limit", "0.5"), cwd=tmp_path, timeout=60)
    assert done.returncode == HUNG_STATUS == EXIT_DOMAIN, done.stderr
    line = only_line(done.stderr, "did not return")
    assert line.startswith(f"hdreprel: {py}:{BODY_LINE}: task {TASK}, seed 0, step 1: env.step(")
    assert line.endswith("did not return within 0.5 s, nor 2 s after it was interrupted "
                         "(blocked in C code?)")  # fmt: skip
    assert done.stdout == ""  # no verdict


def test_training_never_starts_on_a_step_that_hangs(tmp_path: Path) -> None:
    pl, py = variant(tmp_path / "d", "looping_office", LOOPS)
    out = tmp_path / "run"
    argv = ["train", "--domain", str(pl), "--task", TASK, "--steps", "100", "--out", str(out)]
    done = hdreprel(*argv, cwd=tmp_path)  # the default limit, 10 s
    assert done.returncode == EXIT_DOMAIN, done.stderr
    line = only_line(done.stderr, "did not return")
    assert line.startswith(f"{py}:{BODY_LINE}: task {TASK}, seed 0, step 1: env.step(")
    assert line.endswith("did not return within 10 s")
    assert not out.exists()


@pytest.mark.parametrize(
    ("method", "says"),
    [
        ("__init__", "the constructor: raised RuntimeError: no such office"),
        ("reset", "seed 0, step 0: env.reset(seed=0): raised RuntimeError: no such office"),
        ("step", "seed 0, step 1: env.step("),
    ],
)
def test_an_exception_is_one_line_at_the_users_line(
    method: str, says: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    body = (
        f"    def {method}(self, *args, **kwargs):\n        raise RuntimeError('no such office')\n"
    )
    pl, py = variant(tmp_path / "d", f"raising_{method.strip('_')}_office", body)
    assert main(check(pl)) == EXIT_DOMAIN
    err = capsys.readouterr().err
    line = only_line(err, "RuntimeError")
    assert line.startswith(f"{py}:{BODY_LINE}: task {TASK}") and says in line, line
    assert line.endswith("raised RuntimeError: no such office"), line


def test_an_observation_that_is_no_dict_is_a_contract_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    body = (
        "    def reset(self, *, seed=None, options=None):\n"
        "        obs, info = super().reset(seed=seed, options=options)\n"
        "        return [obs['image'], obs['objects']], info\n"
    )
    pl, _ = variant(tmp_path / "d", "listing_office", body)
    assert main(check(pl)) == EXIT_DOMAIN
    out, err = capsys.readouterr()
    assert err.splitlines() == [
        f"{pl.with_suffix('.toml')}: task {TASK}, seed 0, step 0: observation: must be a dict "
        "with the keys 'image' and 'objects', not a list"
    ]
    assert ": 1 disagreement" in out and "note:" not in out


@pytest.mark.parametrize(
    ("module", "call", "called"),
    [
        ("quitting_office", "import sys; sys.exit(0)", "called sys.exit(0)"),
        ("vanishing_office", "import os; os._exit(0)", "called os._exit(0)"),
        ("sneaking_office", "_exit(0)", "called os._exit(0)"),  # from os import _exit, above
    ],
)
def test_an_environment_that_exits_is_no_success(
    module: str, call: str, called: str, tmp_path: Path
) -> None:
    pl, py = variant(tmp_path / "d", module, f"    def step(self, action):\n        {call}\n")
    py.write_text("from os import _exit\n" + py.read_text())
    done = hdreprel(*check(pl), cwd=tmp_path)
    assert done.returncode == EXIT_DOMAIN, done.stderr
    line = only_line(done.stderr, called)
    assert line.startswith(f"{py}:{BODY_LINE + 1}: task {TASK}, seed 0, step 1: env.step(")
    assert line.endswith(f": {called}")
    assert f"office task {TASK}: 0 steps, 1 episode (seed 0): 1 disagreement" in done.stdout


def test_training_never_starts_on_a_step_that_exits(tmp_path: Path) -> None:
    pl, py = variant(tmp_path / "d", "exiting_office", "    def step(self, a):\n        exit(0)\n")
    out = tmp_path / "run"
    argv = ["train", "--domain", str(pl), "--task", TASK, "--steps", "100", "--out", str(out)]
    done = hdreprel(*argv, cwd=tmp_path)
    assert done.returncode == EXIT_DOMAIN, done.stderr
    assert only_line(done.stderr, "called sys.exit(0)").startswith(f"{py}:{BODY_LINE}: ")
    assert not out.exists()


def test_a_module_that_hangs_while_imported_is_a_declaration_error(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pl, py = variant(tmp_path / "d", "stuck_office", "    pass\n\n\nwhile True: pass\n")
    assert main(check(pl, "--call-limit", "0.5")) == EXIT_DOMAIN
    line = only_line(capsys.readouterr().err, "did not return")
    assert line == (
        f"hdreprel: {pl.with_suffix('.toml')}: env.entry_point: {py}:9: import stuck_office: "
        "did not return within 0.5 s"
    )


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["check", "office", "--steps", "1000000000000"],
         f"--steps must be in [1, {MAX_STEPS:,}], not 1,000,000,000,000"),
        (["check", "office", "--steps", "0"], f"--steps must be in [1, {MAX_STEPS:,}], not 0"),
        (["check", "office", "--seed", "4294967295"],
         "--seed 4294967295 is out of range: a check of 10,000 steps resets up to 10,000 "
         "episodes, seeded --seed + i, and seeds are integers in [0, 4,294,967,295]; the "
         "largest --seed for --steps 10,000 is 4,294,957,296"),
        (["check", "office", "--seed", "-1", "--steps", "5"], "the largest --seed for --steps 5 "
         "is 4,294,967,291"),
        (["check", "office", "--call-limit", "0"], "--call-limit must be a finite number of "
         "seconds above 0, not 0.0"),
        (["check", "office", "--call-limit", "inf"], "--call-limit must be a finite number"),
        (["eval", "nowhere", "--episodes", "1000000000"],
         "--episodes must be in [1, 10,000], not 1,000,000,000"),
        (["eval", "nowhere", "--seed", "4294967295"],
         "--seed 4294967295 is out of range: the last of its 100 seeds would be 4294967394; "
         "seeds are integers in [0, 4,294,967,295]; the largest --seed for --episodes 100 is "
         "4,294,967,196"),
    ],
)  # fmt: skip
def test_numbers_out_of_range_are_refused_naming_the_flag(
    argv: list[str], says: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == EXIT_BAD_INPUT
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err, err


@pytest.mark.parametrize(
    ("argv", "target", "says"),
    [
        (["check", "office"], "hdreprel.envs.check.check_domain", "check interrupted"),
        (["eval", "nowhere"], "hdreprel.runs.resume.load_run", "eval interrupted"),
    ],
)
def test_ctrl_c_says_which_command_it_stopped(
    argv: list[str],
    target: str,
    says: str,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    def interrupted(*args: object, **kwargs: object) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(target, interrupted)
    assert main(argv) == 130
    err = capsys.readouterr().err
    assert f"hdreprel: {says}; nothing was written" in err and "training" not in err


def test_user_code_names_the_innermost_line_of_the_users_files(tmp_path: Path) -> None:
    source = tmp_path / "mine.py"
    source.write_text("def inner():\n    raise KeyError('k')\n\n\ndef outer():\n    inner()\n")
    sys.path.insert(0, str(tmp_path))
    try:
        import mine

        with UserCode(5, [tmp_path]) as code, pytest.raises(UserCodeError) as caught:
            code.run("mine.outer()", mine.outer)
    finally:
        sys.path.remove(str(tmp_path))
        sys.modules.pop("mine", None)
    e = caught.value
    assert (e.what, e.why, e.where, e.raised) == (
        "mine.outer()",
        "raised KeyError: 'k'",
        f"{source}:2",
        True,
    )
