"""ament_python build of us_demonstrations: a ROS-free library (bags <-> demonstrations <-> models)."""
from setuptools import find_packages, setup

PACKAGE = "us_demonstrations"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Recorded demonstrations: topic contract, rosbag2 MCAP writer / reader, training arrays, training from bags",
    license="Apache-2.0",
)
