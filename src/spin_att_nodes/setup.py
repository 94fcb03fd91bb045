"""ament_python package for spin_att (also pip-installable for the offline CLI)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "spin_att_nodes"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test", "tests"]),
    package_data={PACKAGE: ["data/*", "data/**/*", "msg/*.msg"]},
    include_package_data=True,
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml")),
        (f"share/{PACKAGE}/launch", glob("launch/*.py")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="spin_att developers",
    maintainer_email="dev@example.com",
    description="GPS attitude determination for a spinning sounding rocket.",
    license="BSD-3-Clause",
    entry_points={
        "console_scripts": [
            "spin-att = spin_att_nodes.cli:console_main",
            "replay = spin_att_nodes.nodes.replay:main",
            "record = spin_att_nodes.nodes.record:main",
            "tracker = spin_att_nodes.nodes.tracker:main",
            "diff_phase = spin_att_nodes.nodes.diff_phase:main",
            "attitude = spin_att_nodes.nodes.attitude:main",
            "mag_hci = spin_att_nodes.nodes.mag_hci:main",
            "attitude_joint = spin_att_nodes.nodes.attitude_joint:main",
            "attitude_smoother = spin_att_nodes.nodes.attitude_smoother:main",
            "frames = spin_att_nodes.nodes.frames:main",
        ],
    },
)
