"""ament_python build of us_perception (executables are installed to lib/us_perception, as ros2 run expects)."""
from glob import glob

from setuptools import find_packages, setup

PACKAGE = "us_perception"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    # committed U-Net weights + card; the C source of the confidence solver kernel (compiled on first use)
    package_data={PACKAGE: ["models/*.pt", "models/*.json", "models/*.md", "confidence/*.c"]},
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + PACKAGE]),
        ("share/" + PACKAGE, ["package.xml"]),
        ("share/" + PACKAGE + "/config", glob("config/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    description="U-Net seroma segmentation, image features and Karamalis confidence map, with their nodes",
    license="Apache-2.0",
    entry_points={"console_scripts": [
        "segmentation_node = us_perception.segmentation_node:main",
        "confidence_node = us_perception.confidence_node:main",
    ]},
)
