"""ament_python build of us_sim_bridge (executables are installed to lib/us_sim_bridge, as ros2 run expects)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "us_sim_bridge"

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
    description="PyBullet Panda + breast phantom + ultrasound probe simulator, phantom geometry, scenarios and scripted clinician",
    license="Apache-2.0",
    entry_points={"console_scripts": ["sim_node = us_sim_bridge.sim_node:main",
                                    "clinician_node = us_sim_bridge.clinician_node:main",
                                    "fault_relay = us_sim_bridge.fault_relay_node:main"]},
)
