"""Output folders rollgen owns: written whole or not at all, and never over a user's files.

Every folder rollgen writes (``generate``'s DIR/NAME/, ``simulate``/``firmware``/``reproduce``'s
``--out``, ``analyze --plot``) carries a marker file, ``.rollgen-output.json``, listing the files
rollgen wrote there and the build they belong to.  A target folder may be

* missing, or an empty folder: it is created / filled (an existing folder keeps its identity);
* a folder the same rollgen command wrote (the marker lists every file in it with its sha256,
  and none has been edited since): it is replaced atomically -- a temporary sibling is filled,
  then swapped in;
* anything else -- a folder with files rollgen did not write, the current folder with your
  spec in it, a file: refused with :class:`OutputError`, before any work is done and again
  right before the swap, and nothing is touched.

A folder written with another build (``generate --real float`` over the committed double
build) is refused too unless the caller passes ``replace_build=True``.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path

from .. import __version__
from ..errors import RollgenError

MARKER = ".rollgen-output.json"
_TMP_PREFIX = ".rollgen-tmp-"


class OutputError(RollgenError):
    """An output folder cannot be written without touching files rollgen did not write."""


def _entries(folder: Path) -> list[str]:
    """Relative paths of every file (and empty folder) below ``folder``, sorted."""
    out = []
    for root, dirs, files in os.walk(folder):
        rel = Path(root).relative_to(folder)
        out += [str(rel / f) if str(rel) != "." else f for f in files]
        if not dirs and not files and Path(root) != folder:
            out.append(str(rel) + "/")
    return sorted(out)


def read_marker(folder: Path) -> dict | None:
    """The marker of a folder rollgen wrote, or None."""
    try:
        doc = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return doc if isinstance(doc, dict) and doc.get("written_by") == "rollgen" else None


def _describe(build: dict | None) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted((build or {}).items())) or "no build"


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def check_target(target: Path, what: str, command: str = "", build: dict | None = None,
                 replace_build: bool = False) -> None:
    """Raise OutputError unless ``target`` is missing, empty, or a folder that ``rollgen command``
    wrote, with every file as rollgen wrote it (same sha256) and the same ``build`` (unless
    ``replace_build``).  ``what`` names the option for messages."""
    target = Path(target)
    if not target.exists():
        parent = target.absolute().parent
        while not parent.exists():
            parent = parent.parent
        if not parent.is_dir():
            raise OutputError(f"{what} {target}: {parent} is a file, not a folder")
        return
    if not target.is_dir():
        raise OutputError(f"{what} {target}: is a file, not a folder; rollgen will not overwrite it")
    entries = [e for e in _entries(target) if not e.startswith(_TMP_PREFIX)]
    if not entries:
        return
    marker = read_marker(target)
    if marker is None:
        shown = ", ".join(entries[:4]) + (f" and {len(entries) - 4} more" if len(entries) > 4 else "")
        raise OutputError(
            f"{what} {target}: the folder is not empty and was not written by rollgen (it holds {shown}); "
            "rollgen never deletes or overwrites files it did not write -- choose a new or empty folder")
    files = marker.get("files", {})
    foreign = sorted(set(entries) - set(files) - {MARKER})
    if foreign:
        shown = ", ".join(foreign[:4]) + (f" and {len(foreign) - 4} more" if len(foreign) > 4 else "")
        raise OutputError(
            f"{what} {target}: holds files rollgen did not write ({shown}); replacing the folder would "
            "delete them -- move them elsewhere or choose another folder")
    changed = sorted(f for f in set(entries) & set(files) if not isinstance(files, dict) or _sha256(target / f) != files[f])
    if changed:
        shown = ", ".join(changed[:4]) + (f" and {len(changed) - 4} more" if len(changed) > 4 else "")
        raise OutputError(
            f"{what} {target}: files rollgen wrote there have been changed since ({shown}); rollgen will not "
            "overwrite your edits -- move them elsewhere or choose another folder")
    if command and marker.get("command") and marker["command"] != command:
        raise OutputError(
            f"{what} {target}: holds the output of 'rollgen {marker['command']}'; 'rollgen {command}' "
            "will not replace it -- choose another folder")
    old = marker.get("build")
    common = set(old or {}) & set(build or {})
    if common and any(old[k] != build[k] for k in common) and not replace_build:
        raise OutputError(
            f"{what} {target}: holds another build ({_describe(old)}); this one is {_describe(build)}. "
            "Choose another folder, or pass --replace to overwrite it")


def _inside(path: Path, folder: Path) -> bool:
    try:
        path.relative_to(folder)
        return True
    except ValueError:
        return False


@contextmanager
def atomic_folder(target: Path, what: str = "--out", command: str = "", build: dict | None = None,
                  replace_build: bool = False):
    """Yield a temporary folder to fill; on success it becomes ``target`` (see the module doc).

    An error or an interrupt leaves the old folder as it was and no partial new one."""
    target = Path(target)
    check_target(target, what, command, build, replace_build)
    resolved = target.resolve()
    # fill an existing folder in place when it cannot or should not be swapped: the current folder
    # (or an ancestor of it), and an empty folder of the user's (keeps its mode and identity)
    in_place = resolved.exists() and (_inside(Path.cwd().resolve(), resolved) or read_marker(resolved) is None)
    base = resolved if in_place else resolved.parent
    try:
        base.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=_TMP_PREFIX if in_place else f".{resolved.name}.", dir=base))
    except OSError as exc:
        raise OutputError(f"{what} {target}: cannot write there ({exc.strerror or exc})") from None
    try:
        yield tmp
        written = _entries(tmp)
        marker = {"written_by": "rollgen", "version": __version__, "command": command, "build": build,
                  "files": {f: _sha256(tmp / f) for f in written if not f.endswith("/")}}
        (tmp / MARKER).write_text(json.dumps(marker, indent=2) + "\n", encoding="utf-8")
        os.chmod(tmp, 0o755)
        check_target(target, what, command, build, replace_build)  # nothing foreign arrived meanwhile
        if in_place:
            _replace_in_place(resolved, tmp, written)
        else:
            _swap(resolved, tmp, base)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"{what} {target}: cannot write there ({exc.strerror or exc}); nothing was changed") from None
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _swap(resolved: Path, tmp: Path, base: Path) -> None:
    """Replace the folder ``resolved`` by ``tmp``; on failure the old folder is put back."""
    old = None
    if resolved.exists():
        old = Path(tempfile.mkdtemp(prefix=f".{resolved.name}.old.", dir=base))
        os.replace(resolved, old / "x")
    try:
        os.replace(tmp, resolved)
    except OSError:
        if old is not None:
            os.replace(old / "x", resolved)
            shutil.rmtree(old, ignore_errors=True)
        raise
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _replace_in_place(folder: Path, tmp: Path, written: list[str]) -> None:
    """Replace the contents of ``folder`` (the current folder or one of its ancestors, which
    cannot be renamed away under the user's shell): rollgen's old files go, the new ones move in,
    the marker last."""
    old = read_marker(folder)
    for rel in (old or {}).get("files", []):
        p = folder / rel
        if p.is_file() and rel not in written:
            p.unlink()
    for rel in written:
        if rel.endswith("/"):
            (folder / rel).mkdir(parents=True, exist_ok=True)
            continue
        dest = folder / rel
        dest.parent.mkdir(parents=True, exist_ok=True)
        os.replace(tmp / rel, dest)
    os.replace(tmp / MARKER, folder / MARKER)
    shutil.rmtree(tmp, ignore_errors=True)
    for root, dirs, files in os.walk(folder, topdown=False):  # folders emptied of rollgen's old files
        if Path(root) != folder and not os.listdir(root):
            os.rmdir(root)


def write_folder(target: Path, files: dict[str, str | bytes], what: str = "-o", command: str = "",
                 build: dict | None = None, replace_build: bool = False) -> Path:
    """Write ``files`` ({relative name: content}) as the folder ``target``, atomically."""
    with atomic_folder(target, what, command, build, replace_build) as tmp:
        for name, content in files.items():
            p = tmp / name
            p.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(content, bytes):
                p.write_bytes(content)
            else:
                p.write_text(content, encoding="utf-8")
    return Path(target)


def _json_by_rollgen(path: Path) -> bool:
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(doc, dict) and doc.get("written_by") == "rollgen"


def check_file(path: Path, what: str, ours=_json_by_rollgen) -> None:
    """A single output file (``--json FILE``): refused if it exists and rollgen did not write it
    (``ours(path)``: rollgen's JSON reports carry ``"written_by": "rollgen"``)."""
    path = Path(path)
    if path.is_dir():
        raise OutputError(f"{what} {path}: is a folder")
    if path.exists():
        if not ours(path):
            raise OutputError(f"{what} {path}: exists and was not written by rollgen; rollgen will not "
                              "overwrite it -- choose another file name")
    parent = path.absolute().parent
    if parent.exists() and not parent.is_dir():
        raise OutputError(f"{what} {path}: {parent} is not a folder")


def write_json(path: Path, doc: dict, what: str) -> None:
    """Write a JSON report (marked as rollgen's), atomically, after ``check_file``."""
    path = Path(path)
    check_file(path, what)
    path.absolute().parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps({"written_by": "rollgen", **doc}, indent=2) + "\n", encoding="utf-8")
    os.replace(tmp, path)


def write_text_file(path: Path, text: str, what: str, first_line: str) -> None:
    """Write a text file whose first line starts with ``first_line`` (rollgen's mark), atomically,
    refusing an existing file that does not carry the mark."""
    path = Path(path)

    def ours(p: Path) -> bool:
        try:
            with p.open(encoding="utf-8") as fh:
                return fh.readline().startswith(first_line)
        except (OSError, UnicodeDecodeError):
            return False

    check_file(path, what, ours)
    path.absolute().parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text, encoding="utf-8")
    os.replace(tmp, path)
