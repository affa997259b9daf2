"""Results on disk: a structured array as CSV (header = field names), metrics as JSON, the
generated blocks and sections of a document; every file is written all at once (atomic_path), a
command's output folder too (StagedFolder).

Values are written with repr precision (17 significant digits), so reading back gives the same
floats bit for bit.
"""
from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import stat
import tempfile
from pathlib import Path
from typing import Mapping

import numpy as np

from l1_pneumatic_cosim.errors import CosimError

DISTRIBUTION = "l1-pneumatic-cosim"


def project_version() -> str:
    """This package's version, from its installed metadata ("unknown" when not installed)."""
    from importlib import metadata
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown"


def write_csv(result: np.ndarray, path: str | Path, columns=None) -> Path:
    """Writes the fields `columns` (default: all) of a structured array, one row per sample, all
    at once (atomic_path)."""
    path = Path(path)
    names = list(columns or result.dtype.names)
    for n in names:
        if "," in n or '"' in n:
            raise ValueError(f"column name {n!r} cannot be written to CSV")
    table = np.column_stack([np.asarray(result[n], dtype=float) for n in names])
    with atomic_path(path) as tmp:
        np.savetxt(tmp, table, delimiter=",", header=",".join(names), comments="", fmt="%.17g")
    return path


def read_csv(path: str | Path) -> np.ndarray:
    """The structured array that write_csv wrote (all fields float64)."""
    path = Path(path)
    with open(path) as f:
        names = f.readline().strip().split(",")
    table = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if table.shape[1] != len(names):
        raise ValueError(f"{path}: {table.shape[1]} columns but {len(names)} names in the header")
    return float_table(dict(zip(names, table.T)))


def float_table(columns: Mapping[str, np.ndarray]) -> np.ndarray:
    """The structured array (every field float64, in the mapping's order) of equal-length columns."""
    n = len(next(iter(columns.values())))
    out = np.empty(n, dtype=[(name, np.float64) for name in columns])
    for name, values in columns.items():
        out[name] = values
    return out


def _jsonable(x):
    if isinstance(x, (np.floating, float)):
        x = float(x)
        return x if math.isfinite(x) else None
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, Mapping):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    return x


def write_text(path: str | Path, text: str) -> Path:
    """`text` into the file `path` (its folder made if missing), all at once: an interrupted
    write leaves the file as it was (atomic_path)."""
    path = Path(path)
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


def write_json(data: Mapping, path: str | Path) -> Path:
    return write_text(path, json.dumps(_jsonable(data), indent=2) + "\n")


def read_json(path: str | Path) -> dict:
    return json.loads(Path(path).read_text())


def replace_block(path: str | Path, begin: str, end: str, text: str) -> Path:
    """Replaces what stands between the marker lines `begin` and `end` of a text file (a
    generated block of the README) with `text`."""
    path = Path(path)
    parts = _around(path.read_text(encoding="utf-8"), begin, end)
    if parts is None:
        raise ValueError(f"{path} has no block {begin} ... {end}")
    head, tail = parts
    return write_text(path, f"{head}{begin}\n{text.rstrip()}\n{end}{tail}")


def write_section(path: str | Path, begin: str, end: str, section: str) -> Path:
    """Puts `section`, which starts with the marker line `begin` and ends with `end`, in place of
    the file's text from `begin` to `end` (a generated section of a document), or appends it to a
    file that has none (or does not exist yet)."""
    path = Path(path)
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    if begin not in text:
        return write_text(path, text.rstrip("\n") + "\n\n" + section + "\n")
    parts = _around(text, begin, end)
    if parts is None:
        raise ValueError(_unended(path, begin, end))
    head, tail = parts
    return write_text(path, head + section + tail)


def _around(text: str, begin: str, end: str) -> tuple[str, str] | None:
    """The text before the marker `begin` and after the first `end` that follows it; None when
    there is no such pair (the one reading of a block or section, for writing and for checking)."""
    head, found, rest = text.partition(begin)
    if not found or end not in rest:
        return None
    return head, rest.split(end, 1)[1]


def _unended(path: Path, begin: str, end: str) -> str:
    return f"{path} has {begin} but no {end} after it"


