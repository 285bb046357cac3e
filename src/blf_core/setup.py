from setuptools import find_packages, setup

package_name = "blf_core"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", ["resource/" + package_name]),
        ("share/" + package_name, ["package.xml"]),
    ],
    install_requires=["setuptools"],
    # colcon test runs pytest (pytest.ini here: this package's part of the repository's test/)
    extras_require={"test": ["pytest"]},
    zip_safe=True,
    maintainer="blf-swarm maintainers",
    maintainer_email="maintainers@blf-swarm.invalid",
    description=(
        "Pure-numpy core of blf-swarm: quadcopter dynamics, BLF formation controllers, "
        "consensus filters, offline engine."
    ),
    license="Apache-2.0",
    entry_points={
        "console_scripts": [
            "blf-run = blf_core.tools.cli:run_main",
            "blf-check = blf_core.tools.cli:check_main",
            "blf-report = blf_core.tools.report:main",
            "blf-compare = blf_core.tools.compare:main",
            "blf-robustness = blf_core.studies.robustness:main",
            "blf-tune = blf_core.studies.tune:main",
            "blf-sweep = blf_core.studies.sweep:main",
        ],
    },
)
