"""ament_python build of us_promp_core: a ROS-free library (no nodes, no executables, no config)."""
from setuptools import find_packages, setup

PACKAGE = "us_promp_core"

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
    description="Interval interaction ProMP core (ROS-free): fit, condition, predict, phase estimation, model files",
    license="Apache-2.0",
)
