"""ament_python build of us_demonstrations: a ROS-free library (bags <-> demonstrations <-> models) and the
recorder node (executables are installed to lib/us_demonstrations, as ros2 run expects)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "us_demonstrations"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={PACKAGE: ["fastdds_recording.xml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Recorded demonstrations: topic contract, rosbag2 MCAP writer / reader, the recorder node, training arrays, training from bags",
    license="Apache-2.0",
    entry_points={"console_scripts": ["recorder_node = us_demonstrations.recorder_node:main"]},
)
