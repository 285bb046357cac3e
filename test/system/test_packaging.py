"""The packages install as ROS packages (issue #14, item 3).

* every module a package imports (at module level or inside a function), starts
  as a subprocess (``python -m pkg.module``, or a ``"blf_x.module"`` string naming a
  workspace module, or ``package="x"``), loads by name (``import_module("x")``) or
  names as a message type (``"pkg/msg/Name"``) is declared in its package.xml
  with a valid rosdep key or ROS package name, and nothing declared is unused;
* ``colcon list --packages-up-to`` of each package lists everything it needs;
* the installed ``share/blf_sim/config`` holds every ``config/*.yaml`` and
  ``blf_ros.share`` finds them by name from any folder.

The dependency checks read only the sources; the install checks read the
install the environment points at (``source scripts/env.sh``), through the
ament index, which is what a user of ``ros2 run`` gets.
"""

import ast
import filecmp
import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from helpers import ROOT

SRC = ROOT / "src"
PACKAGES = sorted(p.parent.name for p in SRC.glob("*/package.xml"))
PY_PACKAGES = [p for p in PACKAGES if (SRC / p / "setup.py").exists()]

# import name -> rosdep key (ros/rosdistro rosdep/python.yaml)
ROSDEP_KEYS = {
    "numpy": "python3-numpy",
    "yaml": "python3-yaml",
    "matplotlib": "python3-matplotlib",
    "scipy": "python3-scipy",
    "tqdm": "python3-tqdm",
    "numba": "python3-numba",
    "pytest": "python3-pytest",
    "hypothesis": "python3-hypothesis",
    "sqlalchemy": "python3-sqlalchemy",  # optuna's storage layer; blf-tune checks --storage with it
    "rosbags": "python3-rosbags-pip",  # a pip key
}
# import name -> PyPI name, for libraries without a rosdep key: each must be named in
# an XML comment of the package.xml of a package that imports it and be listed in
# requirements/tools.txt (how an install on a system ROS 2 gets it)
NO_ROSDEP_KEY = {
    "mcap": "mcap",
    "optuna": "optuna",
    "dask": "dask",
    "distributed": "distributed",
}
# ROS 2 Jazzy packages (ros/rosdistro jazzy/distribution.yaml) that the wheel
# environment (requirements/lock.txt) does not install, so not in its ament index
EXTRA_ROS_PACKAGES = {"launch", "launch_ros", "ros2launch", "rviz2"}
# declared but not used by the package's own sources, with the reason
ALLOWED_UNUSED = {
    # `ros2 launch blf_sim swarm.launch.py` needs the launch verb; nothing imports it
    ("blf_sim", "ros2launch"): "the ros2 launch verb, for share/blf_sim/launch/*.launch.py",
}
RUNTIME_TAGS = {"depend", "exec_depend"}
TEST_TAGS = RUNTIME_TAGS | {"test_depend"}
ALL_TAGS = {
    "depend",
    "build_depend",
    "build_export_depend",
    "buildtool_depend",
    "buildtool_export_depend",
    "exec_depend",
    "test_depend",
    "doc_depend",
}
MSG_TYPE = re.compile(r"^([a-z][a-z0-9_]*)/(?:msg|srv|action)/[A-Z]\w*$")
SHELL_M = re.compile(r"(?:^|\s)-m\s+([A-Za-z_][\w.]*)")


# ---------------------------------------------------------------- helpers


def manifest(pkg):
    """{tag: [dependency names]} of src/<pkg>/package.xml, and its root element."""
    root = ET.parse(SRC / pkg / "package.xml").getroot()
    deps = {}
    for el in root:
        if el.tag in ALL_TAGS:
            deps.setdefault(el.tag, []).append(el.text.strip())
    return deps, root


def declared(pkg, tags):
    deps, _ = manifest(pkg)
    return {name for tag in tags for name in deps.get(tag, [])}


def _toplevel(name):
    return name.split(".")[0]


