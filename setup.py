"""ament_python package `flexrobot`: flexrobot_sim + flexrobot_fatigue, nodes and the `flexrobot` CLI."""

import re
from glob import glob
from pathlib import Path

from setuptools import find_packages, setup
from setuptools.dist import Distribution

PACKAGE = "flexrobot"
HERE = Path(__file__).parent
VERSION = re.search(r"<version>([^<]+)</version>", (HERE / "package.xml").read_text()).group(1)

NODES = {
    "sim_node": "flexrobot_sim.nodes.sim_node:main",
    "recorder_node": "flexrobot_sim.nodes.recorder_node:main",
    "player_node": "flexrobot_sim.nodes.player_node:main",
    "fatigue_node": "flexrobot_fatigue.nodes.fatigue_node:main",
    "lifetime_monitor": "flexrobot_fatigue.nodes.lifetime_monitor:main",
}

_InstallDataBase = Distribution().get_command_class("install_data")


class InstallData(_InstallDataBase):
    """`setup.py install_data --install-dir DIR` (the Makefile puts share/ into the venv with it)
    without creating the deprecated `install` command only to inherit options DIR already gives;
    run as part of an install (colcon), it takes them from `install` as before."""

    def finalize_options(self) -> None:
        if self.install_dir is None:
            super().finalize_options()


setup(
    name=PACKAGE,
    cmdclass={"install_data": InstallData},
    version=VERSION,
    description="Elastic-link robot design from representative load cases, with fatigue lifetime",
    packages=find_packages(include=["flexrobot_common", "flexrobot_common.*", "flexrobot_sim", "flexrobot_sim.*", "flexrobot_fatigue", "flexrobot_fatigue.*"]),
    python_requires=">=3.11",
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", sorted(glob("config/*.yaml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="flexrobot developers",
    maintainer_email="dev@flexrobot.invalid",
    license="Apache-2.0",
    entry_points={
        "console_scripts": ["flexrobot = flexrobot_sim.cli:main"]
        + [f"{exe} = {target}" for exe, target in NODES.items()],
    },
)
