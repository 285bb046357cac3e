from setuptools import find_packages, setup

package_name = "blf_agent"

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
    description="One rclpy node per quadcopter running the distributed BLF formation controller.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "agent = blf_agent.agent_node:run",
            "blf-agent = blf_agent.agent_node:run",
            "smoke = blf_agent.smoke:main",
            "blf-topic = blf_agent.topic_tool:main",
        ],
    },
)