def used_modules(files):
    """{top-level module: set of 'file:line'} imported, started or named by *files*."""
    out = {}

    def add(mod, f, node):
        out.setdefault(_toplevel(mod), set()).add(f"{f.relative_to(ROOT)}:{node.lineno}")

    for f in files:
        tree = ast.parse(f.read_text(), str(f))
        for node in ast.walk(tree):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    add(alias.name, f, node)
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                add(node.module, f, node)
            elif (
                isinstance(node, ast.Call)
                and node.args
                and isinstance(node.args[0], ast.Constant)
                and isinstance(node.args[0].value, str)
                and getattr(node.func, "attr", getattr(node.func, "id", None)) in ("import_module", "__import__")
            ):
                add(node.args[0].value, f, node)
            elif isinstance(node, (ast.List, ast.Tuple)):
                # [sys.executable, "-m", "blf_agent.agent_node", ...]
                elts = node.elts
                for a, b in zip(elts, elts[1:]):
                    if (
                        isinstance(a, ast.Constant)
                        and a.value == "-m"
                        and isinstance(b, ast.Constant)
                        and isinstance(b.value, str)
                    ):
                        add(b.value, f, node)
            elif (
                isinstance(node, ast.keyword)
                and node.arg == "package"
                and isinstance(node.value, ast.Constant)
                and isinstance(node.value.value, str)
            ):
                # launch_ros Node(package="blf_agent", ...), NodeSpec(..., package=...)
                add(node.value.value, f, node.value)
            elif isinstance(node, ast.Constant) and isinstance(node.value, str):
                if is_workspace_module(node.value):  # "blf_agent.agent_node", started as python -m
                    add(node.value, f, node)
                if m := MSG_TYPE.match(node.value):
                    add(m.group(1), f, node)
                for m in SHELL_M.finditer(node.value):  # "python -m blf_x.y" in a command line
                    if _toplevel(m.group(1)) in PACKAGES:  # (prose such as "-m module" is not)
                        add(m.group(1), f, node)
    return out


def is_workspace_module(name):
    """Whether *name* is a dotted module path of a workspace package ("blf_agent.agent_node")."""
    parts = name.split(".")
    if len(parts) < 2 or parts[0] not in PACKAGES or not all(p.isidentifier() for p in parts):
        return False
    base = SRC / parts[0] / pathlib.Path(*parts)
    return base.with_suffix(".py").is_file() or (base / "__init__.py").is_file()


def local_modules(folder):
    """Module names that are files or packages of *folder* itself (not dependencies)."""
    return {p.stem for p in folder.rglob("*.py")} | {p.name for p in folder.iterdir() if (p / "__init__.py").exists()}


def ros_packages():
    try:
        from ament_index_python import get_packages_with_prefixes
    except ImportError:
        return set()
    return set(get_packages_with_prefixes())


def key_of(mod, known_ros):
    """The package.xml name for a third-party module, None if it has no rosdep key,
    or raise AssertionError if the module is not known."""
    if mod in ROSDEP_KEYS:
        return ROSDEP_KEYS[mod]
    if mod in NO_ROSDEP_KEY:
        return None
    if mod in PACKAGES or mod in known_ros or mod in EXTRA_ROS_PACKAGES:
        return mod
    raise AssertionError(
        f"import {mod!r}: neither a ROS package in the ament index nor in ROSDEP_KEYS / "
        "NO_ROSDEP_KEY of test/system/test_packaging.py: add its rosdep key there"
    )


def third_party(mods):
    return {m: w for m, w in mods.items() if m not in sys.stdlib_module_names and m != "__future__"}


def package_sources(pkg):
    """(runtime files, test files) of an ament_python package; setup.py is the build
    script (its setuptools comes with the ament_python build type) and not counted."""
    runtime, tests = [], []
    for f in sorted((SRC / pkg).rglob("*.py")):
        rel = f.relative_to(SRC / pkg)
        if rel == pathlib.Path("setup.py"):
            continue
        (tests if {"test", "tests"} & set(rel.parts[:-1]) else runtime).append(f)
    return runtime, tests


