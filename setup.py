"""ament_python package setup: works with colcon in a Jazzy workspace and with pip in a venv."""

import os
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "splatblox_ros"

# Executables: `ros2 run splatblox_ros <name>` (nodes) and console scripts (tools).
NODES = {
    "segmentation": "splatblox_ros.nodes.segmentation:main",
    "gsplat_mapper": "splatblox_ros.nodes.gsplat_mapper:main",
    "lidar_esdf": "splatblox_ros.nodes.lidar_esdf:main",
    "esdf_fusion": "splatblox_ros.nodes.esdf_fusion:main",
    "mppi_follower": "splatblox_ros.nodes.mppi_follower:main",
    "sim": "splatblox_ros.nodes.sim:main",
}
TOOLS = {
    "splatblox-replay": "splatblox_ros.tools.replay:main",
    "splatblox-record": "splatblox_ros.tools.record:main",
    "splatblox-bench": "splatblox_ros.tools.bench:main",
    "splatblox-launch": "splatblox_ros.tools.launch:main",
    "splatblox-demo": "splatblox_ros.tools.demo:main",
    "splatblox-sim-bag": "splatblox_ros.tools.sim_bag:main",
    "splatblox-navbench": "splatblox_ros.tools.navbench:main",
    "splatblox-frame": "splatblox_ros.tools.frame:main",
    "splatblox-dataset-to-bag": "splatblox_ros.tools.dataset_to_bag:main",
    "splatblox-soak": "splatblox_ros.tools.soak:main",
    "splatblox-reliability": "splatblox_ros.tools.reliability:main",
}



def _tree(top: str) -> list[tuple[str, list[str]]]:
    """data_files entries installing every file under ``top`` (bundled bags are folders)."""
    out: dict[str, list[str]] = {}
    for f in glob(f"{top}/**/*", recursive=True):
        if os.path.isfile(f):
            out.setdefault(f"share/{PACKAGE}/{os.path.dirname(f)}", []).append(f)
    return sorted(out.items())


setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "test.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.xml")),
        (f"share/{PACKAGE}/config/robots", glob("config/robots/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
    ]
    + _tree("bags"),
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="splatblox_ros developers",
    maintainer_email="splatblox@example.org",
    description="Traversability-aware Gaussian-splat mapping and MPPI navigation for ROS 2 Jazzy",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={"console_scripts": [f"{k} = {v}" for k, v in {**NODES, **TOOLS}.items()]},
)
