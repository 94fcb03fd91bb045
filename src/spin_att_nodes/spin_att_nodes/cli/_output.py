"""A failed command leaves no output behind (``report``, ``export-if``, ``import-if``)."""
from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def removed_on_failure(path: Path) -> Iterator[None]:
    """Undo ``path`` if the body raises (any exception, Ctrl-C included): remove it if it did not
    exist before, empty it again if it was an empty directory. Anything else is left alone."""
    path = Path(path)
    was_empty_dir = path.is_dir() and not any(path.iterdir())
    existed = path.exists() or path.is_symlink()
    try:
        yield
    except BaseException:
        if not existed:
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path, ignore_errors=True)
            else:
                path.unlink(missing_ok=True)
        elif was_empty_dir:
            for child in path.iterdir():
                shutil.rmtree(child, ignore_errors=True) if child.is_dir() else child.unlink(missing_ok=True)
        raise
