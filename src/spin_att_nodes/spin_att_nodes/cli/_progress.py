"""Progress reporting for long CLI loops: a tqdm bar, or plain lines when ``CI=true``."""
from __future__ import annotations

import os
import sys
from collections.abc import Iterable, Iterator
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")


def progress(items: Iterable[T], total: int | None, desc: str, unit: str = "it") -> Iterator[T]:
    """Yield ``items`` while showing progress on stderr (every 10% as a plain line under CI)."""
    if os.environ.get("CI", "").lower() != "true":
        yield from tqdm(items, total=total, desc=desc, unit=unit, file=sys.stderr, leave=False)
        return
    step = max(1, (total or 0) // 10)
    count = 0
    for count, item in enumerate(items, start=1):
        if total and (count % step == 0 or count == total):
            print(f"{desc}: {count}/{total} {unit}", file=sys.stderr, flush=True)
        yield item
    if not total:
        print(f"{desc}: {count} {unit}", file=sys.stderr, flush=True)
