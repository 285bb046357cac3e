"""Scenario configuration: loading, defaults, strict validation, overrides.

A scenario is one YAML file (see ``config/*.yaml``)::

    name: scenario1_helix_line
    mode: distributed              # centralized | distributed | backstepping | finite_time (--mode overrides)
    dt: 0.01                       # control and integration step, s
    horizon: 30.0                  # s
    topology: topology_path3.yaml  # a ROS 2 params file (relative to this file) or an inline mapping
    trajectory: helix              # helix | s_shape | {path: ..., offsets: ..., yaw: ...}
    initial:                       # the paper's names (Section VI)
      X1: [0.25, 0.5, 0.05]        # z of each agent, m
      X2: [0.081, 0.081, 0.081]    # zdot, m/s
      X3: [0, 3.5, 0, 3.5, 0, 3.5] # [x1, y1, x2, y2, ...], m
      X4: [1.5, 0, 1.5, 0, 1.5, 0] # [xdot1, ydot1, ...], m/s
      x5: [0, 0, 0.08]             # [phi, theta, psi], rad: one row for all, or one per agent
      x6: [0, 0, 0]                # [p, q, r], rad/s
    gains: {kb1: 1.0, ke1: 0.43, kb3: 1.12, ke3: 0.14, kb5: 0.17,
            k1: 1, k2: 1, k3: 1, k4: 1, k5: 1, k6: 1, max_tilt: 0.5}
    params: {mass: 1.47, ...}      # optional: one mapping for all agents, or a list of N
                                   # (max_rotor_thrust: N per rotor, null = twice hover)
    metrics: {settling_tolerance: 0.05, steady_window: 5.0}
    consensus: {row_inputs: paper} # optional: or sum_preserving (docs/DERIVATIONS.md, "A bias of Table 1")
    control: {form: paper}         # optional: or robust (ControlForm; docs/DERIVATIONS.md, "The robust form")
    timing: {mode: lockstep}       # optional: agents on their own clocks (blf_core.scenario.timing)

Every key is checked: unknown keys (typos), wrong types, non-finite numbers
and out-of-range values raise :class:`ConfigError` naming the key and the value.
"""

import copy
import math
import pathlib
import re
from dataclasses import asdict, dataclass, replace

import numpy as np
import yaml

from blf_core.model import graph as graph_mod
from blf_core.scenario import timing as timing_mod
from blf_core.model import trajectory as traj_mod
from blf_core.errors import ConfigError, short_repr
from blf_core.limits import magnitude_problem
from blf_core.limits import FILTER_WN_MAX, MAX_NAME, MAX_RECORD_BYTES, MAX_YAML_BYTES, MAX_YAML_DEPTH, ROW_BLEND_RANGE
from blf_core.params import QuadParams

TOP_KEYS = {
    "name",
    "description",
    "mode",
    "dt",
    "horizon",
    "topology",
    "trajectory",
    "initial",
    "gains",
    "params",
    "metrics",
    "timing",
    "consensus",
    "control",
    "ground",
}
MODES = ("centralized", "distributed", "backstepping", "finite_time")
BLF_MODES = ("centralized", "distributed")
INITIAL_KEYS = ("X1", "X2", "X3", "X4", "x5", "x6")
METRIC_DEFAULTS = {"settling_tolerance": 0.05, "steady_window": 5.0}
PRESETS = {"helix": traj_mod.helix, "s_shape": traj_mod.s_shape}


@dataclass(frozen=True)
class Gains:
    """Barriers and gains (paper Sections III-V).

    kb1, ke1 : m, altitude tracking and formation barriers (14), (16)
    kb3, ke3 : m, translational tracking and formation barriers (15), (17)
    kb5      : rad, attitude barrier (43)
    k1..k6   : positive gains (18), (19), (30), (31), (45), (49)
    max_tilt : rad, desired roll/pitch are clipped to +-max_tilt (eq. 41 |sin| > 1 guard)
    """

    kb1: float
    ke1: float
    kb3: float
    ke3: float
    kb5: float
    k1: float
    k2: float
    k3: float
    k4: float
    k5: float
    k6: float
    max_tilt: float = 0.5


GAIN_NAMES = [f for f in Gains.__dataclass_fields__]

