from setuptools import find_packages, setup

package_name = "hipwalk_control"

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
        "ROS-free leg, pneumatic and sliding-mode controller core of hipwalk, and the "
        "trajectory and force controller nodes."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "trajectory_node = hipwalk_control.ros.trajectory_node:main",
            "force_node = hipwalk_control.ros.force_node:main",
            "controllers_node = hipwalk_control.ros.controllers_node:main",
            "parameters_doc = hipwalk_control.tools.parameters_doc:main",
            "passive_gait = hipwalk_control.tools.passive_gait:main",
        ],
    },
)
