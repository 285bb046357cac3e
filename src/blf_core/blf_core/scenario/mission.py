"""A mission: commands with their times, checked, and what each makes of the shared plan.

A mission file (``blf-run --mission FILE``)::

    commands:
      - {at: 0.5, command: takeoff, height: 1.0, duration: 3.0}
      - {at: 4.0, command: go_to, centre: [1.0, 0.0, 1.0], speed: 0.5}     # or duration: 4.0
      - {at: 9.0, command: formation, offsets: [[1, 0, 0], [0, 1, 0], [-1, 0, 0]], duration: 3.0}
      - {at: 13.0, command: follow, path: helix, blend: 3.0}               # or waypoints / polynomial
      - {at: 40.0, command: hover, duration: 2.0}
      - {at: 43.0, command: land, duration: 4.0}
      - {at: 50.0, command: emergency}

Every command but ``emergency`` becomes a change of the plan (:class:`blf_core.model.plan.Plan`)
from its time t_s on, joined without a step (position through snap; model.plan):

takeoff    height H (m), duration T: the centre to (x, y, H) at rest, x, y where it is
hover      duration T (default 2 s): the centre comes to rest at p + v T / 2 (p, v the plan's at t_s)
go_to      centre [x, y, z], and duration T or speed V (m/s, the segment's peak speed; from a
           plan moving away or faster, a stop first: STOP_DECELERATION)
follow     path (a preset ``helix``, ``s_shape`` or the scenario's axis form, its time 0 at the
           blend's end), waypoints [[t, x, y, z], ...] (t after t_s, increasing; passed through
           with Catmull-Rom velocities, at rest at the last), or polynomial FILE (Crazyswarm's
           CSV: Duration, x^0..x^7, y^0..y^7, z^0..z^7, yaw^0..yaw^7, ending at rest); blend
           (s, default 3) joins the plan to its start; relative (default false) moves it to
           start where the centre is at t_s
formation  offsets (N rows [dx, dy, dz], m), duration T: the offsets move by the smoothstep
land       duration T, height (m, default 0): every agent to that height, the offsets' z to 0;
           refused when two agents would land closer than LANDING_SEPARATION
emergency  every agent to the plant's fallback at once (hover thrust, level attitude)

Parsing checks what a command can be checked for alone (:func:`parse`, ConfigError naming the
command and the value); what depends on the plan at t_s (a speed a segment cannot keep, two
landing points too close) is :class:`CommandRefused` from :func:`change`.
"""

import csv
from dataclasses import dataclass, field
from pathlib import Path as FilePath

import numpy as np

from blf_core.errors import BlfError, ConfigError, short_repr
from blf_core.limits import (
    LANDING_SEPARATION,
    MISSION_DURATION_RANGE,
    MISSION_MAX_COMMANDS,
    MISSION_MAX_POSITION,
    MISSION_MAX_SPEED,
)
from blf_core.model import plan as plan_mod
from blf_core.model.trajectory import Trajectory, helix, s_shape
from blf_core.scenario.config import number, read_yaml

COMMANDS = {
    "takeoff": ({"height", "duration"}, set()),
    "hover": (set(), {"duration"}),
    "go_to": ({"centre"}, {"duration", "speed"}),
    "follow": (set(), {"path", "waypoints", "polynomial", "blend", "relative"}),
    "formation": ({"offsets", "duration"}, set()),
    "land": ({"duration"}, {"height"}),
    "emergency": (set(), set()),
}
"""Each command's required and optional arguments."""
PATHS = {"helix": helix, "s_shape": s_shape}
DEFAULT_HOVER = 2.0
DEFAULT_BLEND = 3.0
POLY_COLS = 33
"""Columns of a Crazyswarm polynomial file: the duration and 8 coefficients of x, y, z and yaw."""


class CommandRefused(BlfError):
    """A command that cannot be flown from the plan it would change (or that a prediction refused)."""


@dataclass
class Command:
    """One command: its time *at* (s), its *name* and its checked arguments."""

    at: float
    name: str
    args: dict = field(default_factory=dict)

    def describe(self):
        """The command as one line, its arguments in the file's form."""
        parts = [f"{k}={_show(v)}" for k, v in self.args.items() if not k.startswith("_")]
        return f"{self.name}({', '.join(parts)}) at t = {self.at:g} s"

    def record(self):
        """The command as JSON-ready data (the run record's commands.jsonl)."""
        args = {k: _plain(v) for k, v in self.args.items() if not k.startswith("_")}
        return {"at": self.at, "command": self.name, **args}


