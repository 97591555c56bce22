"""Result folders that cannot be mixed or clobbered: stage in a hidden sibling folder, then commit.

A command that writes a result folder (``fgnav run``, ``fgnav evaluate --out``) writes every file into a new
hidden sibling ``.<name>.staging-<pid>-<token>/`` and, once complete, commits it into place:

- a new (or empty) target: one :func:`os.rename` of the staging folder — atomic, so readers see nothing or all;
- an earlier result folder of the same command with ``overwrite``: the old completion marker (``metrics.json``)
  goes first, then the files the earlier run listed in its manifest; the new files move in one by one and the
  marker comes last. An interruption (``kill -9``) in between leaves a folder without a marker: visibly
  incomplete, and the next command into it clears it.

The commit holds an exclusive ``flock`` on the parent folder and re-checks the target under it, so of two
concurrent commands into one new folder the first wins and the second ends with a clear error (with
``overwrite`` both complete and the folder holds the later one, whole). Every committed folder holds a manifest
(:data:`MANIFEST`: command, run id, the files written); a user's other files are never removed, a folder with
files that no fgnav command wrote (e.g. the input config) is refused, and so is a folder holding the results of
another command (``fgnav evaluate`` never replaces a run's ``metrics.json``). Hidden leftovers of a killed
command (``.*.tmp`` files of :func:`fgnav.util.atomic_open`, staging folders of dead processes) are removed by the
next command into the folder.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import secrets
import shutil
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from .util import atomic_write_text, dumps_json

MANIFEST = ".fgnav-manifest.json"
MARKER = "metrics.json"
_STAGING = re.compile(r"^\.(?P<name>.+)\.staging-(?P<pid>\d+)-[0-9a-f]+$")
_TMP = re.compile(r"^\..+\.tmp$")


@dataclass(frozen=True)
class Staging:
    """A result folder being written: write into ``path``; ``target`` is where it goes on commit."""

    target: Path
    path: Path
    command: str
    run_id: str
    overwrite: bool
    #: the completion marker: written last, its presence marks a finished folder
    marker: str = MARKER


def safe_name(name: str) -> str:
    """One path component from ``name`` (a dataset name): no separators, no ``..``, no leading dot."""
    s = re.sub(r"[^A-Za-z0-9._+-]+", "_", str(name)).replace("..", "_").lstrip("._")
    return s or "unnamed"


def read_manifest(folder: Path) -> dict | None:
    """The manifest of ``folder`` (None if it has none or it cannot be read)."""
    try:
        m = json.loads((Path(folder) / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return m if isinstance(m, dict) and isinstance(m.get("files"), list) else None


def _files(folder: Path) -> list[str]:
    """Relative paths of the files under ``folder`` (manifest and hidden temporary files excluded)."""
    out = []
    for p in sorted(folder.rglob("*")):
        if p.is_file() and p.name != MANIFEST and not _TMP.match(p.name):
            out.append(p.relative_to(folder).as_posix())
    return out


def check_target(target: Path, command: str, overwrite: bool, new_files: list[str] | None = None,
                 marker: str = MARKER) -> None:
    """Raise :class:`FileExistsError` if ``command`` may not write into ``target`` (module docstring)."""
    if target.exists() and not target.is_dir():
        raise FileExistsError(f"--out {target}: exists and is not a folder")
    if not target.is_dir():
        return
    manifest = read_manifest(target)
    present = _files(target)
    if manifest is None:
        if present:
            listed = ", ".join(present[:3]) + (" ..." if len(present) > 3 else "")
            raise FileExistsError(f"--out {target}: the folder holds files no fgnav command wrote ({listed}); "
                                  f"choose a new or empty folder")
        return
    done = [m for m in dict.fromkeys((MARKER, marker, manifest.get("marker", MARKER))) if (target / m).exists()]
    if done:
        if manifest.get("command") != command:
            raise FileExistsError(f"--out {target}: the folder holds the results of 'fgnav {manifest.get('command')}' "
                                  f"({done[0]}); 'fgnav {command}' writes only into a new or empty folder")
        if not overwrite:
            raise FileExistsError(f"{target} already holds results ({done[0]}, run "
                                  f"{manifest.get('run_id')}); choose another --out or pass --overwrite")
    ours = set(manifest["files"])
    clash = sorted(set(new_files or ()) & (set(present) - ours))
    if clash:
        raise FileExistsError(f"--out {target}: would replace {clash[0]}, which no fgnav command wrote")


def remove_leftovers(target: Path) -> list[Path]:
    """Remove hidden ``.*.tmp`` files under ``target`` and staging folders of dead processes beside it."""
    removed = []
    if target.is_dir():
        for p in target.rglob(".*.tmp"):
            if p.is_file() and _TMP.match(p.name):
                p.unlink(missing_ok=True)
                removed.append(p)
    parent = target.parent
    for p in parent.glob(f".{target.name}.staging-*") if parent.is_dir() else []:
        m = _STAGING.match(p.name)
        if m and m["name"] == target.name and not _alive(int(m["pid"])):
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@contextlib.contextmanager
def _locked(folder: Path) -> Iterator[None]:
    """An exclusive advisory lock on ``folder`` (POSIX ``flock``; no lock where the platform has none)."""
    try:
        import fcntl  # noqa: PLC0415 (POSIX only)
    except ImportError:
        yield
        return
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing releases the lock


def begin(target: Path | str, command: str, overwrite: bool = False, marker: str = MARKER) -> Staging:
    """Check ``target``, remove leftovers, create the staging folder (raises FileExistsError when refused)."""
    target = Path(os.path.abspath(target))
    check_target(target, command, overwrite, marker=marker)
    remove_leftovers(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    run_id = secrets.token_hex(6)
    path = target.parent / f".{target.name}.staging-{os.getpid()}-{run_id}"
    path.mkdir()
    return Staging(target, path, command, run_id, overwrite, marker)


def staged(target, command: str, overwrite: bool, write, marker: str = MARKER):
    """Run ``write(staging)`` into a staging folder for ``target`` and commit it whole (``target=None``:
    ``write(None)``, nothing on disk). ``write`` returns a result with ``out_dir`` and ``files`` (paths inside the
    staging folder), which are moved to the target's paths. A failure (or a stop) removes the staging folder."""
    st = None if target is None else begin(target, command, overwrite, marker=marker)
    try:
        res = write(st)
    except BaseException:
        if st is not None:
            abort(st)
        raise
    if st is not None:
        res.out_dir = commit(st)
        res.files = [res.out_dir / p.relative_to(st.path) for p in res.files]
    return res