CONTROL_FORMS = ("paper", "robust")
FILTER_KEYS = ("wn", "zeta", "rate")
CONSENSUS_STEPS = ("euler", "symmetric_implicit")
"""How the consensus filters (eq. 1) step over dt: ``euler``, forward Euler on the graph's weights
a_ij (the paper's; stable for dt lambda_max(L) < 2); ``symmetric_implicit``, forward Euler on the
weights of control.distributed.consensus_weights (stable for every dt and graph)."""
ROBUST_DEFAULTS = {
    "attitude_filter": False,
    "formation_damping": 0.2,
    "initial_shift": 0.2,
    "consensus_step": "symmetric_implicit",
    "row_blend": 0.05,
    "delay_damping": True,
}
"""What ``control.form: robust`` has unless told otherwise: the formation damping, the
initial shift (at most 20 % of the tilt clip and of the attitude barrier for the shift's own
demand, control.shift) and the consensus step that is stable for any dt lambda_max(L)
(control.distributed.consensus_weights); with asynchronous timing the neighbour rows blended
over 50 ms (no step when a late row arrives) and the velocity gain raised by the rows' age
(protocol.asynchronous); the attitude filter only when asked for
(``attitude_filter: true`` or its mapping; alone it holds fewer runs, docs/DERIVATIONS.md)."""


@dataclass(frozen=True)
class ControlForm:
    """Which form of the distributed law runs (``control:`` of a scenario).

    ``paper``: Sections IV-V as printed (with the corrections of docs/DERIVATIONS.md), xdot_5d
    and Adot_6 by backward differences. ``robust``: the same law with a floor on k4 of eq. (38)
    (the formation damping) and a reference that starts at each agent (the initial shift,
    control.shift), both on by default, and, when asked for, an attitude loop that tracks
    the command-filtered desired attitude with exact derivatives (kernels.command_filter);
    each ingredient switches on and off on its own (:data:`ROBUST_DEFAULTS`).

    filter_wn : rad/s, the command filter's natural frequency
    filter_zeta : its damping ratio
    filter_rate : rad/s, the largest rate the filter's rate command asks for (inf: no limit)
    formation_damping : the damping ratio zeta_f the velocity gain k4 of eq. (38) keeps at
        least on the fastest formation mode (k4 >= 2 zeta_f sqrt(lambda_max(L) / a_e3)); 0: k4
    initial_shift : the fraction eta (SHIFT_ETA_MIN <= eta <= 1) of the attitude loop's tilt and tilt rate
        the initial shift may ask for (control.shift: each agent's reference starts at its own
        state and joins the scenario's); 0: none (the key takes false for it)
    consensus_step : how the consensus filters (eq. 1) step over dt (:data:`CONSENSUS_STEPS`):
        ``euler`` (the paper's; dt lambda_max(L) < 2) or ``symmetric_implicit`` (any dt)
    row_blend : s, the time constant over which an asynchronous agent's held neighbour errors
        move to a newer row's (0: they step to it, as the paper form's hold does)
    delay_damping : whether the velocity gain of eq. (38) also gives back the damping the
        neighbour rows' age takes from the fastest formation mode (asynchronous timing)
    """

    form: str = "paper"
    attitude_filter: bool = False
    filter_wn: float = 20.0
    filter_zeta: float = 1.0
    filter_rate: float = 2.0
    formation_damping: float = 0.0
    initial_shift: float = 0.0
    consensus_step: str = "euler"
    row_blend: float = 0.0
    delay_damping: bool = False

    def as_dict(self):
        """The ``control:`` mapping that gives this form back."""
        if self.form == "paper":
            return {"form": "paper"}
        f = {"wn": self.filter_wn, "zeta": self.filter_zeta, "rate": self.filter_rate}
        return {
            "form": self.form,
            "attitude_filter": f if self.attitude_filter else False,
            "formation_damping": self.formation_damping,
            "initial_shift": self.initial_shift if self.initial_shift > 0 else False,
            "consensus_step": self.consensus_step,
            "row_blend": self.row_blend if self.row_blend > 0 else False,
            "delay_damping": self.delay_damping,
        }


def euler_step_check(dt, graph, key):
    """Refuse dt lambda_max(L) >= 2 for the paper's forward-Euler consensus filters (eq. 1),
    which diverge there; the robust form's ``consensus_step: symmetric_implicit`` has no bound."""
    if dt * graph.lambda_max >= 2.0:
        raise ConfigError(
            f"{key}: dt * lambda_max(L) = {dt * graph.lambda_max:.4g} >= 2: the discrete consensus "
            "filters (forward Euler of eq. 1) diverge; use a smaller dt, or the robust form's "
            "control.consensus_step: symmetric_implicit"
        )


