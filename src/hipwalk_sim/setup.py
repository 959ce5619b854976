from setuptools import find_packages, setup

package_name = "hipwalk_sim"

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
        "Plant simulator of the pneumatically hip-actuated leg: offline closed loop and a "
        "ROS node that stands in for the Arduino driver."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "offline_sim = hipwalk_sim.tools.offline_sim:main",
            "sim_node = hipwalk_sim.ros.sim_node:main",
            "tune = hipwalk_sim.tools.tune:main",
        ],
    },
)