def _show(v):
    if isinstance(v, np.ndarray):
        return short_repr(v.tolist())
    return short_repr(v)


def _plain(v):
    return v.tolist() if isinstance(v, np.ndarray) else v


# ---------------------------------------------------------------- checks of one value
def _number(v, where, lo=None, hi=None):
    f = number(v, where)
    if (lo is not None and f < lo) or (hi is not None and f > hi):
        raise ConfigError(f"{where}: must be in [{lo:g}, {hi:g}], got {f:g}")
    return f


def _position(v, where):
    return _number(v, where, -MISSION_MAX_POSITION, MISSION_MAX_POSITION)


def _duration(v, where):
    return _number(v, where, *MISSION_DURATION_RANGE)


def _point(v, where):
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        raise ConfigError(f"{where}: expected [x, y, z] (m), got {short_repr(v)}")
    return np.array([_position(x, f"{where}[{k}]") for k, x in enumerate(v)])


def _rows(v, where, n, width):
    if not isinstance(v, (list, tuple)) or not v:
        raise ConfigError(f"{where}: expected a list of rows, got {short_repr(v)}")
    if n is not None and len(v) != n:
        raise ConfigError(f"{where}: expected {n} rows (one per agent), got {len(v)}")
    if len(v) > MISSION_MAX_COMMANDS:
        raise ConfigError(f"{where}: {len(v)} rows, more than {MISSION_MAX_COMMANDS}")
    out = []
    for i, row in enumerate(v):
        if not isinstance(row, (list, tuple)) or len(row) != width:
            raise ConfigError(f"{where}[{i}]: expected {width} numbers, got {short_repr(row)}")
        out.append([_position(x, f"{where}[{i}][{k}]") for k, x in enumerate(row)])
    return np.array(out)


# ---------------------------------------------------------------- parsing
def load_mission(path, scn):
    """The commands of the mission file *path* for the scenario *scn*: read with the project's
    YAML loader (config.read_yaml), checked (:func:`parse`), and each within the horizon."""
    path = FilePath(path)
    cmds = parse(read_yaml(path, "mission file"), scn.n, path.parent, where=f"mission {path.name}")
    late = [c for c in cmds if c.at > scn.horizon]
    if late:
        raise ConfigError(
            f"mission {path.name}: {late[0].describe()} is after the run's horizon {scn.horizon:g} s "
            "(--set horizon=... flies longer)"
        )
    return cmds


def parse(data, n, base_dir=".", where="mission"):
    """The commands of a mission (its parsed YAML *data*) for a swarm of *n* agents, in the order
    they are applied (by time; the file's order among equal times). Relative files (a follow's
    polynomial) are read from *base_dir*. Raises ConfigError naming the command and the value."""
    if not isinstance(data, dict) or set(data) != {"commands"}:
        raise ConfigError(f"{where}: expected a mapping with the one key 'commands', got {short_repr(data)}")
    items = data["commands"]
    if not isinstance(items, list) or not items:
        raise ConfigError(f"{where}.commands: expected a non-empty list of commands, got {short_repr(items)}")
    if len(items) > MISSION_MAX_COMMANDS:
        raise ConfigError(f"{where}.commands: {len(items)} commands, more than {MISSION_MAX_COMMANDS}")
    cmds = [parse_command(c, n, base_dir, f"{where}.commands[{k}]") for k, c in enumerate(items)]
    return sorted(cmds, key=lambda c: c.at)


def parse_command(item, n, base_dir=".", where="command", timed=True):
    """One command (a mapping ``{at, command, ...}``; without ``at`` when not *timed*): checked."""
    if not isinstance(item, dict):
        raise ConfigError(f"{where}: expected a mapping {{at, command, ...}}, got {short_repr(item)}")
    name = item.get("command")
    if name not in COMMANDS:
        raise ConfigError(f"{where}.command: unknown command {short_repr(name)}; one of {list(COMMANDS)}")
    where = f"{where} ({name})"
    need, may = COMMANDS[name]
    args = {k: v for k, v in item.items() if k not in ("at", "command")}
    unknown = set(args) - need - may
    if unknown:
        raise ConfigError(f"{where}: unknown argument(s) {sorted(map(str, unknown))}; allowed: {sorted(need | may)}")
    missing = need - set(args)
    if missing:
        raise ConfigError(f"{where}: missing argument(s) {sorted(missing)}")
    at = _number(item.get("at"), f"{where}.at", 0.0, 1e9) if timed else 0.0
    return Command(at, name, _ARGS[name](args, n, base_dir, where))


