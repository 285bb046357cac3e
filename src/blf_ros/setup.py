from setuptools import find_packages, setup

package_name = "blf_ros"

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
    maintainer="blf-swarm maintainers",
    maintainer_email="maintainers@blf-swarm.invalid",
    description="ROS glue shared by the blf agent and simulator nodes: interface, wire encoding, executor.",
    license="Apache-2.0",
)
