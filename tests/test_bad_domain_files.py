"""Domain files that break something around them (issue 39): a stray ``.pl`` in domains/,
``new-domain`` on a file system that refuses it, a full disk under a run's ``.lock``, and
which commands import a domain's own Python. Each case prints one line, and leaves nothing
half-written."""

from __future__ import annotations

import errno
import os
import shutil
import sys
from pathlib import Path
from typing import Any

import pytest

from hdreprel import declarations
from hdreprel.cli import EXIT_BAD_INPUT, EXIT_DOMAIN, EXIT_RUN, main
from hdreprel.envs import registration
from hdreprel.paths import domains_dir
from hdreprel.runs.folder import RunFolder
from hdreprel.scaffold import MAX_NAME, write_domain

FACTS = ["agent_at(cell(3,2))", "at(key,cell(5,6))", "at(gem,cell(4,2))"]
"""A reset state of the scaffold domain, for ``plan --facts``."""
TINY = [
    "--steps", "200", "--collect-steps", "100", "--learning-starts", "64",
    "--batch-size", "16", "--buffer-size", "500", "--eval-every", "200",
    "--eval-episodes", "1", "--checkpoint-every", "200", "--epsilon-decay-steps", "200",
    "--hidden", "16", "--channels", "2", "2", "--quiet",
]  # fmt: skip


def one_line(err: str) -> str:
    """The one line a refusal prints on stderr (no traceback)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    return lines[0]


def refused(capsys: pytest.CaptureFixture[str], argv: list[str], status: int) -> str:
    """Run ``argv``: it must exit with ``status``, print nothing on stdout and one line on
    stderr, which is returned."""
    capsys.readouterr()
    assert main(argv) == status
    out, err = capsys.readouterr()
    assert out == ""
    return one_line(err)


# --- a stray .pl in domains/ -------------------------------------------------------------------


@pytest.fixture
def stray(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A domains/ folder of taxi and a copy of taxi.pl without its .toml, as a user editing
    a copy in place leaves it; the stray file's path."""
    folder = tmp_path / "domains"
    folder.mkdir()
    for name in ("taxi.pl", "taxi.toml"):
        shutil.copy(domains_dir() / name, folder / name)
    shutil.copy(domains_dir() / "taxi.pl", folder / "mytaxi.pl")
    monkeypatch.setattr(declarations, "domains_dir", lambda: folder)
    return folder / "mytaxi.pl"


