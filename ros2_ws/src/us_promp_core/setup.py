"""ament_python build of us_promp_core: the ROS-free library and the ``promp_navigator`` node (lib/us_promp_core)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "us_promp_core"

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
    description="Interval interaction ProMP core (ROS-free): fit, condition, predict, phase estimation, model files, "
                "navigation; the promp_navigator node",
    license="Apache-2.0",
    entry_points={"console_scripts": ["promp_navigator = us_promp_core.navigator_node:main"]},
)