def abort(st: Staging) -> None:
    """Remove the staging folder (the target is untouched)."""
    shutil.rmtree(st.path, ignore_errors=True)


def commit(st: Staging) -> Path:
    """Move the staged files into ``st.target`` (module docstring); returns the target."""
    new = _files(st.path)
    with _locked(st.target.parent):
        try:
            check_target(st.target, st.command, st.overwrite, new, st.marker)
        except FileExistsError as e:
            abort(st)  # another command committed into the target while this one ran
            raise FileExistsError(f"{e} (written while this command ran; its results are discarded)") from None
        _write_manifest(st.path, st, new)
        if not st.target.exists() or not any(st.target.iterdir()):
            with contextlib.suppress(FileNotFoundError):
                st.target.rmdir()
            os.rename(st.path, st.target)
            return st.target
        _replace_files(st, new)
    shutil.rmtree(st.path, ignore_errors=True)
    return st.target


def _write_manifest(folder: Path, st: Staging, files: list[str]) -> None:
    atomic_write_text(folder / MANIFEST, dumps_json({"command": st.command, "run_id": st.run_id,
                                                     "marker": st.marker, "files": files}))


def _replace_files(st: Staging, new: list[str]) -> None:
    """Per-file replacement in an existing result folder: markers first out, last in."""
    target = st.target
    old_manifest = read_manifest(target) or {}
    for m in {MARKER, st.marker, old_manifest.get("marker", MARKER)}:
        (target / m).unlink(missing_ok=True)
    old = old_manifest.get("files", [])
    # the manifest lists old and new files while both may be present: an interruption leaves nothing unlisted
    _write_manifest(target, st, sorted(set(old) | set(new)))
    for rel in old:
        (target / rel).unlink(missing_ok=True)
    last = [st.marker] if st.marker in new else []
    for rel in [r for r in new if r not in last]:
        (target / rel).parent.mkdir(parents=True, exist_ok=True)
        os.replace(st.path / rel, target / rel)
    _write_manifest(target, st, new)
    for rel in last:
        os.replace(st.path / rel, target / rel)
    for rel in old:  # folders the earlier run made and this one left empty
        d = (target / rel).parent
        while d != target and d.is_dir() and not any(d.iterdir()):
            d.rmdir()
            d = d.parent


def target_file_of_result(path: Path | str) -> str | None:
    """If ``path`` is a file listed in its folder's manifest: the command that wrote it (else None)."""
    p = Path(path)
    m = read_manifest(p.parent)
    return m.get("command") if m is not None and p.name in m["files"] else None


__all__ = ["MANIFEST", "MARKER", "Staging", "abort", "begin", "check_target", "commit", "read_manifest",
           "remove_leftovers", "safe_name", "target_file_of_result"]
