"""Atomic output: files and directories written under a temporary name, then renamed;
npz files with a JSON header."""

from __future__ import annotations

import io
import json
import os
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Iterable, Iterator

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


@contextmanager
def staged_directory(target: Path) -> Iterator[Path]:
    """Build a directory under a hidden temporary name beside ``target``; when the
    block succeeds, put it in place of ``target`` (replacing an old one), else remove
    it. Readers see the old directory or the whole new one, never half of it."""
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{target.name}.", suffix=".partial", dir=target.parent))
    os.chmod(tmp, 0o777 & ~_umask())
    try:
        yield tmp
        if target.exists():
            shutil.rmtree(target)
        tmp.rename(target)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def save_npz(path: Path, fmt: str, meta: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    """Arrays and a JSON ``meta`` (tagged with format ``fmt``) as one compressed .npz, atomically."""
    buffer = io.BytesIO()
    np.savez_compressed(buffer, meta=np.array(json.dumps(dict(meta, format=fmt), sort_keys=True)), **arrays)
    atomic_write_bytes(Path(path), buffer.getvalue())


def load_npz(path: Path, fmt: str, names: Iterable[str]) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read what :func:`save_npz` wrote; a wrong format or a broken file is an InputError."""
    from covert_nmpc.errors import InputError

    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            if meta.get("format") != fmt:
                raise InputError(str(path), f"not a {fmt} file (format {meta.get('format')!r})")
            arrays = {name: data[name] for name in names}
    except InputError:
        raise
    except (OSError, KeyError, ValueError) as err:
        raise InputError(str(path), f"cannot read {fmt} file: {err}") from None
    return meta, arrays
