"""ament_python build of us_common (a library: no executables)."""
from setuptools import find_packages, setup

PACKAGE = "us_common"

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
    description="Shared node toolkit: robot description, geometry, parameter specs (ROS-free); "
                "message conversions, QoS, parameter declaration, the node main and test helpers (ROS)",
    license="Apache-2.0",
    entry_points={"console_scripts": []},
)