def number(v, key, positive=False, nonneg=False):
    """*v* as a finite float64 of a magnitude the laws can take (limits.MAGNITUDE_RANGE, or 0),
    > 0 if *positive*, >= 0 if *nonneg*; else ConfigError naming *key* and the value."""
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{key}: expected a number, got {short_repr(v)}")
    try:
        v = float(v)
    except OverflowError:  # an integer with hundreds of digits
        raise ConfigError(f"{key}: must be a finite float64, got {short_repr(v)}") from None
    if not math.isfinite(v):
        raise ConfigError(f"{key}: must be finite, got {v}")
    bad = magnitude_problem(v)
    if bad:
        raise ConfigError(f"{key}: {bad} (the laws square and multiply it: float64 would over- or underflow)")
    if positive and v <= 0:
        raise ConfigError(f"{key}: must be > 0, got {v}")
    if nonneg and v < 0:
        raise ConfigError(f"{key}: must be >= 0, got {v}")
    return v


def _vec(v, key, length):
    if not isinstance(v, (list, tuple)):
        raise ConfigError(f"{key}: expected a list of {length} numbers, got {v!r}")
    if len(v) != length:
        raise ConfigError(f"{key}: expected {length} numbers, got {len(v)}: {v!r}")
    return [number(x, f"{key}[{k}]") for k, x in enumerate(v)]


SHIFT_ETA_MIN = 1e-3
"""The smallest initial-shift fraction accepted: at 0.001 a 1 m error takes about a minute to
join the reference (control.shift); below, the budgets underflow into a shift that never ends."""


def _attitude_filter(f):
    """The ControlForm of ``control.attitude_filter``: a mapping of FILTER_KEYS (missing ones
    default to ControlForm's), true for the defaults, false for none."""
    if f is False:
        return ControlForm(attitude_filter=False)
    if f is True:
        f = {}
    if not isinstance(f, dict):
        raise ConfigError(
            f"control.attitude_filter: expected true, false or a mapping of {list(FILTER_KEYS)}, got {short_repr(f)}"
        )
    check_mapping(f, "control.attitude_filter", list(FILTER_KEYS))
    base = ControlForm()
    wn = number(f.get("wn", base.filter_wn), "control.attitude_filter.wn", positive=True)
    if wn > FILTER_WN_MAX:
        raise ConfigError(f"control.attitude_filter.wn: must be <= {FILTER_WN_MAX:g} rad/s, got {wn:g}")
    zeta = number(f.get("zeta", base.filter_zeta), "control.attitude_filter.zeta", positive=True)
    rate = f.get("rate", base.filter_rate)
    if not (isinstance(rate, float) and rate == math.inf):
        rate = number(rate, "control.attitude_filter.rate", positive=True)
    return ControlForm(attitude_filter=True, filter_wn=wn, filter_zeta=zeta, filter_rate=rate)


def check_mapping(d, where, allowed):
    """Raise ConfigError unless *d* is a mapping whose keys are all in *allowed* (typos are errors)."""
    if not isinstance(d, dict):
        raise ConfigError(f"{where}: expected a mapping, got {short_repr(d)}")
    bad = [k for k in d if not isinstance(k, str)]
    if bad:
        raise ConfigError(f"{where}: keys must be names, got {short_repr(bad[0])}")
    unknown = set(d) - set(allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s) {sorted(unknown)}; allowed: {list(allowed)}")


RECORD_GLOBAL_COLS, RECORD_AGENT_COLS = 6, 40
"""Columns of the run record: global, and per agent (record.GLOBAL_COLS, record.AGENT_COLS)."""

# YAML 1.1 (PyYAML) reads 1e-5 and 1e3 as strings: a float needs a dot there. Users write them
# as numbers, so the loader also resolves them as floats.
_FLOAT = re.compile(r"^[-+]?(?:[0-9][0-9_]*)?(?:\.[0-9_]*)?[eE][-+]?[0-9]+$")


