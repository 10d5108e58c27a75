"""Atomic output: files and directories written under a temporary name, then renamed;
npz files with a JSON header."""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile
import zipfile
import zlib
from pathlib import Path
from typing import Any, Iterable, Literal

import numpy as np


def _umask() -> int:
    current = os.umask(0)
    os.umask(current)
    return current


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that readers see the old file or the whole new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path, text: str) -> None:
    """Text version of :func:`atomic_write_bytes` (UTF-8)."""
    atomic_write_bytes(path, text.encode("utf-8"))


class StagedDirectory:
    """A directory built under a hidden temporary name beside ``target`` (``path``) and
    put in place of ``target`` (replacing an old one) when the ``with`` block ends.
    Readers see the old directory or the whole new one, never half of it.

    If the block raises, the temporary directory is removed, unless :meth:`keep` was
    called: from then on what it holds (a run's log) is worth more than atomicity, and
    it is put in place all the same before the error goes on. Ctrl-C while the old
    directory is swapped for the new one is held until the swap is done (then raised),
    so the swap never loses both.
    """

    def __init__(self, target: Path) -> None:
        self.target = Path(target)
        self._tmp: Path | None = None
        self.kept = False
        self.committed = False  #: the directory is in place of ``target``

    @property
    def path(self) -> Path:
        """The temporary directory to write into (inside the ``with`` block)."""
        if self._tmp is None:
            raise RuntimeError("StagedDirectory.path exists inside its with block only")
        return self._tmp

    def __enter__(self) -> "StagedDirectory":
        self.target.parent.mkdir(parents=True, exist_ok=True)
        self._tmp = Path(tempfile.mkdtemp(prefix=f".{self.target.name}.", suffix=".partial", dir=self.target.parent))
        os.chmod(self._tmp, 0o777 & ~_umask())
        return self

    def keep(self) -> None:
        """Put the directory in place even if the rest of the block fails."""
        self.kept = True

    def __exit__(self, exc_type, exc, tb) -> Literal[False]:
        if exc_type is not None and not self.kept:
            shutil.rmtree(self.path, ignore_errors=True)
            return False
        try:
            self._commit()
        except BaseException:
            if not self.kept and not self.committed:
                shutil.rmtree(self.path, ignore_errors=True)
            raise
        return False

    def _commit(self) -> None:
        from covert_nmpc.interrupts import holding_interrupts

        with holding_interrupts() as held:
            if self.target.exists():
                shutil.rmtree(self.target)
            self.path.rename(self.target)
            self.committed = True
        if held.received:
            raise KeyboardInterrupt


def save_npz(path: Path, fmt: str, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    """Arrays and a JSON ``meta`` (tagged with format ``fmt``) as one compressed .npz, atomically."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, meta=np.array(json.dumps(dict(meta, format=fmt), sort_keys=True)), **arrays)  # type: ignore[arg-type]  # names, not flags
    atomic_write_bytes(Path(path), buffer.getvalue())


def load_npz(
    path: Path, fmt: str, names: Iterable[str], optional: Iterable[str] = ()
) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read what :func:`save_npz` wrote: the arrays ``names`` and those of ``optional``
    the file has; a wrong format or a damaged file (truncated, not a zip archive, a
    broken member) is an InputError naming the file."""
    from covert_nmpc.errors import InputError

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("format") != fmt:
                raise InputError(str(path), f"not a {fmt} file (format {meta.get('format')!r})")
            arrays = {name: data[name] for name in names}
            arrays.update({name: data[name] for name in optional if name in data.files})
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError(str(path), f"no such {fmt} file") from None
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as err:
        raise InputError(str(path), f"damaged {fmt} file, cannot read it ({type(err).__name__}: {err})") from None
    return meta, arrays
