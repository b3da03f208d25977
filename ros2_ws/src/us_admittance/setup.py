"""ament_python build of us_admittance (executables are installed to lib/us_admittance, as ros2 run expects)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "us_admittance"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="Cartesian admittance control, Pinocchio differential IK and safety supervisor, with admittance_node",
    license="Apache-2.0",
    entry_points={"console_scripts": ["admittance_node = us_admittance.admittance_node:main"]},
)