class _Loader(yaml.SafeLoader):
    """yaml.SafeLoader that refuses aliases (no "billion laughs"), nesting deeper than
    MAX_YAML_DEPTH and duplicate keys, and reads 1e-5 as a number."""

    def compose_node(self, parent, index):
        if self.check_event(yaml.AliasEvent):
            mark = self.peek_event().start_mark
            raise yaml.constructor.ConstructorError(None, None, "YAML aliases (*name) are not accepted", mark)
        self._depth = getattr(self, "_depth", 0) + 1
        try:
            if self._depth > MAX_YAML_DEPTH:
                raise yaml.constructor.ConstructorError(
                    None, None, f"nesting deeper than {MAX_YAML_DEPTH} levels", self.peek_event().start_mark
                )
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1

    def construct_mapping(self, node, deep=False):
        seen = set()
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=True)
            try:
                dup = key in seen
                seen.add(key)
            except TypeError:
                raise yaml.constructor.ConstructorError(
                    None, None, "a mapping key that is itself a mapping or list", key_node.start_mark
                ) from None
            if dup:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {short_repr(key)}", key_node.start_mark
                )
        return super().construct_mapping(node, deep)


_Loader.add_implicit_resolver("tag:yaml.org,2002:float", _FLOAT, list("-+0123456789."))


def parse_yaml(text):
    """Parse YAML text with the project's safe loader (raises yaml.YAMLError)."""
    return yaml.load(text, Loader=_Loader)


def read_yaml(path, what="file"):
    """Read a YAML mapping; errors name the file and the line.

    Only a regular file of at most MAX_YAML_BYTES is read (a FIFO or a device would
    hang or never end); aliases, deep nesting and duplicate keys are refused.
    """
    p = pathlib.Path(path)
    try:
        if p.exists() and not p.is_dir() and not p.is_file():
            raise ConfigError(f"{what} {p} is not a regular file")
        size = p.stat().st_size if p.is_file() else 0
        if size > MAX_YAML_BYTES:
            raise ConfigError(
                f"{what} {p} has {size} bytes: more than the {MAX_YAML_BYTES} a scenario or topology file may have"
            )
        with open(p, "rb") as f:
            raw = f.read(MAX_YAML_BYTES + 1)
        if len(raw) > MAX_YAML_BYTES:
            raise ConfigError(f"{what} {p}: more than {MAX_YAML_BYTES} bytes")
        text = raw.decode("utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{what} not found: {p}") from None
    except IsADirectoryError:
        raise ConfigError(f"{what} is a directory, not a file: {p}") from None
    except (PermissionError, OSError) as exc:
        raise ConfigError(f"cannot read {what} {short_repr(str(p))}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{what} {p} is not UTF-8 text") from None
    except ValueError:  # a path with a NUL character (after UnicodeDecodeError, a ValueError too)
        raise ConfigError(f"{what} {short_repr(str(p))}: not a file name (it holds a NUL character)") from None
    try:
        data = parse_yaml(text)
    except RecursionError:
        raise ConfigError(f"YAML in {p} is nested too deeply") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        kind = "refused" if isinstance(exc, yaml.constructor.ConstructorError) else "syntax error"
        raise ConfigError(f"YAML {kind} in {p}{where}: {problem}") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{what} {p}: expected a YAML mapping at the top level, got {type(data).__name__}")
    return data


def topology_from_params_yaml(data, where):
    """Extract the ``topology`` mapping of a ROS 2 parameter file (``<node>: ros__parameters: topology:``)."""
    if "topology" in data:  # a plain (non-ROS) YAML with a top-level topology mapping
        return data["topology"]
    found = None
    for node, body in data.items():
        if isinstance(body, dict) and isinstance(body.get("ros__parameters"), dict):
            topo = body["ros__parameters"].get("topology")
            if topo is not None:
                if found is not None and topo != found:
                    raise ConfigError(f"{where}: node sections disagree on 'topology'")
                found = topo
    if found is None:
        raise ConfigError(f"{where}: no 'topology' under '<node>: ros__parameters:' (ROS 2 parameter file format)")
    return found


def load_topology(spec, base_dir, connected=True):
    """(:class:`graph.Graph`, its file or None) from an inline mapping or a ROS 2 params YAML path
    (*connected*: graph.from_adjacency)."""
    if isinstance(spec, str):
        p = pathlib.Path(spec)
        if not p.is_absolute():
            p = pathlib.Path(base_dir) / p
        data = read_yaml(p, "topology file")
        return graph_mod.from_dict(topology_from_params_yaml(data, str(p)), connected), str(p)
    return graph_mod.from_dict(spec, connected), None


