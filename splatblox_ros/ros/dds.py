"""The DDS settings of the processes this package starts: a large-data Fast DDS profile.

Fast DDS's defaults lose most best-effort LiDAR clouds between processes (docs/dds.md has the
measurement); ``config/fastdds_large_data.xml`` enlarges the shared-memory segments and the UDP
socket buffers. :func:`dds_env` puts it into a child's environment unless the user chose a profile
(or another RMW) already: an explicit choice always wins.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from splatblox_ros.core.robot import config_dir

#: Fast DDS 2.x (Jazzy) reads the first; Fast DDS 3.x the second.
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")


def large_data_profile() -> Path:
    """The package's Fast DDS profile (installed with the config files)."""
    return config_dir() / "fastdds_large_data.xml"


def dds_env(env: Mapping[str, str] | None = None) -> dict[str, str]:
    """A copy of ``env`` (default: this process's environment) with the large-data profile set.

    Unchanged when ``RMW_IMPLEMENTATION`` names another middleware or either profile variable is
    already set (the user's choice).
    """
    out = dict(os.environ if env is None else env)
    rmw = out.get("RMW_IMPLEMENTATION") or "rmw_fastrtps_cpp"
    if rmw.startswith("rmw_fastrtps") and not any(out.get(v) for v in PROFILE_VARS):
        profile = large_data_profile()
        if profile.is_file():
            out.update(dict.fromkeys(PROFILE_VARS, str(profile)))
    return out