def _takeoff(a, n, base, w):
    return {"height": _position(a["height"], f"{w}.height"), "duration": _duration(a["duration"], f"{w}.duration")}


def _hover(a, n, base, w):
    return {"duration": _duration(a.get("duration", DEFAULT_HOVER), f"{w}.duration")}


def _go_to(a, n, base, w):
    if ("duration" in a) == ("speed" in a):
        raise ConfigError(f"{w}: give exactly one of duration and speed")
    out = {"centre": _point(a["centre"], f"{w}.centre")}
    if "duration" in a:
        out["duration"] = _duration(a["duration"], f"{w}.duration")
    else:
        out["speed"] = _number(a["speed"], f"{w}.speed", 1e-3, MISSION_MAX_SPEED)
    return out


def _follow(a, n, base, w):
    kinds = [k for k in ("path", "waypoints", "polynomial") if k in a]
    if len(kinds) != 1:
        raise ConfigError(f"{w}: give exactly one of path, waypoints and polynomial, got {kinds or 'none'}")
    rel = a.get("relative", False)
    if not isinstance(rel, bool):
        raise ConfigError(f"{w}.relative: expected true or false, got {short_repr(rel)}")
    out = {"relative": rel}
    kind = kinds[0]
    if kind == "path":
        out["path"], out["_path"] = a["path"], _path(a["path"], f"{w}.path")
        out["blend"] = _duration(a.get("blend", DEFAULT_BLEND), f"{w}.blend")
    elif kind == "waypoints":
        if "blend" in a:
            raise ConfigError(f"{w}.blend: waypoints carry their own times (the first is the join)")
        wp = _rows(a["waypoints"], f"{w}.waypoints", None, 4)
        dt = np.diff(np.concatenate([[0.0], wp[:, 0]]))
        if np.any(dt < MISSION_DURATION_RANGE[0]) or wp[-1, 0] > MISSION_DURATION_RANGE[1]:
            k = int(np.argmin(dt))
            raise ConfigError(
                f"{w}.waypoints: times must increase from 0 by at least {MISSION_DURATION_RANGE[0]:g} s and end "
                f"by {MISSION_DURATION_RANGE[1]:g} s (waypoint {k} at {wp[k, 0]:g} s)"
            )
        out["waypoints"] = wp
    else:
        poly = a["polynomial"]
        out["blend"] = _duration(a.get("blend", DEFAULT_BLEND), f"{w}.blend")
        if isinstance(poly, (list, tuple)):  # the rows themselves (a PlanUpdate message, the Python API)
            out["polynomial"] = [list(r) for r in poly] if all(isinstance(r, (list, tuple)) for r in poly) else poly
            out["_pieces"] = polynomial_pieces(poly, f"{w}.polynomial", "its rows")
        else:
            out["polynomial"] = str(poly)
            out["_pieces"] = read_polynomial(FilePath(base) / str(poly), f"{w}.polynomial")
    return out


def _path(p, where):
    """A path (a preset's shared path, or the axis form) as (c, v, sines) of model.trajectory."""
    if isinstance(p, str):
        if p not in PATHS:
            raise ConfigError(f"{where}: unknown path {short_repr(p)}; presets {sorted(PATHS)} or a mapping of axes")
        p = PATHS[p]()["path"]
    tr = Trajectory({"path": p}, 1, where=where.removesuffix(".path"))  # Trajectory adds ".path"
    if np.any(np.abs(tr.c) > MISSION_MAX_POSITION):
        raise ConfigError(f"{where}: an offset beyond {MISSION_MAX_POSITION:g} m")
    return {"c": tr.c, "v": tr.v, "sines": tr.sines}


def _formation(a, n, base, w):
    return {"offsets": _rows(a["offsets"], f"{w}.offsets", n, 3), "duration": _duration(a["duration"], f"{w}.duration")}


def _land(a, n, base, w):
    return {
        "duration": _duration(a["duration"], f"{w}.duration"),
        "height": _position(a.get("height", 0.0), f"{w}.height"),
    }


