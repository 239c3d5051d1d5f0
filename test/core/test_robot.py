"""core.robot finds the installed share folder as ament_index_python does, without importing it."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from splatblox_ros.core.robot import ament_share_dir


def _prefix(root: Path, name: str, packages: tuple[str, ...]) -> str:
    index = root / name / "share" / "ament_index" / "resource_index" / "packages"
    index.mkdir(parents=True)
    for p in packages:
        (index / p).write_text("")
    return str(root / name)


@pytest.mark.parametrize("order", [("a", "b", "c"), ("c", "b", "a"), ("b", "missing", "a"), ("missing", "", "c")])
def test_ament_share_dir_matches_ament_index_python(tmp_path, monkeypatch, order):
    """Several prefixes (one listing no package, a missing folder, an empty entry): same share folder
    as get_package_share_directory, the first prefix listing the package wins; same not-found cases."""
    prefixes = {"a": _prefix(tmp_path, "a", ("splatblox_ros", "other")), "b": _prefix(tmp_path, "b", ("other",)),
                "c": _prefix(tmp_path, "c", ("splatblox_ros",)), "missing": str(tmp_path / "missing"), "": ""}
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(prefixes[k] for k in order))
    for package in ("splatblox_ros", "other"):
        try:
            want = Path(get_package_share_directory(package, print_warning=False))
        except PackageNotFoundError:
            with pytest.raises(LookupError):
                ament_share_dir(package)
        else:
            assert ament_share_dir(package) == want
    with pytest.raises(PackageNotFoundError):
        get_package_share_directory("absent", print_warning=False)
    with pytest.raises(LookupError):
        ament_share_dir("absent")


@pytest.mark.parametrize("value", [None, ""])
def test_ament_share_dir_without_a_prefix_path(monkeypatch, value):
    if value is None:
        monkeypatch.delenv("AMENT_PREFIX_PATH", raising=False)
    else:
        monkeypatch.setenv("AMENT_PREFIX_PATH", value)
    with pytest.raises(EnvironmentError):
        get_package_share_directory("splatblox_ros", print_warning=False)
    with pytest.raises(LookupError, match="AMENT_PREFIX_PATH"):
        ament_share_dir("splatblox_ros")
