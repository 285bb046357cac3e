"""Typed exceptions of blf_core. Every message names the quantity and its value."""

import argparse


def short_repr(v, limit=80):
    """repr of *v* for an error line, cut to *limit* characters (a bad value can be huge)."""
    r = repr(v)
    return r if len(r) <= limit else r[: limit - 15] + f"... ({len(r)} chars)"


MAX_MESSAGE = 600
"""Longest error message, characters: a refusal names the value, it does not echo it whole."""


def one_line(text, limit=MAX_MESSAGE):
    """*text* as one printable line: line breaks and other control or format characters (which a
    user's value may hold) escaped, cut to *limit* characters."""
    s = "".join(c if c.isprintable() or c == " " else c.encode("unicode_escape").decode("ascii") for c in text)
    return s if len(s) <= limit else s[: limit - 20] + f"... ({len(s)} chars)"


class ArgumentParser(argparse.ArgumentParser):
    """argparse's parser whose usage errors are one line too (:func:`one_line`): argparse quotes
    the value it refuses, which may be huge or hold line breaks."""

    def error(self, message):
        super().error(one_line(message, MAX_MESSAGE // 2))


class BlfError(Exception):
    """Base class: an error a user can act on, printed as one line (:func:`one_line`), no traceback."""

    def __str__(self):
        return one_line(super().__str__())


class ConfigError(BlfError):
    """A scenario, topology or parameter is malformed or out of range."""


class GraphError(ConfigError):
    """The topology is not a connected undirected weighted graph with consistent ids."""


class RunStopped(BlfError):
    """A run was stopped before its horizon; the record kept so far is valid."""

    def __init__(self, message, step=None, t=None):
        super().__init__(message)
        self.step = step
        self.t = t


class BarrierViolation(RunStopped):
    """A barrier margin (a_b, a_e, a_b5, or a distributed estimate) reached zero."""


class NumericalFault(RunStopped):
    """Non-finite state, singular attitude, thrust <= 0 or a singular matrix."""


SWARM_LOST = "swarm lost"
"""How the stop reason of a run that lost its swarm begins (:class:`SwarmLost`)."""
EXIT_LOST = 3
"""Exit status of blf-run, blf-launch and the simulator node when the run lost its swarm."""


class SwarmLost(RunStopped):
    """Fewer agents than ``timing.min_agents`` were heard from (every other one killed or silent)."""
