from glob import glob

from setuptools import find_packages, setup

package_name = "tgn_ros"

# Python dependencies.  requirements.txt pins the exact versions `make venv` installs and the tests
# run on; here each one is allowed from that tested version up to its next major release (the next
# minor release for 0.x versions), so a ROS system's own newer packages are not downgraded.  The
# ROS client library and the message packages are not listed: they come from the ROS
# installation (package.xml names them for rosdep).
INSTALL_REQUIRES = [
    # the node (tgn_node): arrays, the model (TorchScript; ONNX Runtime is the default backend),
    # the map raster
    "numpy>=2.4.6,<3",
    "torch>=2.13.0,<3",
    "onnxruntime>=1.22.1,<2",
    "opencv-python-headless>=5.1.0.95,<6",
    # the tgn command's core: bags (replay, demo, datasets), parameter files, progress bars
    "mcap>=1.6.0,<2",
    "PyYAML>=6.0.4,<7",
    "tqdm>=4.70.1,<5",
]
EXTRAS_REQUIRE = {
    # tgn simulate / import / render / export --format onnx / the Foxglove scene of tgn replay
    "tools": [
        "eclipse-sumo>=1.28.0,<2",
        "libsumo>=1.28.0,<2",
        "sumolib>=1.28.0,<2",
        "lanelet2>=1.2.3,<2",
        "commonroad-io>=2026.1",
        "matplotlib>=3.11.2,<4",
        "foxglove-sdk>=0.30.3,<0.31",
        "onnx>=1.17.0,<2",
    ],
    # the test suite (test/)
    "test": [
        "pytest>=9.2.0,<10",
        "rosbags>=0.11.9,<0.12",
        "colcon-common-extensions>=0.3.0,<0.4",
    ],
}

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
    install_requires=INSTALL_REQUIRES,
    extras_require=EXTRAS_REQUIRE,
    zip_safe=False,
    maintainer="tgn_ros developers",
    maintainer_email="tgn_ros@example.com",
    description="TrafficGraphNet trajectory prediction as a ROS 2 node",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "tgn_node = tgn_ros.ros:main",
            "tgn = tgn_ros.cli:main",
        ],
    },
)
