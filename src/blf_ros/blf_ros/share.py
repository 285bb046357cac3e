"""Find the installed configuration files (scenarios, topologies, RViz set-ups).

``blf_sim`` installs the repository's ``config/`` folder to
``<prefix>/share/blf_sim/config`` (``src/blf_sim/setup.py``). This module finds
that folder through the ament index, as ``ros2 run`` and ``ros2 launch`` do, so a
bare name such as ``s1_distributed`` works from any folder::

    find_scenario("s1_distributed")            # .../share/blf_sim/config/s1_distributed.yaml
    find_scenario("./my_scenario.yaml")        # an existing file: returned as is (resolved)
    find_topology("ring4")                     # .../share/blf_sim/config/topology_ring4.yaml

No rclpy import: usable from the offline tools as well; ``ament_index_python``
is imported only when an installed file is looked up.
"""

import os
import pathlib

from blf_core.errors import ConfigError, short_repr

__all__ = ["PACKAGE", "KINDS", "config_dir", "available", "find_config", "find_scenario", "find_topology"]

PACKAGE = "blf_sim"
"""The package whose ``share/<package>/config`` holds the configuration files."""

KINDS = {
    "scenario": (".yaml", ""),
    "topology": (".yaml", "topology_"),
    "rviz": (".rviz", ""),
}
"""kind -> (file suffix, file name prefix). Topology files are ``topology_<name>.yaml``;
scenarios are the other ``.yaml`` files."""


def config_dir():
    """The installed configuration folder, ``<share of blf_sim>/config``.

    Returns
    -------
    pathlib.Path
        Absolute path of the folder (it is not checked to exist).

    Raises
    ------
    ConfigError
        If ``blf_sim`` is not in the ament index (``AMENT_PREFIX_PATH``), i.e. the
        workspace's ``install/setup.bash`` was not sourced.
    """
    from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

    try:
        return pathlib.Path(get_package_share_directory(PACKAGE)) / "config"
    except PackageNotFoundError:
        raise ConfigError(
            f"package {PACKAGE} is not installed in the ament index (AMENT_PREFIX_PATH="
            f"{short_repr(os.environ.get('AMENT_PREFIX_PATH', ''), 200)}): source the "
            "workspace's install/setup.bash, or give a file path"
        ) from None


def _check_kind(kind):
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {short_repr(kind)}")
    return KINDS[kind]


def _is_kind(file_name, kind):
    suffix, prefix = KINDS[kind]
    if not file_name.endswith(suffix) or not file_name.startswith(prefix):
        return False
    # a scenario is any .yaml that is not a topology file
    return not (kind == "scenario" and file_name.startswith(KINDS["topology"][1]))


def available(kind="scenario", directory=None):
    """Names of the installed configuration files of one kind.

    Parameters
    ----------
    kind : {"scenario", "topology", "rviz"}, optional
        Which files to list (default ``"scenario"``).
    directory : str or path, optional
        Folder to list instead of :func:`config_dir`.

    Returns
    -------
    list of str
        Sorted file names without their suffix, e.g. ``["s1_distributed", ...]`` or
        ``["topology_path3", ...]``; empty if the folder does not exist.
    """
    suffix, _ = _check_kind(kind)
    folder = pathlib.Path(directory) if directory is not None else config_dir()
    if not folder.is_dir():
        return []
    return sorted(p.name[: -len(suffix)] for p in folder.iterdir() if p.is_file() and _is_kind(p.name, kind))


def find_config(name_or_path, kind="scenario"):
    """Resolve a configuration file given by path or by installed name.

    Parameters
    ----------
    name_or_path : str or path
        An existing file (any path, absolute or relative to the current folder), or
        a bare name without a directory part, looked up in :func:`config_dir`: with
        or without the suffix (``s1_distributed`` or ``s1_distributed.yaml``); for a
        topology also without the ``topology_`` prefix (``ring4``).
    kind : {"scenario", "topology", "rviz"}, optional
        Which kind of file is wanted (default ``"scenario"``).

    Returns
    -------
    str
        Absolute path of the file.

    Raises
    ------
    ConfigError
        If the value is empty, or names no existing file and no installed file of
        this kind; the message names the value, the folder looked in and the
        names available there.
    ValueError
        If *kind* is not one of :data:`KINDS`.
    """
    suffix, prefix = _check_kind(kind)
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ConfigError(f"{kind}: expected a file path or name, got {short_repr(name_or_path)}")
    value = os.fspath(name_or_path)
    if not value.strip():
        raise ConfigError(f"{kind}: empty name")
    path = pathlib.Path(value).expanduser()
    if path.is_file():
        return str(path.resolve())
    if path.name != value or value in (".", ".."):
        raise ConfigError(
            f"{kind} file not found: {short_repr(value)} (from {os.getcwd()}); a bare name "
            f"(no directory part) is looked up among the installed ones: {_names(kind)}"
        )
    folder = config_dir()
    stem = value[: -len(suffix)] if value.endswith(suffix) else value
    for candidate in dict.fromkeys((stem, prefix + stem)):
        p = folder / (candidate + suffix)
        if _is_kind(p.name, kind) and p.is_file():
            return str(p.resolve())
    raise ConfigError(
        f"{kind} file not found: {short_repr(value)} is not a file here ({os.getcwd()}) nor in {folder}; "
        f"available {kind} names: {_names(kind, folder)}"
    )


def _names(kind, folder=None):
    try:
        names = available(kind, folder)
    except ConfigError as exc:
        return f"none ({exc})"
    prefix = KINDS[kind][1]  # topology_ring4.yaml is given as ring4
    return ", ".join(n[len(prefix) :] if prefix and n.startswith(prefix) else n for n in names) or "none"


def find_scenario(name_or_path):
    """Resolve a scenario file: ``find_config(name_or_path, "scenario")``.

    Parameters
    ----------
    name_or_path : str or path
        An existing file, or a bare installed name such as ``s1_distributed`` or
        ``s1_distributed.yaml``.

    Returns
    -------
    str
        Absolute path of the scenario YAML.

    Raises
    ------
    ConfigError
        Not found; the message lists the available scenario names.
    """
    return find_config(name_or_path, "scenario")


def find_topology(name_or_path):
    """Resolve a topology file: ``find_config(name_or_path, "topology")``.

    Parameters
    ----------
    name_or_path : str or path
        An existing file, or a bare installed name such as ``topology_ring4``,
        ``topology_ring4.yaml`` or ``ring4``.

    Returns
    -------
    str
        Absolute path of the topology YAML (a ROS 2 parameter file).

    Raises
    ------
    ConfigError
        Not found; the message lists the available topology names.
    """
    return find_config(name_or_path, "topology")
