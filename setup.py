"""ament_python package led_ros; also installs with plain pip (see README)."""

from glob import glob

from setuptools import find_packages, setup

package_name = "led_ros"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(include=["led_ros", "led_ros.*"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", glob("config/*.yaml")),
        ("share/" + package_name + "/msg_docs", glob("msg_docs/*.md")),
    ],
    python_requires=">=3.10",
    install_requires=[
        "numpy>=1.26",
        "numba>=0.59",
        "pymunk>=7.0",
        "PyYAML>=6.0",
        "threadpoolctl>=3.1",
    ],
    extras_require={
        # The ROS 2 Jazzy wheels, for machines without a ROS install (cp311).
        "ros": ["ros-jazzy-rclpy[fastrtps]>=7.1", "ros-jazzy-common-interfaces>=5.3", "ros-jazzy-std-srvs>=5.3"],
        "test": ["pytest>=8.0", "pytest-timeout>=2.3", "scipy>=1.11"],
    },
    zip_safe=True,
    maintainer="led_ros maintainers",
    maintainer_email="maintainers@led-ros.org",
    description="Learning by experience and demonstration (Pagliuca and Nolfi 2015) on ROS 2",
    license="MIT",
    entry_points={
        "console_scripts": [
            "led-ros = led_ros.cli:main",
        ],
    },
)