def _emergency(a, n, base, w):
    return {}


_ARGS = {
    "takeoff": _takeoff,
    "hover": _hover,
    "go_to": _go_to,
    "follow": _follow,
    "formation": _formation,
    "land": _land,
    "emergency": _emergency,
}


def read_polynomial(path, where):
    """A Crazyswarm polynomial trajectory file (CSV: Duration, x^0..x^7, y^0..y^7, z^0..z^7,
    yaw^0..yaw^7; a header row is skipped) as :func:`polynomial_pieces`."""
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{where}: cannot read {path}: {exc.strerror if isinstance(exc, OSError) else exc}") from None
    rows = [r for r in csv.reader(text.splitlines()) if r and any(c.strip() for c in r)]
    if rows and not _is_number(rows[0][0]):
        rows = rows[1:]  # the header
    for k, r in enumerate(rows):
        if len(r) != POLY_COLS or not all(_is_number(c) for c in r):
            raise ConfigError(f"{where}: {path} piece {k}: expected {POLY_COLS} numbers, got {short_repr(r)}")
    return polynomial_pieces([[float(c) for c in r] for r in rows], where, str(path))


def polynomial_pieces(rows, where, what):
    """Crazyswarm polynomial rows (33 numbers each: the duration and 8 coefficients in tau = t - the
    piece's start of x, y, z and yaw) as (durations (K,), coefficients (K, 8, 3) of x y z).
    Checked: 33 finite numbers a row, durations in range, yaw all zero (the plan's yaw is the
    scenario's), position, velocity and acceleration continuous at every junction (what the laws
    use), at rest at the end. *what* names the source in messages."""
    if not isinstance(rows, (list, tuple)) or not rows or len(rows) > MISSION_MAX_COMMANDS:
        n = len(rows) if isinstance(rows, (list, tuple)) else short_repr(rows)
        raise ConfigError(f"{where}: {what} holds {n} pieces (1 to {MISSION_MAX_COMMANDS})")
    for k, r in enumerate(rows):
        ok = isinstance(r, (list, tuple)) and len(r) == POLY_COLS
        if not ok or not all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in r):
            raise ConfigError(f"{where}: {what} piece {k}: expected {POLY_COLS} numbers, got {short_repr(r)}")
    a = np.array(rows, dtype=float)
    if not np.all(np.isfinite(a)):
        raise ConfigError(f"{where}: {what}: a number that is not finite")
    T = a[:, 0]
    lo, hi = MISSION_DURATION_RANGE
    if np.any(T < lo / 10) or T.sum() > hi:
        raise ConfigError(
            f"{where}: {what}: piece durations must be at least {lo / 10:g} s, their sum at most {hi:g} s"
        )
    if np.any(a[:, 25:33] != 0.0):
        raise ConfigError(f"{where}: {what}: yaw coefficients must be 0 (the plan's yaw is the scenario's)")
    coeffs = a[:, 1:25].reshape(-1, 3, 8).transpose(0, 2, 1)  # (K, 8, 3): coefficient k of x, y, z
    _check_polynomial(T, coeffs, f"{where}: {what}")
    return T, coeffs


def polynomial_rows(pieces):
    """The Crazyswarm rows (lists of 33 numbers) of :func:`polynomial_pieces`' result, yaw 0."""
    T, coeffs = pieces
    xyz = coeffs.transpose(0, 2, 1).reshape(len(T), 24)
    return [[float(t)] + [float(v) for v in row] + [0.0] * 8 for t, row in zip(T, xyz)]


def _is_number(c):
    try:
        float(c)
    except ValueError:
        return False
    return True


def _check_polynomial(T, coeffs, where):
    names = ("position", "velocity", "acceleration")
    for k in range(len(T) - 1):
        # position, velocity, acceleration at the end of piece k and the start of piece k + 1 (in tau)
        a, b = plan_mod.poly_derivs(coeffs[k], T[k], 1.0, 2), plan_mod.poly_derivs(coeffs[k + 1], 0.0, 1.0, 2)
        for m in range(3):
            gap = float(np.max(np.abs(a[m] - b[m])))
            if gap > 1e-3 * (1.0 + float(np.max(np.abs(a[m])))):
                raise ConfigError(f"{where}: the {names[m]} jumps by {gap:.3g} between pieces {k} and {k + 1}")
    end = plan_mod.poly_derivs(coeffs[-1], T[-1], 1.0, 2)
    if np.max(np.abs(end[1])) > 1e-3 or np.max(np.abs(end[2])) > 1e-2:
        raise ConfigError(
            f"{where}: the trajectory ends moving (velocity {end[1].round(4).tolist()} m/s, acceleration "
            f"{end[2].round(4).tolist()} m/s^2): the plan holds its end at rest, so the file must end at rest"
        )