def apply_overrides(raw, sets):
    """Apply ``key.sub=value`` overrides (value parsed as YAML) to a raw config dict."""
    raw = copy.deepcopy(raw)
    for item in sets or []:
        if "=" not in item:
            raise ConfigError(f"--set {item!r}: expected KEY=VALUE (e.g. gains.kb1=2.0)")
        key, text = item.split("=", 1)
        parts = key.strip().split(".")
        if not all(parts):
            raise ConfigError(f"--set {item!r}: empty key component")
        try:
            value = parse_yaml(text)
        except yaml.YAMLError:
            raise ConfigError(f"--set {key}: cannot parse value {text!r} as YAML") from None
        node = raw
        for k, part in enumerate(parts[:-1]):
            nxt = node.get(part) if isinstance(node, dict) else None
            if nxt is None:
                nxt = node[part] = {}
            if not isinstance(nxt, dict):
                raise ConfigError(f"--set {key}: {'.'.join(parts[: k + 1])} is not a mapping")
            node = nxt
        node[parts[-1]] = value
    return raw


class Scenario:
    """A validated scenario: every field the engines need, with defaults filled in."""

    def __init__(self, raw, base_dir=".", source=None, mode=None):
        check_mapping(raw, "scenario", sorted(TOP_KEYS))
        for key in ("dt", "horizon", "topology", "trajectory", "initial", "gains"):
            if key not in raw:
                raise ConfigError(f"scenario: missing key '{key}'")
        self.source = source
        self.name = str(raw.get("name", pathlib.Path(source).stem if source else "scenario"))
        if len(self.name) > MAX_NAME or not self.name.strip() or raw.get("name", "") is None:
            raise ConfigError(
                f"name: must be 1..{MAX_NAME} characters (it names the run directory), "
                f"got {len(self.name)}: {short_repr(raw.get('name'))}"
            )
        if "/" in self.name or "\0" in self.name or self.name.strip(".") == "":
            raise ConfigError(
                f"name: must not contain '/' or be made of dots only (it names the run "
                f"directory), got {short_repr(self.name)}"
            )
        self.description = str(raw.get("description", ""))
        self.mode = mode or raw.get("mode", "distributed")
        if self.mode not in MODES:
            raise ConfigError(f"mode: must be one of {list(MODES)}, got {self.mode!r}")
        self.dt = number(raw["dt"], "dt", positive=True)
        self.horizon = number(raw["horizon"], "horizon", positive=True)
        steps = self.horizon / self.dt
        if not steps < 2**62:  # also inf (1e308 / 1e-10): far beyond any record size
            raise ConfigError(
                f"horizon: {self.horizon} s at dt = {self.dt} s is {steps:.3g} steps, far more "
                f"than a run record can hold ({MAX_RECORD_BYTES / 2**30:.3g} GiB): shorten the "
                "horizon or raise dt"
            )
        if abs(steps - round(steps)) > 1e-6 * max(1.0, steps):
            raise ConfigError(f"horizon: {self.horizon} s is not a whole number of steps dt = {self.dt} s")
        self.steps = int(round(steps))
        self.graph, self.topology_file = load_topology(raw["topology"], base_dir)
        n = self.n = self.graph.n
        cells = (self.steps + 1) * (RECORD_GLOBAL_COLS + RECORD_AGENT_COLS * n)
        if cells * 8 > MAX_RECORD_BYTES:
            raise ConfigError(
                f"horizon: {self.horizon} s at dt = {self.dt} s is {self.steps} steps; their record "
                f"for {n} agents would need {cells * 8 / 2**30:.3g} GiB, more than the "
                f"{MAX_RECORD_BYTES / 2**30:.3g} GiB allowed: shorten the horizon or raise dt"
            )

        tr = raw["trajectory"]
        if isinstance(tr, str):
            if tr not in PRESETS:
                raise ConfigError(
                    f"trajectory: unknown preset {tr!r}; presets: {sorted(PRESETS)} or a mapping {{path, offsets, yaw}}"
                )
            tr_spec = PRESETS[tr]()
        else:
            tr_spec = tr
        self.trajectory_spec = tr_spec
        self.trajectory = traj_mod.Trajectory(tr_spec, n)

        self.x0 = self._initial(raw["initial"], n)
        self.gains = self._gains(raw["gains"])
        self.params = self._params(raw.get("params"), n)
        self.metrics = self._metrics(raw.get("metrics", {}))
        self.row_inputs = self._consensus(raw.get("consensus"))
        self.control = self._control(raw.get("control"), self.mode)
        self.timing = self._timing(raw.get("timing"), n)
        self.ground = self._ground(raw.get("ground"))
        # the topologies a "graph FILE@T" entry asks for: read and checked now, judged when asked for
        self.topology_changes = {
            f: self.change_topology(f, base_dir) for kind, f, _ in self.timing.faults if kind == "graph"
        }
        if self.mode == "distributed" and self.control.consensus_step == "euler":
            euler_step_check(self.dt, self.graph, "dt")

    def change_topology(self, spec, base_dir, where="timing.faults: graph"):
        """The graph of a topology change (a file as ``topology:`` takes, relative to *base_dir*):
        its agents and names must be the run's (a change adds, removes or reweights edges); its
        connectivity is judged when it is asked for (membership.judge_change). Errors start
        with *where* and the file."""
        try:
            g, _ = load_topology(spec, base_dir, connected=False)
        except ConfigError as exc:
            raise ConfigError(f"{where} {spec}: {exc}") from None
        graph_mod.same_agents(g, self.graph, f"{where} {spec}")
        return g

    def _ground(self, g):
        """``ground: {height: H}``: a ground plane at z = H (m) in the plant (model.dynamics.Plant.
        contact); absent or null: free space. No agent may start below it."""
        if g is None:
            return None
        check_mapping(g, "ground", ["height"])
        h = number(g.get("height", 0.0), "ground.height")
        low = self.x0[:, 2] < h - 1e-9
        if np.any(low):
            i = int(np.argmax(low))
            raise ConfigError(
                f"ground.height: agent {self.graph.agent_ids[i]} starts at z = {self.x0[i, 2]:g} m, "
                f"below the ground at {h:g} m"
            )
        return h

    @staticmethod
    def _initial(d, n):
        check_mapping(d, "initial", INITIAL_KEYS)
        for k in ("X1", "X3"):
            if k not in d:
                raise ConfigError(f"initial: missing key '{k}'")
        x0 = np.zeros((n, 12))
        x0[:, 2] = _vec(d["X1"], "initial.X1", n)
        x0[:, 5] = _vec(d.get("X2", [0.0] * n), "initial.X2", n)
        x0[:, 0:2] = np.reshape(_vec(d["X3"], "initial.X3", 2 * n), (n, 2))
        x0[:, 3:5] = np.reshape(_vec(d.get("X4", [0.0] * 2 * n), "initial.X4", 2 * n), (n, 2))
        for key, sl in (("x5", slice(6, 9)), ("x6", slice(9, 12))):
            v = d.get(key, [0.0, 0.0, 0.0])
            if isinstance(v, list) and v and isinstance(v[0], list):
                if len(v) != n:
                    raise ConfigError(f"initial.{key}: expected one [a, b, c] row or {n} rows, got {len(v)} rows")
                x0[:, sl] = [_vec(row, f"initial.{key}[{i}]", 3) for i, row in enumerate(v)]
            else:
                x0[:, sl] = _vec(v, f"initial.{key}", 3)
        if np.any(np.abs(x0[:, 7]) >= math.pi / 2 - 1e-3):
            raise ConfigError(f"initial.x5: pitch theta must be inside (-pi/2, pi/2), got {x0[:, 7].tolist()}")
        return x0

    @staticmethod
    def _gains(d):
        check_mapping(d, "gains", GAIN_NAMES)
        vals = {}
        for name in GAIN_NAMES:
            if name not in d:
                if name == "max_tilt":
                    continue
                raise ConfigError(f"gains: missing key '{name}'")
            vals[name] = number(d[name], f"gains.{name}", positive=True)
        if "max_tilt" in vals and not vals["max_tilt"] < math.pi / 2:
            raise ConfigError(f"gains.max_tilt: must be < pi/2 rad, got {vals['max_tilt']}")
        return Gains(**vals)

    @staticmethod
    def _params(d, n):
        names = QuadParams.field_names()

        def one(m, where):
            check_mapping(m, where, names)
            vals = {}
            for k, v in m.items():
                if k == "max_rotor_thrust":
                    continue
                coef = k in ("lift_coefficient", "drag_coefficient")
                vals[k] = number(v, f"{where}.{k}", positive=not coef and k != "Ir", nonneg=coef or k == "Ir")
            p = QuadParams(**vals)
            v = m.get("max_rotor_thrust")
            if v is None:
                return p
            key = f"{where}.max_rotor_thrust"
            lim = float("inf") if isinstance(v, float) and v == float("inf") else number(v, key, positive=True)
            if not lim > p.hover_rotor_thrust:
                raise ConfigError(
                    f"{key}: {lim:g} N does not hold the hover thrust m g / 4 = "
                    f"{p.hover_rotor_thrust:.4g} N of one rotor (give more, .inf for no limit, or "
                    "null for twice hover)"
                )
            return replace(p, max_rotor_thrust=lim)

        if d is None:
            return [QuadParams()] * n
        if isinstance(d, list):
            if len(d) != n:
                raise ConfigError(f"params: expected one mapping for all agents or {n} mappings, got {len(d)}")
            return [one(m, f"params[{i}]") for i, m in enumerate(d)]
        return [one(d, "params")] * n

    def _timing(self, d, n):
        """The validated timing section *d* of this scenario of *n* agents (scenario.timing)."""
        t = timing_mod.parse(d, self.dt)
        if t.asynchronous and self.mode != "distributed":
            raise ConfigError(
                f"timing.mode: {t.mode!r} runs the distributed agents on their own clocks; "
                f"mode {self.mode!r} runs only in the lockstep (timing.mode: lockstep)"
            )
        timing_mod.check_work(t, self.horizon, n)
        if t.min_agents > n:
            raise ConfigError(
                f"timing.min_agents: {t.min_agents} is more than the topology's {n} agents "
                "(the run would stop as soon as it is judged)"
            )
        if t.faults:
            timing_mod.check_faults(t.faults, self.graph, self.horizon)
        return t

    @staticmethod
    def _consensus(d):
        """``consensus: {row_inputs: paper | sum_preserving}``: how the per-row filters of Table 1
        steps 3, 5 take a neighbour's input (kernels.ROW_INPUTS); the other modes have no such
        filters and ignore it."""
        from blf_core.kernels.layout import ROW_INPUTS

        if d is None:
            return ROW_INPUTS[0]
        check_mapping(d, "consensus", ["row_inputs"])
        v = d.get("row_inputs", ROW_INPUTS[0])
        if v not in ROW_INPUTS:
            raise ConfigError(f"consensus.row_inputs: must be one of {list(ROW_INPUTS)}, got {short_repr(v)}")
        return v

    @staticmethod
    def _control(d, mode):
        """``control: {form: paper | robust, attitude_filter: {wn, zeta, rate} | false,
        formation_damping: zeta_f | false, initial_shift: eta | false, consensus_step: euler |
        symmetric_implicit, row_blend: s | false, delay_damping: bool}`` (:class:`ControlForm`; a robust form's entries
        default to :data:`ROBUST_DEFAULTS`); a form other than the paper's only in the
        distributed *mode*."""
        if d is None:
            return ControlForm()
        keys = [
            "form",
            "attitude_filter",
            "formation_damping",
            "initial_shift",
            "consensus_step",
            "row_blend",
            "delay_damping",
        ]
        check_mapping(d, "control", keys)
        form = d.get("form", "paper")
        if form not in CONTROL_FORMS:
            raise ConfigError(f"control.form: must be one of {list(CONTROL_FORMS)}, got {short_repr(form)}")
        if form != "paper" and mode != "distributed":
            raise ConfigError(
                f"control.form: {form!r} is a form of the distributed law; mode {mode!r} "
                "runs only the paper's (control.form: paper)"
            )
        if form == "paper":
            for k in keys[1:]:
                if k in d:
                    raise ConfigError(f"control.{k}: only with control.form: robust (the paper has none)")
            return ControlForm()
        fd = d.get("formation_damping", ROBUST_DEFAULTS["formation_damping"])
        fd = 0.0 if fd is False else number(fd, "control.formation_damping", nonneg=True)
        sh = d.get("initial_shift", ROBUST_DEFAULTS["initial_shift"])
        sh = 0.0 if sh is False else number(sh, "control.initial_shift", positive=True)
        if sh and not SHIFT_ETA_MIN <= sh <= 1.0:
            raise ConfigError(
                f"control.initial_shift: a fraction of the attitude loop, must be in [{SHIFT_ETA_MIN:g}, 1], got {sh:g}"
            )
        cs = d.get("consensus_step", ROBUST_DEFAULTS["consensus_step"])
        if cs not in CONSENSUS_STEPS:
            raise ConfigError(f"control.consensus_step: must be one of {list(CONSENSUS_STEPS)}, got {short_repr(cs)}")
        rb = d.get("row_blend", ROBUST_DEFAULTS["row_blend"])
        rb = 0.0 if rb is False else number(rb, "control.row_blend", positive=True)
        lo, hi = ROW_BLEND_RANGE
        if rb and not lo <= rb <= hi:
            raise ConfigError(f"control.row_blend: a time constant in s, must be in [{lo:g}, {hi:g}], got {rb:g}")
        dd = d.get("delay_damping", ROBUST_DEFAULTS["delay_damping"])
        if not isinstance(dd, bool):
            raise ConfigError(f"control.delay_damping: expected true or false, got {short_repr(dd)}")
        f = _attitude_filter(d.get("attitude_filter", ROBUST_DEFAULTS["attitude_filter"]))
        return replace(
            f,
            form=form,
            formation_damping=fd,
            initial_shift=sh,
            consensus_step=cs,
            row_blend=rb,
            delay_damping=dd,
        )

    @staticmethod
    def _metrics(d):
        check_mapping(d, "metrics", sorted(METRIC_DEFAULTS))
        return {k: number(d.get(k, v), f"metrics.{k}", positive=True) for k, v in METRIC_DEFAULTS.items()}

    def resolved(self):
        """The fully resolved configuration as plain data (written to the run record)."""
        n = self.n
        return {
            "name": self.name,
            "description": self.description,
            "mode": self.mode,
            "dt": self.dt,
            "horizon": self.horizon,
            "steps": self.steps,
            "source": self.source,
            "topology_file": self.topology_file,
            "topology": self.graph.to_dict(),
            "trajectory": self.trajectory_spec,
            "initial": {
                "X1": self.x0[:, 2].tolist(),
                "X2": self.x0[:, 5].tolist(),
                "X3": self.x0[:, 0:2].reshape(-1).tolist(),
                "X4": self.x0[:, 3:5].reshape(-1).tolist(),
                "x5": self.x0[:, 6:9].tolist(),
                "x6": self.x0[:, 9:12].tolist(),
            },
            "gains": asdict(self.gains),
            "params": [asdict(p) for p in self.params]
            if len({id(p) for p in self.params}) > 1
            else asdict(self.params[0]),
            "metrics": dict(self.metrics),
            "consensus": {"row_inputs": self.row_inputs},
            **({} if self.control.form == "paper" else {"control": self.control.as_dict()}),
            "timing": self.timing.as_dict(),
            **({} if self.ground is None else {"ground": {"height": self.ground}}),
            "agents": n,
        }