def suite_usage():
    """Third-party modules of the repository-level test suite (test/, scripts/)."""
    mods = {}
    folders = (ROOT / "test", ROOT / "scripts")
    local = set().union(*(local_modules(folder) for folder in folders))  # test/ imports scripts/ modules
    for folder in folders:
        for m, where in third_party(used_modules(sorted(folder.rglob("*.py")))).items():
            if m not in local:
                mods.setdefault(m, set()).update(where)
    # pytest plugins configured in pytest.ini
    ini = (ROOT / "pytest.ini").read_text()
    if re.search(r"^\s*timeout\s*=", ini, re.M):
        mods.setdefault("pytest_timeout", set()).add("pytest.ini (timeout =)")
    # and on the command line of scripts/test.sh
    if re.search(r"\s-n\s+\d", (ROOT / "scripts" / "test.sh").read_text()):
        mods.setdefault("xdist", set()).add("scripts/test.sh (-n)")
    return mods


SUITE_PLUGINS = {"pytest_timeout": "python3-pytest-timeout", "xdist": "python3-pytest-xdist"}


def run_colcon(*args, cwd):
    pytest.importorskip("colcon_core")
    code = "import sys; from colcon_core.command import main; sys.argv[0] = 'colcon'; sys.exit(main())"
    r = subprocess.run(
        [sys.executable, "-c", code, "--log-base", os.devnull, *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 0, r.stderr
    return r.stdout


# ---------------------------------------------------------------- (a) manifests


@pytest.mark.parametrize("pkg", PACKAGES)
def test_manifest_is_valid_format_3(pkg):
    deps, root = manifest(pkg)
    assert root.tag == "package" and root.get("format") == "3"
    tags = [el.tag for el in root if isinstance(el.tag, str)]
    assert tags[:3] == ["name", "version", "description"], tags
    assert root.findtext("name") == pkg
    assert re.fullmatch(r"(0|[1-9]\d*)(\.(0|[1-9]\d*)){2}", root.findtext("version"))
    assert "maintainer" in tags and "license" in tags
    assert tags.index("license") < min([tags.index(t) for t in tags if t in ALL_TAGS] or [len(tags)])
    assert tags[-1] == "export" and root.findtext("export/build_type") in ("ament_python", "ament_cmake")
    for tag, names in deps.items():
        assert len(names) == len(set(names)), f"{pkg}: duplicate <{tag}>"
    catkin_pkg = pytest.importorskip("catkin_pkg.package")
    warnings = []
    catkin_pkg.parse_package(str(SRC / pkg / "package.xml"), warnings=warnings)
    assert warnings == []


@pytest.mark.parametrize("pkg", PY_PACKAGES)
def test_every_import_is_declared(pkg):
    known = ros_packages()
    runtime, tests = package_sources(pkg)
    missing = []
    for files, tags, kind in ((runtime, RUNTIME_TAGS, "exec_depend"), (tests, TEST_TAGS, "test_depend")):
        have = declared(pkg, tags)
        for mod, where in sorted(third_party(used_modules(files)).items()):
            if mod == pkg:
                continue
            key = key_of(mod, known)
            if key is not None and key not in have:
                missing.append(f"<{kind}>{key}</{kind}>  ({', '.join(sorted(where)[:3])})")
    assert not missing, f"src/{pkg}/package.xml lacks:\n  " + "\n  ".join(missing)


@pytest.mark.parametrize("pkg", PY_PACKAGES)
def test_nothing_declared_is_unused(pkg):
    known = ros_packages()
    runtime, tests = package_sources(pkg)
    used_rt = {key_of(m, known) for m in third_party(used_modules(runtime))} - {pkg}
    used_test = {key_of(m, known) for m in third_party(used_modules(tests))}
    suite = suite_usage()
    used_suite = {SUITE_PLUGINS.get(m) or key_of(m, known) for m in suite if m not in PY_PACKAGES}
    unused = []
    for name in sorted(declared(pkg, RUNTIME_TAGS)):
        if name not in used_rt and (pkg, name) not in ALLOWED_UNUSED:
            unused.append(f"<exec_depend>{name}</exec_depend>")
    for name in sorted(declared(pkg, {"test_depend"})):
        # the repository's test suite (test/) tests every package
        if name not in used_test | used_suite and (pkg, name) not in ALLOWED_UNUSED:
            unused.append(f"<test_depend>{name}</test_depend>")
    assert not unused, f"src/{pkg}/package.xml declares what no source uses: {', '.join(unused)}"


def test_the_test_suite_needs_only_declared_packages():
    known = ros_packages()
    everything = set().union(*(declared(p, ALL_TAGS) for p in PACKAGES)) | set(PACKAGES)
    missing = []
    for mod, where in sorted(suite_usage().items()):
        key = SUITE_PLUGINS.get(mod) or key_of(mod, known)
        if key is not None and key not in everything:
            missing.append(f"{key} ({', '.join(sorted(where)[:3])})")
    assert not missing, "test/ and scripts/ use what no package.xml declares: " + ", ".join(missing)


def test_libraries_without_rosdep_key_are_documented_and_pip_installed():
    tools = {
        re.split(r"[=<>!~\[ ;]", ln.strip(), maxsplit=1)[0].lower()
        for ln in (ROOT / "requirements" / "tools.txt").read_text().splitlines()
        if ln.strip() and not ln.lstrip().startswith("#")
    }
    for mod, pypi in NO_ROSDEP_KEY.items():
        assert pypi in tools, f"requirements/tools.txt does not install {pypi} (no rosdep key)"
        users = [p for p in PY_PACKAGES if mod in used_modules(package_sources(p)[0])]
        for pkg in users:
            comments = " ".join(re.findall(r"<!--(.*?)-->", (SRC / pkg / "package.xml").read_text(), re.S))
            assert pypi in comments and "rosdep" in comments, (
                f"src/{pkg}/package.xml: say in a comment that {pypi} has no rosdep key and how it is installed"
            )


def test_message_package_declares_its_field_types():
    pkg = "blf_swarm_msgs"
    deps, root = manifest(pkg)
    used = set()
    files = [f for kind in ("msg", "srv", "action") for f in (SRC / pkg / kind).glob(f"*.{kind}")]
    for f in files:
        for line in f.read_text().splitlines():
            fields = line.split("#", 1)[0].split()
            if fields and "/" in fields[0]:
                used.add(fields[0].split("/")[0])
    if any(f.suffix == ".action" for f in files):
        used.add("action_msgs")  # rosidl generates an action's goal-status and cancel types from it
    assert used <= set(deps.get("depend", [])), f"{pkg}: declare {sorted(used)} as <depend>"
    assert set(deps.get("depend", [])) <= used, f"{pkg}: unused <depend>"
    assert "rosidl_default_generators" in deps.get("buildtool_depend", [])
    assert "rosidl_default_runtime" in deps.get("exec_depend", [])
    assert root.findtext("member_of_group") == "rosidl_interface_packages"
    cmake = (SRC / pkg / "CMakeLists.txt").read_text()
    for dep in used:
        assert f"find_package({dep} REQUIRED)" in cmake and re.search(rf"DEPENDENCIES[^)]*\b{dep}\b", cmake)


# ---------------------------------------------------------------- (b) colcon


def _closure(pkg):
    out, todo = set(), [pkg]
    while todo:
        p = todo.pop()
        if p in out:
            continue
        out.add(p)
        todo += [d for d in declared(p, ALL_TAGS) if d in PACKAGES]
    return out


@pytest.mark.parametrize("pkg", PACKAGES)
def test_colcon_packages_up_to_lists_what_the_package_needs(pkg, tmp_path):
    listed = set(
        run_colcon("list", "--base-paths", str(SRC), "--packages-up-to", pkg, "--names-only", cwd=tmp_path).split()
    )
    assert listed == _closure(pkg)
    if pkg == "blf_sim":
        assert listed == {"blf_core", "blf_ros", "blf_agent", "blf_swarm_msgs", "blf_sim"}


# ---------------------------------------------------------------- setup.py of blf_sim


def _data_files(setup_dir):
    """data_files of a copy of src/blf_sim/setup.py run in *setup_dir* (setup() not run)."""
    code = (
        "import json, runpy, setuptools; "
        "setuptools.setup = lambda **kw: print(json.dumps(kw['data_files'])); runpy.run_path('setup.py')"
    )
    return subprocess.run([sys.executable, "-c", code], cwd=setup_dir, capture_output=True, text=True, timeout=60)


def test_setup_installs_config_launch_and_rviz_files(tmp_path):
    pkg = tmp_path / "src" / "blf_sim"
    (pkg / "launch").mkdir(parents=True)
    (tmp_path / "config").mkdir()
    shutil.copy(SRC / "blf_sim" / "setup.py", pkg)
    for name in ("a.yaml", "topology_b.yaml", "c.rviz", "notes.txt"):
        (tmp_path / "config" / name).write_text("x")
    (pkg / "launch" / "swarm.launch.py").write_text("")
    r = _data_files(pkg)
    assert r.returncode == 0, r.stderr
    files = {dest: sorted(src) for dest, src in json.loads(r.stdout)}
    assert files["share/blf_sim/config"] == [
        "../../config/a.yaml",
        "../../config/c.rviz",
        "../../config/topology_b.yaml",
    ]
    assert files["share/blf_sim/launch"] == ["launch/swarm.launch.py"]
    assert all(not os.path.isabs(s) for srcs in files.values() for s in srcs)  # colcon refuses absolute ones


def test_setup_fails_loudly_without_the_config_files(tmp_path):
    pkg = tmp_path / "src" / "blf_sim"
    pkg.mkdir(parents=True)
    shutil.copy(SRC / "blf_sim" / "setup.py", pkg)
    r = _data_files(pkg)
    assert r.returncode != 0
    assert str(tmp_path / "config") in r.stderr


# ---------------------------------------------------------------- (c) the install


def _installed_config():
    from ament_index_python.packages import get_package_share_directory

    return pathlib.Path(get_package_share_directory("blf_sim")) / "config"


def test_install_has_every_config_file():
    share = _installed_config()
    wanted = sorted((ROOT / "config").glob("*.yaml")) + sorted((ROOT / "config").glob("*.rviz"))
    assert wanted
    missing = [f.name for f in wanted if not (share / f.name).is_file()]
    assert not missing, f"{share} lacks {missing}: rebuild blf_sim (scripts/bootstrap.sh)"
    stale = [f.name for f in wanted if not filecmp.cmp(f, share / f.name, shallow=False)]
    assert not stale, (
        f"{share}: {stale} differ from config/: rebuild blf_sim (scripts/bootstrap.sh "
        "rebuilds it when src/blf_sim changes, not yet when only config/ does)"
    )
    launch = sorted((SRC / "blf_sim" / "launch").glob("*.launch.py"))
    missing = [f.name for f in launch if not (share.parent / "launch" / f.name).is_file()]
    assert not missing, f"{share.parent / 'launch'} lacks {missing}: rebuild blf_sim"


def test_installed_scenario_loads_by_name_from_any_folder(tmp_path, monkeypatch):
    from blf_core.scenario import config as cfg
    from blf_ros.share import find_scenario

    monkeypatch.chdir(tmp_path)
    path = find_scenario("s1_distributed")
    assert pathlib.Path(path) == _installed_config().resolve() / "s1_distributed.yaml"
    scn = cfg.load_scenario(path)  # its topology (relative to the file) is installed beside it
    assert scn.name == "s1_distributed"
    assert pathlib.Path(scn.topology_file).parent == pathlib.Path(path).parent


# ---------------------------------------------------------------- (d) blf_ros.share


@pytest.fixture
def fake_install(tmp_path, monkeypatch):
    """An ament prefix with blf_sim and two scenarios and a topology in share/blf_sim/config."""
    prefix = tmp_path / "prefix"
    (prefix / "share" / "ament_index" / "resource_index" / "packages").mkdir(parents=True)
    (prefix / "share" / "ament_index" / "resource_index" / "packages" / "blf_sim").write_text("")
    config = prefix / "share" / "blf_sim" / "config"
    config.mkdir(parents=True)
    for name in ("alpha.yaml", "beta.yaml", "topology_ring9.yaml", "view.rviz"):
        (config / name).write_text("x: 1\n")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(prefix))
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    return config.resolve()


def test_find_scenario_by_name(fake_install):
    from blf_ros.share import available, config_dir, find_scenario

    assert config_dir().resolve() == fake_install
    assert find_scenario("alpha") == str(fake_install / "alpha.yaml")
    assert find_scenario("alpha.yaml") == str(fake_install / "alpha.yaml")
    assert available("scenario") == ["alpha", "beta"]
    assert available("topology") == ["topology_ring9"]


def test_find_scenario_returns_an_existing_path_resolved(fake_install):
    from blf_ros.share import find_scenario

    (pathlib.Path("sub")).mkdir()
    pathlib.Path("sub/mine.yaml").write_text("x: 1\n")
    assert find_scenario("sub/mine.yaml") == str(pathlib.Path("sub/mine.yaml").resolve())
    assert find_scenario(pathlib.Path("sub/../sub/mine.yaml")) == str(pathlib.Path("sub/mine.yaml").resolve())
    pathlib.Path("alpha.yaml").write_text("x: 2\n")  # a file in the current folder comes first
    assert find_scenario("alpha.yaml") == str(pathlib.Path("alpha.yaml").resolve())


def test_find_topology_by_name(fake_install):
    from blf_ros.share import find_config, find_topology

    for name in ("topology_ring9", "topology_ring9.yaml", "ring9"):
        assert find_topology(name) == str(fake_install / "topology_ring9.yaml")
    assert find_config("view", "rviz") == str(fake_install / "view.rviz")


@pytest.mark.parametrize("value", ["gamma", "gamma.yaml", "topology_ring9", "ring9"])
def test_unknown_scenario_names_the_value_the_folder_and_the_choices(fake_install, value):
    from blf_core.errors import ConfigError
    from blf_ros.share import find_scenario

    with pytest.raises(ConfigError) as exc:
        find_scenario(value)
    msg = str(exc.value)
    assert repr(value) in msg and str(fake_install) in msg and "alpha, beta" in msg
    assert "topology_ring9" not in msg.split("available")[-1]


def test_missing_path_and_missing_package_are_config_errors(fake_install, monkeypatch, tmp_path):
    from blf_core.errors import ConfigError
    from blf_ros.share import find_scenario, find_topology

    with pytest.raises(ConfigError, match=r"scenario file not found: 'nowhere/alpha.yaml'.*alpha, beta"):
        find_scenario("nowhere/alpha.yaml")
    with pytest.raises(ConfigError, match=r"available topology names: ring9"):
        find_topology("ring5")
    with pytest.raises(ConfigError, match="empty"):
        find_scenario("")
    monkeypatch.setenv("AMENT_PREFIX_PATH", str(tmp_path / "empty"))
    with pytest.raises(ConfigError, match="blf_sim is not installed"):
        find_scenario("alpha")


def test_share_module_does_not_import_rclpy():
    code = "import sys, blf_ros.share; sys.exit('rclpy' in sys.modules or 'ament_index_python' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0