def test_a_stray_domain_file_is_skipped_with_a_warning(
    stray: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    registration.register_envs()  # what importing hdreprel does: it died here
    assert declarations.bundled_domains() == ("taxi",)
    assert main(["plan", "taxi"]) == 0
    out, err = capsys.readouterr()
    assert "plan: pick(p1) ; drop(p1)" in out
    assert one_line(err) == (
        f"hdreprel: {stray}: warning: no mytaxi.toml beside it, so it is no bundled domain "
        "and is skipped (add its declaration, or move it out of the folder and name it by its "
        "path)"
    )  # once a process, however often the folder is listed


def test_a_stray_domain_file_asked_for_by_name_is_refused(
    stray: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    for argv in (["plan", "mytaxi"], ["abstraction", "mytaxi", "drop(p1)"]):
        capsys.readouterr()
        assert main(argv) == EXIT_BAD_INPUT
        out, err = capsys.readouterr()
        assert out == "" and "Traceback" not in err
        assert err.splitlines()[-1] == (
            f"hdreprel: unknown domain 'mytaxi': {stray} has no mytaxi.toml beside it, so it "
            "is no bundled domain (known domains: taxi); add its declaration, or move it out "
            "of the folder and name it by its path"
        )
    assert sorted(p.name for p in stray.parent.iterdir()) == ["mytaxi.pl", "taxi.pl", "taxi.toml"]


# --- new-domain on a file system that refuses it -----------------------------------------------


def test_new_domain_under_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    (tmp_path / "file").write_text("mine\n")
    folder = tmp_path / "file" / "keys"
    line = refused(capsys, ["new-domain", "keys", "--dir", str(folder)], EXIT_BAD_INPUT)
    assert line == f"hdreprel: --dir {folder}: {tmp_path / 'file'} is a file, not a folder"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["file"]


def test_new_domain_in_a_read_only_folder(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "ro"
    folder.mkdir()
    if os.geteuid() == 0:  # root writes through a chmod: the file system refuses instead
        reason = os.strerror(errno.EROFS)

        def mkdir(path: Any, mode: int = 0o777) -> None:
            raise OSError(errno.EROFS, reason, str(path))

        monkeypatch.setattr(os, "mkdir", mkdir)
    else:
        reason = os.strerror(errno.EACCES)
        folder.chmod(0o555)
    try:
        line = refused(capsys, ["new-domain", "keys", "--dir", str(folder)], EXIT_BAD_INPUT)
    finally:
        folder.chmod(0o755)
    assert line == f"hdreprel: cannot write {folder}: {reason}; nothing was written"
    assert list(folder.iterdir()) == []


@pytest.mark.parametrize(
    ("code", "failing"), [(errno.ENOSPC, "keys.toml"), (errno.ENAMETOOLONG, "keys_env.py")]
)
def test_new_domain_on_a_disk_that_fills_up(
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
    code: int,
    failing: str,
) -> None:
    folder = tmp_path / "made" / "keys"  # its two folders are made, and removed again
    write_text = Path.write_text

    def full(path: Path, text: str, *args: Any, **kwargs: Any) -> int:
        if path.name != failing:
            return write_text(path, text, *args, **kwargs)
        write_text(path, text[: len(text) // 2])  # half of it, as a full disk leaves it
        raise OSError(code, os.strerror(code), str(path))

    monkeypatch.setattr(Path, "write_text", full)
    line = refused(capsys, ["new-domain", "keys", "--dir", str(folder)], EXIT_BAD_INPUT)
    assert line == (
        f"hdreprel: cannot write {folder / failing}: {os.strerror(code)}; nothing was written"
    )
    assert list(tmp_path.iterdir()) == []


def test_new_domain_whose_last_file_cannot_be_moved_into_place(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    rename = os.rename

    def refusing(source: Any, target: Any) -> None:
        if Path(target).name == "keys_env.py":
            raise OSError(errno.EIO, os.strerror(errno.EIO), str(target))
        rename(source, target)

    monkeypatch.setattr(os, "rename", refusing)
    line = refused(capsys, ["new-domain", "keys", "--dir", str(tmp_path)], EXIT_BAD_INPUT)
    says = f"cannot write {tmp_path / 'keys_env.py'}: {os.strerror(errno.EIO)}"
    assert line == f"hdreprel: {says}; nothing was written"
    assert list(tmp_path.iterdir()) == []  # the two moved ones moved back, then removed


def test_new_domain_with_a_name_too_long_for_a_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    name = "a" * 300
    folder = tmp_path / "keys"
    line = refused(capsys, ["new-domain", name, "--dir", str(folder)], EXIT_BAD_INPUT)
    assert line == (
        f"hdreprel: domain name {'a' * 20!r}... (300 characters): at most 244, so that every "
        "file named after it (the longest: its run folder NAME-fetch_both) fits in a file "
        "name's 255 bytes"
    )
    assert not folder.exists()
    written = write_domain("b" * MAX_NAME, folder)  # the longest name still works
    assert [p.name for p in written][-1] == "b" * MAX_NAME + "_env.py"


def test_new_domain_whose_domain_would_not_load(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "y"
    line = refused(capsys, ["new-domain", "yall", "--dir", str(folder)], EXIT_BAD_INPUT)
    assert line == (
        "hdreprel: domain name 'yall': the domain it makes does not load (module name yall is "
        "taken by a library module; give the domain another name)"
    )
    assert not folder.exists()


# --- a full disk under a run's .lock -----------------------------------------------------------


def test_a_full_disk_under_the_lock_file(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    def full(fd: int, data: bytes, offset: int) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    monkeypatch.setattr(os, "pwrite", full)  # the pid it writes into the lock file
    out = tmp_path / "run"
    line = refused(capsys, ["train", "--out", str(out), *TINY], EXIT_RUN)
    assert line == (
        f"hdreprel: cannot write {out / '.lock'}: No space left on device; the run was not "
        "started or changed, so no data was lost"
    )
    assert [p.name for p in out.iterdir()] == [".lock"]  # an empty lock: the folder is new
    assert RunFolder(out).state() == ("new", "")


# --- which commands import a domain's own Python -----------------------------------------------


def marked_domain(tmp_path: Path, name: str) -> tuple[Path, Path]:
    """The scaffold domain ``name`` whose environment module touches a marker file when it is
    imported; its domain file and the marker."""
    marker = tmp_path / f"{name}-imported"
    pl = write_domain(name, tmp_path / name)[0]
    env = pl.with_name(f"{name}_env.py")
    env.write_text(env.read_text() + f"\n__import__('pathlib').Path({str(marker)!r}).touch()\n")
    assert f"{name}_env" not in sys.modules
    return pl, marker


def test_plan_and_abstraction_never_import_a_domain_s_python_untrusted(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    pl, marker = marked_domain(tmp_path, "marked_plan")
    assert main(["abstraction", str(pl), "go_to(key)"]) == 0
    assert main(["plan", str(pl), "--task", "fetch_both", "--facts", *FACTS]) == 0
    assert not marker.exists()
    toml = pl.with_suffix(".toml")
    line = refused(capsys, ["plan", str(pl), "--task", "fetch_both"], EXIT_DOMAIN)
    assert line == (
        f"hdreprel: {toml}: env.entry_point: planning from a reset would import and run this "
        "domain's own Python (marked_plan_env:MarkedPlanEnv); give --trust-domain if you "
        "trust the folder, or plan from --facts, which imports none"
    )
    assert not marker.exists()
    assert main(["plan", str(pl), "--task", "fetch_both", "--trust-domain"]) == 0
    assert marker.exists()


@pytest.mark.parametrize("command", ["check", "train"])
def test_check_and_train_import_a_domain_s_python(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], command: str
) -> None:
    # they run the environment, which is what they are for: the README says so
    pl, marker = marked_domain(tmp_path, f"marked_{command}")
    argv = {
        "check": ["check", str(pl), "--steps", "20"],
        "train": ["train", "--domain", str(pl), "--out", str(tmp_path / "run"), *TINY],
    }[command]
    assert main(argv) == 0, capsys.readouterr().err
    assert marker.exists()
