"""Small file helpers: outputs are written whole or not at all, and checked first.

The ``check_*`` functions look at a path a user named before any work starts, so that a
missing folder or a wrong suffix is a one-line error and not a traceback after minutes
of simulation: a file output (``-o FILE``) needs an existing, writable folder and one of
the suffixes its writer knows; a folder output (``--out DIR``) is created when it is
written, so only its nearest existing ancestor must be a writable folder.
"""

from __future__ import annotations

import contextlib
import errno
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

from harmonic_gait.exceptions import ConfigError

if TYPE_CHECKING:
    from numpy.typing import NDArray

FIGURE_SUFFIXES: Final[tuple[str, ...]] = (".png", ".svg")
"""Suffixes of the figures the package draws (the format follows the suffix)."""

TABLE_SUFFIXES: Final[tuple[str, ...]] = (".csv", ".npz")
"""Suffixes of frame and joint tables: CSV text or compressed NumPy arrays."""

GAIT_SUFFIXES: Final[tuple[str, ...]] = (".toml",)
"""Suffix of gait files."""

JSON_SUFFIXES: Final[tuple[str, ...]] = (".json",)
"""Suffix of JSON summaries."""

VIDEO_SUFFIXES: Final[tuple[str, ...]] = (".mp4", ".mkv", ".mov")
"""File suffixes a video is written to (H.264 in each container,
:func:`harmonic_gait.viz.render.render_video`)."""

_LIBRARY_CALL: Final[str] = "<library call>"


def check_input_file(path: str | Path, *, source: str = _LIBRARY_CALL) -> Path:
    """Check that ``path`` names an existing file (a gait, robot or study file).

    Args:
        path: the file a user named.
        source: where the path came from (a flag such as ``"--gait"``), for the message.

    Raises:
        ConfigError: the path does not exist or is a folder.
    """
    path = Path(path)
    if not path.exists():
        reason = os.strerror(errno.ENOENT)
    elif not path.is_file():
        reason = os.strerror(errno.EISDIR)
    else:
        return path
    raise ConfigError(source, "path", str(path), f"cannot read the file: {reason}")


def check_output_file(
    path: str | Path, suffixes: Sequence[str], *, source: str = _LIBRARY_CALL
) -> Path:
    """Check, before any work, that a file can be written at ``path``.

    Args:
        path: the file to be written.
        suffixes: the allowed suffixes, lower case with the dot (e.g. ``(".csv", ".npz")``);
            the check ignores the suffix's case.
        source: where the path came from (a flag such as ``"-o"``), for the message.

    Raises:
        ConfigError: another suffix; ``path`` is a folder; its folder does not exist (a file
            output never creates folders) or cannot be written in.
    """
    path = Path(path)
    if path.suffix.lower() not in suffixes:
        raise ConfigError(
            source, "path", str(path), f"the file name must end in {' or '.join(suffixes)}"
        )
    if path.is_dir():
        raise ConfigError(source, "path", str(path), "is a folder; give a file name")
    folder = path.parent
    if not folder.is_dir():
        raise ConfigError(
            source,
            "path",
            str(path),
            f"folder {folder} does not exist; create it first (only --out folders are created)",
        )
    _check_writable(folder, path, source)
    return path


def check_output_folder(path: str | Path, *, source: str = _LIBRARY_CALL) -> Path:
    """Check, before any work, that the folder ``path`` exists or can be created.

    Nothing is created here: the writers create the folder when they write into it.

    Args:
        path: the output folder.
        source: where the path came from (a flag such as ``"--out"``), for the message.

    Raises:
        ConfigError: ``path`` or its nearest existing ancestor is a file, or that ancestor
            cannot be written in.
    """
    path = Path(path)
    try:
        ancestor = next(p for p in (path, *path.parents) if p.exists())
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError(
            source, "path", str(path), f"cannot look at the folder: {reason}"
        ) from None
    if not ancestor.is_dir():
        what = "is a file" if ancestor == path else f"is inside the file {ancestor}"
        raise ConfigError(source, "path", str(path), f"{what}; give a folder")
    _check_writable(ancestor, path, source)
    return path


def _check_writable(folder: Path, path: Path, source: str) -> None:
    """Create and remove a probe file in ``folder``, as :func:`atomic_path` will write there.

    A probe, not :func:`os.access`: access() says yes to root even where nothing can be
    created (``/proc``), and it does not see read-only mounts of every kind.
    """
    try:
        fd, probe = tempfile.mkstemp(prefix=".hgait-probe-", dir=folder)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError(
            source, "path", str(path), f"cannot write in folder {folder}: {reason}"
        ) from None
    os.close(fd)
    os.unlink(probe)


@contextlib.contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    If the body raises, the temporary file is removed and ``path`` is untouched, so a
    reader never sees a half-written file.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.chmod(tmp_path, 0o666 & ~_umask())  # mkstemp makes 0600; use the usual mode
        os.replace(tmp_path, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp_path.unlink()
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_text_atomic(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` whole or not at all."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def write_npz(path: str | Path, **arrays: object) -> Path:
    """Write arrays to a compressed ``.npz`` file, whole or not at all."""
    import numpy as np

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]
    return Path(path)


def write_csv(
    path: str | Path,
    header: Sequence[str],
    columns: Sequence[object] | NDArray[Any],
    *,
    float_format: str = "%.10g",
) -> Path:
    """Write columns (numeric arrays or sequences of strings) as CSV, whole or not at all.

    Args:
        path: the file to write.
        header: one name per column.
        columns: one array (n,) per column (or a 2-D array, one row per column); float arrays are formatted with
            ``float_format``, integer and string columns as they are.
    """
    import numpy as np

    if len(header) != len(columns):
        raise ValueError(f"{len(header)} names for {len(columns)} columns")
    cells = []
    for col in columns:
        arr = np.asarray(col)
        if arr.dtype.kind == "f":
            cells.append(np.char.mod(float_format, arr))
        else:
            cells.append(arr.astype(str))
    body = np.column_stack(cells) if cells else np.empty((0, 0), dtype=str)
    with atomic_path(path) as tmp, open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(",".join(header) + "\n")
        fh.writelines(",".join(row) + "\n" for row in body)
    return Path(path)


def read_toml(path: str | Path, *, what: str = "file") -> dict[str, Any]:
    """Parse a TOML file (a gait, robot or study file).

    Raises:
        ConfigError: the file cannot be read or is not TOML; one line naming the file.
    """
    import tomllib

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise ConfigError(
            str(path), "<file>", str(path), f"cannot read {what}: {reason}"
        ) from None
    try:
        return tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(str(path), "<file>", path.name, f"not valid TOML: {exc}") from None