def load_scenario(path, sets=None, mode=None, topology=None, require_mode=None):
    """Read, override and validate a scenario file: the one loader of blf-run, blf-check,
    blf-launch and the nodes.

    Parameters
    ----------
    path : str or path
        Scenario YAML.
    sets : list of str, optional
        ``KEY=VALUE`` overrides (``--set``; value parsed as YAML), applied in order.
    mode : str, optional
        Overrides the scenario's ``mode``.
    topology : str, path or mapping, optional
        Replaces the scenario's topology: a ROS 2 parameter file (or a YAML with a
        top-level ``topology`` mapping), or the topology mapping itself
        (``agent_ids``, ``edges``/``adjacency``, ``weights``).
    require_mode : str, optional
        The only mode the caller runs (the ROS swarm: ``distributed``): a scenario of
        another mode (after the overrides) is refused, naming both.

    Raises
    ------
    ConfigError
        Naming the file, key and value at fault.
    """
    p = pathlib.Path(path)
    raw = apply_overrides(read_yaml(p, "scenario file"), sets)
    if require_mode is not None and raw.get("mode", "distributed") != require_mode:
        raise ConfigError(
            f"mode: {p} is a {raw.get('mode')!r} scenario, but the ROS swarm runs only the "
            f"{require_mode} controller: run it with blf-run, or set mode={require_mode}"
        )
    topology_file = None
    if isinstance(topology, (str, pathlib.Path)):
        raw["topology"] = topology_from_params_yaml(read_yaml(topology, "topology file"), str(topology))
        topology_file = str(topology)
    elif topology is not None:
        raw["topology"] = topology
    scn = Scenario(raw, base_dir=p.resolve().parent, source=str(p), mode=mode)
    if topology_file is not None:
        scn.topology_file = topology_file
    return scn


DERIVED_KEYS = ("steps", "source", "topology_file", "agents")
"""Keys of Scenario.resolved() that are derived from the others (not scenario keys)."""


def scenario_of_record(run_dir):
    """The Scenario a run record was made with, from its config.yaml (Scenario.resolved())."""
    d = pathlib.Path(run_dir)
    raw = read_yaml(d / "config.yaml", "run record config")
    if not isinstance(raw, dict):
        raise ConfigError(f"{d / 'config.yaml'}: not a resolved scenario")
    source = raw.get("source")
    for key in DERIVED_KEYS:
        raw.pop(key, None)
    return Scenario(raw, base_dir=d, source=source)
