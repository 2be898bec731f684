"""Small file helpers: outputs are written whole or not at all."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from numpy.typing import NDArray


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

    from harmonic_gait.exceptions import ConfigError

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
