from glob import glob

from setuptools import find_packages, setup

package_name = "tgn_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["tgn_ros", "tgn_ros.*", "msg_adapters", "msg_adapters.*"]),
    package_data={"tgn_ros": ["data/*"]},
    include_package_data=True,
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/params", glob("params/*.yaml")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="tgn_ros developers",
    maintainer_email="tgn_ros@example.com",
    description="TrafficGraphNet trajectory prediction as a ROS 2 node",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "tgn_node = tgn_ros.ros:main",
            "tgn = tgn_ros.cli:main",
        ],
    },
)