# ---------------------------------------------------------------- what a command makes of the plan
@dataclass
class Change:
    """A command's change of the plan from *ts*: new centre pieces and/or an offset blend, and
    *ends* (s), when what it asks for is reached (the prediction flies until then and a margin
    beyond)."""

    ts: float
    centre: list = None
    blend: object = None
    ends: float = 0.0


def change(cmd, plan, ts, duration=None, ids=None):
    """What *cmd* makes of *plan* from *ts* on (a :class:`Change`; None for ``emergency``);
    *duration* replaces the command's own (a refusal's suggestion is found this way); *ids* name
    the agents in messages (default 1..N). Raises CommandRefused when the command cannot be
    flown from the plan at *ts*."""
    if cmd.name == "emergency":
        return None
    a = dict(cmd.args)
    if duration is not None:
        for k in ("duration", "blend"):
            if k in a:
                a[k] = duration
        if "speed" in a:
            a.pop("speed")
            a["duration"] = duration
    d0 = plan.centre_derivs(ts)
    a["_ids"] = list(range(1, plan.n + 1)) if ids is None else list(ids)
    return _CHANGES[cmd.name](a, plan, ts, d0, cmd)


def _rest(p):
    d = np.zeros((plan_mod.ORDER + 1, 3))
    d[0] = p
    return d


def _segment_to_rest(ts, T, d0, goal):
    return [plan_mod.Poly(ts, T, plan_mod.hermite(d0, _rest(goal), T)), plan_mod.Hold(ts + T, goal)]


def _c_takeoff(a, plan, ts, d0, cmd):
    goal = np.array([d0[0, 0], d0[0, 1], a["height"]])
    return Change(ts, _segment_to_rest(ts, a["duration"], d0, goal), ends=ts + a["duration"])


def _c_hover(a, plan, ts, d0, cmd):
    T = a["duration"]
    return Change(ts, _segment_to_rest(ts, T, d0, d0[0] + d0[1] * T / 2), ends=ts + T)


def _c_go_to(a, plan, ts, d0, cmd):
    goal = a["centre"]
    if "duration" in a:
        T = a["duration"]
        return Change(ts, _segment_to_rest(ts, T, d0, goal), ends=ts + T)
    V = a["speed"]
    pieces = _at_speed(ts, d0, goal, V)
    if pieces is None:  # moving away or too fast: come to rest first, then go at the speed
        stop = max(MISSION_DURATION_RANGE[0], 2.0 * float(np.linalg.norm(d0[1])) / STOP_DECELERATION)
        rest = d0[0] + d0[1] * stop / 2
        pieces = _segment_to_rest(ts, stop, d0, rest)[:1]
        second = _at_speed(ts + stop, _rest(rest), goal, V)
        pieces = None if second is None else pieces + second
    if pieces is None:
        raise CommandRefused(
            f"no segment up to {MISSION_DURATION_RANGE[1]:g} s reaches {goal.tolist()} at most {V:g} m/s "
            f"from the plan's velocity {d0[1].round(3).tolist()} m/s"
        )
    return Change(ts, pieces, ends=pieces[-1].t0)


STOP_DECELERATION = 1.0
"""m/s^2: the mean deceleration of the stop a go_to at a speed makes first when one segment from
the plan's velocity cannot keep the speed (it would overshoot, or starts faster)."""


def _at_speed(ts, d0, goal, V):
    """A segment from *d0* to rest at *goal* whose speed stays at most max(V, |v0|) (the start's
    speed may be above V only while it falls), and its hold; None if no duration keeps it."""
    v0 = float(np.linalg.norm(d0[1]))
    limit = max(V, v0)
    dist = float(np.linalg.norm(goal - d0[0]))
    T = max(MISSION_DURATION_RANGE[0], plan_mod.PEAK_RATE * dist / V)
    s = np.linspace(0.0, 1.0, 201)
    for _ in range(40):
        pieces = _segment_to_rest(ts, T, d0, goal)
        speed = np.array([np.linalg.norm(pieces[0].derivs(ts + x * T, 1)[1]) for x in s])
        if speed.max() <= limit * (1 + 1e-9) and (v0 <= V or np.all(np.diff(speed[speed > V]) <= 1e-12)):
            return pieces
        T *= 1.1
        if T > MISSION_DURATION_RANGE[1]:
            break
    return None


