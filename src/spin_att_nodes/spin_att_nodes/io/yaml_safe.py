"""Safe YAML loading through libyaml where PyYAML was built with it.

``yaml.CSafeLoader`` builds the same Python objects as ``yaml.safe_load`` (the resolver and
constructor are the same; only the scanner and parser are libyaml's C) and raises the same
``yaml.YAMLError`` classes, with libyaml's wording. On this project's files it is ~10x faster:
``config/params.yaml`` 25 -> 2.6 ms, the 60 s flight's ``metadata.yaml`` 13 -> 1.8 ms, read on the
start-up path of every ``spin-att process`` and ``graph`` and at each bag's opening. The one
YAML reader of the package (parameter files, bag metadata, scenarios).
"""
from __future__ import annotations

from typing import Any

import yaml

SafeLoader: type = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
"""libyaml's safe loader, or PyYAML's own where it was built without libyaml."""


def safe_load(text: str) -> Any:
    """``yaml.safe_load(text)``, parsed by :data:`SafeLoader`."""
    return yaml.load(text, Loader=SafeLoader)
