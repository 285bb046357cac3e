<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>blf_core</name>
  <version>0.1.0</version>
  <description>Pure-numpy core of blf-swarm (no rclpy): quadcopter dynamics (eqs. 6-8), BLF altitude/translational/attitude control (Theorems 1-2, Section V), high-pass consensus filters (Section IV), barrier checker and offline engine.</description>
  <maintainer email="maintainers@blf-swarm.invalid">blf-swarm maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- blf-tune checks an explicit storage URL with SQLAlchemy (optuna's own storage layer) -->
  <exec_depend>python3-sqlalchemy</exec_depend>
  <!-- optuna (blf-tune's search, PyPI "optuna") has no rosdep key in ros/rosdistro
       rosdep/python.yaml: on a system ROS 2 it comes from requirements/tools.txt
       (pip), in the wheel environment from requirements/lock.txt; likewise dask and
       distributed (blf-sweep's parallel engine, PyPI "dask", "distributed") -->

  <!-- the repository's test suite (test/) covers every package; its general
       test-only imports (pytest, scipy) and plugins are declared here -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-scipy</test_depend>
  <!-- pytest.ini sets timeout = 300: a pytest-timeout option -->
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- the fast loop of scripts/test.sh runs on two pytest-xdist workers (-n 2) -->
  <test_depend>python3-pytest-xdist</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