def _c_follow(a, plan, ts, d0, cmd):
    if "waypoints" in a:
        return _waypoints(a["waypoints"], ts, d0, a["relative"])
    B = a["blend"]
    if "path" in a:
        p = a["_path"]
        origin = d0[0] - plan_mod.Path(0.0, p["c"], p["v"], p["sines"]).derivs(0.0, 0)[0] if a["relative"] else 0.0
        path = plan_mod.Path(ts + B, p["c"], p["v"], p["sines"], origin)
        join = plan_mod.Poly(ts, B, plan_mod.hermite(d0, path.derivs(ts + B), B))
        return Change(ts, [join, path], ends=ts + B)
    T, coeffs = a["_pieces"]
    origin = d0[0] - coeffs[0, 0] if a["relative"] else np.zeros(3)
    t0 = ts + B
    pieces = []
    for Tk, ck in zip(T, coeffs):
        c = ck * (Tk ** np.arange(ck.shape[0]))[:, None]  # coefficients in s = tau / Tk
        c[0] = c[0] + origin
        pieces.append(plan_mod.Poly(t0, Tk, c))
        t0 += Tk
    first = pieces[0].derivs(ts + B)
    join = plan_mod.Poly(ts, B, plan_mod.hermite(d0, first, B))
    end = pieces[-1].derivs(t0, 0)[0]
    return Change(ts, [join] + pieces + [plan_mod.Hold(t0, end)], ends=t0)


def _waypoints(wp, ts, d0, relative):
    t = ts + wp[:, 0]
    p = wp[:, 1:4] + (d0[0] if relative else 0.0)
    times = np.concatenate([[ts], t])
    pts = np.vstack([d0[0], p])
    states = [d0]
    for k in range(1, len(times)):
        s = _rest(pts[k])
        if k < len(times) - 1:
            s[1] = (pts[k + 1] - pts[k - 1]) / (times[k + 1] - times[k - 1])  # Catmull-Rom
        states.append(s)
    gaps = np.diff(times)
    pieces = [plan_mod.Poly(times[k], g, plan_mod.hermite(states[k], states[k + 1], g)) for k, g in enumerate(gaps)]
    return Change(ts, pieces + [plan_mod.Hold(times[-1], pts[-1])], ends=float(times[-1]))


def _c_formation(a, plan, ts, d0, cmd):
    o0 = plan.offset_derivs(ts, 0)[0]
    return Change(ts, blend=plan_mod.OffsetBlend(ts, a["duration"], o0, a["offsets"]), ends=ts + a["duration"])


def _c_land(a, plan, ts, d0, cmd):
    o0 = plan.offset_derivs(ts, 0)[0]
    xy = o0[:, :2]
    n = len(xy)
    for i in range(n):
        for j in range(i + 1, n):
            d = float(np.linalg.norm(xy[i] - xy[j]))
            if d < LANDING_SEPARATION:
                raise CommandRefused(
                    f"agents {a['_ids'][i]} and {a['_ids'][j]} would land {d:.3g} m apart, less than "
                    f"{LANDING_SEPARATION:g} m: their offsets differ by {(o0[i] - o0[j]).round(3).tolist()}; "
                    "spread the formation in x, y first (formation)"
                )
    o1 = o0.copy()
    o1[:, 2] = 0.0
    T = a["duration"]
    goal = np.array([d0[0, 0], d0[0, 1], a["height"]])
    return Change(ts, _segment_to_rest(ts, T, d0, goal), blend=plan_mod.OffsetBlend(ts, T, o0, o1), ends=ts + T)


_CHANGES = {
    "takeoff": _c_takeoff,
    "hover": _c_hover,
    "go_to": _c_go_to,
    "follow": _c_follow,
    "formation": _c_formation,
    "land": _c_land,
}


def apply(plan, ch):
    """Make *ch* (a :class:`Change`) the plan's newest version; returns its number."""
    return plan.replace(ch.ts, ch.centre, ch.blend)
