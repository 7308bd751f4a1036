"""Writing output files so that a reader never sees half of one; naming input files by content."""

from __future__ import annotations

import contextlib
import hashlib
import io
import os
import secrets
from collections.abc import Mapping
from pathlib import Path

import numpy as np


def write_text_atomically(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` (UTF-8, ``\\n`` line ends as given) as :func:`write_bytes_atomically`."""
    write_bytes_atomically(path, text.encode("utf-8"))


def write_bytes_atomically(path: str | os.PathLike, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder, renamed over
    ``path`` once complete; the folder is created if missing. On failure (OSError) ``path`` is
    as it was and no temporary is left.

    The temporary file is created as ``open(path, "w")`` would create ``path`` (mode 0666
    less the umask), so the result is readable as any other output file, not private to the
    writer as a ``tempfile.mkstemp`` file (0600) would be.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    while True:
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
        try:
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
            break
        except FileExistsError:  # another writer's temporary: draw another name
            continue
    try:
        with os.fdopen(fd, "wb") as handle:
            handle.write(data)
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


def write_npz_atomically(
    path: str | os.PathLike, arrays: Mapping[str, np.ndarray], compressed: bool = False
) -> None:
    """Write ``arrays`` as a numpy .npz file at ``path`` exactly (no suffix added), as
    :func:`write_bytes_atomically`: a reader never finds half an archive."""
    buffer = io.BytesIO()
    (np.savez_compressed if compressed else np.savez)(buffer, **arrays)
    write_bytes_atomically(path, buffer.getvalue())


def sha256_of_files(*paths: str | os.PathLike) -> str:
    """Hex SHA-256 of the files' contents in order, each preceded by its length (so that no
    two different splits of the same bytes hash alike). Raises OSError for an unreadable one."""
    digest = hashlib.sha256()
    for path in paths:
        with open(path, "rb") as handle:
            digest.update(os.fstat(handle.fileno()).st_size.to_bytes(8, "little"))
            while chunk := handle.read(1 << 20):
                digest.update(chunk)
    return digest.hexdigest()
