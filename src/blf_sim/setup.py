import glob
import os

from setuptools import find_packages, setup

package_name = "blf_sim"

# setuptools resolves data_files sources against the current directory, which is this
# file's directory under colcon (ament_python runs setup.py from the package folder);
# colcon also wants them relative. The scenario and topology files stay in the
# repository's config/ (two levels up) and are installed to share/blf_sim/config,
# where blf_ros.share finds them through the ament index.
HERE = os.path.dirname(os.path.abspath(__file__))
CONFIG_DIR = os.path.normpath(os.path.join(HERE, "..", "..", "config"))


def files(pattern, required=False):
    """Files matching *pattern* (relative to this directory), as paths relative to it."""
    found = sorted(p for p in glob.glob(os.path.join(HERE, pattern)) if os.path.isfile(p))
    if required and not found:
        # not SystemExit: distutils' run_setup (colcon reads data_files with it) swallows that one
        raise FileNotFoundError(
            f"blf_sim/setup.py: no file matches {os.path.normpath(os.path.join(HERE, pattern))}: "
            f"the scenario and topology YAML files must be in {CONFIG_DIR} "
            "(the repository's config/ folder)"
        )
    return [os.path.relpath(p, HERE) for p in found]


data_files = [
    ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
    ("share/" + package_name, ["package.xml"]),
    ("share/" + package_name + "/config", files("../../config/*.yaml", required=True) + files("../../config/*.rviz")),
]
launch_files = files("launch/*.launch.py")
if launch_files:
    data_files.append(("share/" + package_name + "/launch", launch_files))

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test", "launch"]),
    data_files=data_files,
    install_requires=["setuptools"],
    # colcon test runs pytest (pytest.ini here: this package's part of the repository's test/)
    extras_require={"test": ["pytest"]},
    zip_safe=True,
    maintainer="blf-swarm maintainers",
    maintainer_email="maintainers@blf-swarm.invalid",
    description="Simulator node integrating the quadcopter swarm in lockstep with the agent nodes.",
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "sim = blf_sim.sim_node:run",
            "blf-sim = blf_sim.sim_node:run",
            "bag = blf_sim.bag_node:run",
            "relay = blf_sim.relay_node:main",
            "blf-launch = blf_sim.launch:main",
            "blf-bench = blf_sim.bench:main",
            "blf-topology = blf_sim.topology_tool:main",
        ],
    },
)
