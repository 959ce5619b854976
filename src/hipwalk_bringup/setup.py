from glob import glob

from setuptools import find_packages, setup

package_name = "hipwalk_bringup"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
        ("share/" + package_name + "/config", sorted(glob("config/*.yaml") + glob("config/*.xml"))),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="hipwalk developers",
    maintainer_email="dev@hipwalk.invalid",
    description=(
        "Configuration of hipwalk (robot, actuator, gains, gaits) and the entry points "
        "that wire the graph."),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "bringup = hipwalk_bringup.ros.bringup:main",
            "echo = hipwalk_bringup.ros.echo:main",
            "record = hipwalk_bringup.ros.recorder:main",
            "report = hipwalk_bringup.tools.report:main",
            "experiments = hipwalk_bringup.tools.experiments:main",
        ],
    },
)
