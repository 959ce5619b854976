from setuptools import find_packages, setup

package_name = "hipwalk_driver"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="hipwalk developers",
    maintainer_email="dev@hipwalk.invalid",
    description=(
        "Bridge between the hipwalk Arduino (sensors in, valve current out, over serial) "
        "and the ROS graph."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "driver_node = hipwalk_driver.ros.driver_node:main",
            "arduino_emulator = hipwalk_driver.tools.arduino_emulator:main",
            "arduino_simavr = hipwalk_driver.tools.arduino_simavr:main",
            "flash = hipwalk_driver.tools.flash:main",
            "calibrate = hipwalk_driver.tools.calibrate:main",
            "rig_check = hipwalk_driver.tools.rig_check:main",
        ],
    },
)
