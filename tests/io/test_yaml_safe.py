"""io/yaml_safe: libyaml's safe loader builds what yaml.safe_load builds, and fails as it does."""
from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from spin_att_nodes.io import yaml_safe
from spin_att_nodes.pipeline.registry import default_params_file

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("path", [default_params_file(), ROOT / "bags" / "mica_small" / "metadata.yaml"],
                         ids=["params", "metadata"])
def test_the_project_files_load_as_with_pyyamls_own_safe_loader(path: Path | None) -> None:
    assert path is not None
    text = path.read_text()
    assert yaml_safe.safe_load(text) == yaml.safe_load(text)


def test_the_loader_is_libyamls_where_pyyaml_has_it() -> None:
    assert yaml_safe.SafeLoader is (yaml.CSafeLoader if yaml.__with_libyaml__ else yaml.SafeLoader)


@pytest.mark.parametrize("text", ["a: [1, 2", "a: b: c", "!!python/object:os.system {}"])
def test_bad_or_unsafe_yaml_raises_a_yaml_error(text: str) -> None:
    with pytest.raises(yaml.YAMLError):
        yaml_safe.safe_load(text)