def _refuse_a_file_in_the_way(folder: Path) -> None:
    """CosimError if `folder`, or a folder it would be created in, is a file (mkdir would only
    say 'File exists' or 'Not a directory')."""
    if folder.exists() and not folder.is_dir():
        raise CosimError(f"output folder {folder} is a file")
    for parent in folder.parents:
        if parent.exists():
            if not parent.is_dir():
                raise CosimError(f"cannot write the output folder {folder}: {parent} is a file, not a folder")
            return


def check_writable(folder: str | Path) -> Path:
    """CosimError unless `folder` is (or can be created as) a folder this process can write
    into; creates it. For a command that writes there only after its work."""
    folder = Path(folder)
    _refuse_a_file_in_the_way(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as e:
        raise CosimError(f"cannot write the output folder {folder}: {e.strerror or e}") from None
    return folder


def _writable_text(path: Path) -> str:
    """The text of `path`; CosimError if it cannot be read, or written back."""
    try:
        content = path.read_text(encoding="utf-8")
    except OSError as e:
        raise CosimError(f"cannot read {path}: {e.strerror or e}") from None
    if not os.access(path, os.W_OK):
        raise CosimError(f"cannot write {path}: permission denied")
    return content


def check_block(path: str | Path, begin: str, end: str) -> Path:
    """CosimError unless `path` is a writable text file with the block begin ... end (checked
    before the work whose result replace_block writes there)."""
    path = Path(path)
    if _around(_writable_text(path), begin, end) is None:
        raise CosimError(f"{path} has no block {begin} ... {end}")
    return path


def check_section(path: str | Path, begin: str, end: str) -> Path:
    """CosimError unless write_section can write its section into `path` later: the folder
    writable, and a section begun in the file also ended (checked before the section's work)."""
    path = Path(path)
    check_writable(path.parent)
    if path.exists():
        content = _writable_text(path)
        if begin in content and _around(content, begin, end) is None:
            raise CosimError(_unended(path, begin, end))
    return path


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: str | Path):
    """A temporary path beside `path` to write to; renamed to `path` when the block ends
    without an exception, deleted otherwise (an interrupted write never leaves a half file).
    A symbolic link is followed (its target is replaced, the link kept)."""
    path = Path(os.path.realpath(path))
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        mode = stat.S_IMODE(path.stat().st_mode)    # as open() keeps an existing file's mode
    except FileNotFoundError:
        mode = 0o666 & ~_umask()                    # as open() would make it (mkstemp: 0600)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    try:
        os.chmod(tmp, mode)
        yield Path(tmp)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


class StagedFolder:
    """An output folder written all at once: entering checks (or creates) the folder's place
    and makes a temporary folder there; the files go into `.path`; a clean exit moves them
    into the folder, an exception deletes them, so a failed command leaves nothing
    half-written (and the folder's other files as they were).

        with StagedFolder("out/run") as tmp:
            write_csv(data, tmp / "result.csv")
    """

    def __init__(self, target: str | Path):
        self.target = Path(target)
        self.path: Path | None = None

    def __enter__(self) -> Path:
        target = self.target
        _refuse_a_file_in_the_way(target)
        home = target if target.is_dir() else target.parent
        try:
            home.mkdir(parents=True, exist_ok=True)
            self.path = Path(tempfile.mkdtemp(prefix=f".{target.name or 'out'}.staging-", dir=home))
            self.path.chmod(0o777 & ~_umask())      # mkdtemp's 0700 would become the folder's
        except OSError as e:
            raise CosimError(f"cannot write the output folder {target}: {e.strerror or e}") from None
        return self.path

    def __exit__(self, kind, error, tb) -> None:
        stage, self.path = self.path, None
        if kind is not None:
            shutil.rmtree(stage, ignore_errors=True)
            return
        try:
            if not self.target.exists():
                os.rename(stage, self.target)
                return
            for src in sorted(p for p in stage.rglob("*") if not p.is_dir()):
                dst = self.target / src.relative_to(stage)
                dst.parent.mkdir(parents=True, exist_ok=True)
                os.replace(src, dst)
        finally:
            shutil.rmtree(stage, ignore_errors=True)
