"""The large-data Fast DDS profile: set for the package's children, never over the user's choice,
and it carries every best-effort LiDAR cloud of the bundled bag to a subscriber in another process."""

from __future__ import annotations

import subprocess
import sys

import pytest
from sensor_msgs.msg import PointCloud2

from splatblox_ros.ros.dds import PROFILE_VARS, dds_env, large_data_profile
from splatblox_ros.ros.qos import SENSOR_BUFFER_QOS
from splatblox_ros.tools.demo import default_bag


def test_the_profile_is_set_unless_the_user_chose_one_or_another_rmw():
    assert large_data_profile().is_file()
    env = dds_env({"PATH": "/bin"})
    assert all(env[v] == str(large_data_profile()) for v in PROFILE_VARS) and env["PATH"] == "/bin"
    mine = dds_env({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/my_profile.xml"})
    assert mine == {"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/my_profile.xml"}
    assert dds_env({"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}) == {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}


@pytest.mark.ros
@pytest.mark.slow
def test_every_best_effort_cloud_reaches_a_subscriber_in_another_process(ros):
    # This process took the profile from conftest (as a node started by splatblox-launch does); the
    # player is a child with dds_env(). Fast DDS's defaults delivered 2-12 of these 81 clouds.
    clouds = ros.subscribe(PointCloud2, "/ouster/points", SENSOR_BUFFER_QOS)
    p = subprocess.run([sys.executable, "-m", "splatblox_ros.tools.replay", str(default_bag()), "--topics", "/ouster/points",
                        "--wait-subscribers", "20", "--delay", "1"], env=dds_env(), capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr[-2000:]
    assert ros.wait_for(lambda: len(clouds) >= 81, timeout=5.0), f"{len(clouds)} of 81 clouds arrived"
