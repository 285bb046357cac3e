"""Models of an unreliable link: delay distributions and packet losses, seeded.

Used by the fault-injecting relay (``blf_sim.relay_node``) to delay, reorder and
drop consensus messages. Every model draws from its own
``numpy.random.Generator``, so a link's sequence of delays and losses is fixed by
its seed.

Specifications (strings, as ROS parameters and command-line options take them)::

    fixed:D             every message delayed D s
    uniform:LO,HI       delay uniform in [LO, HI] s
    normal:MEAN,STD     delay normal, truncated at 0 s
    exponential:MEAN    delay exponential with mean MEAN s
    quantiles:Q0,...,Qm the quantile function of a measured delay, m + 1 >= 2
                        non-decreasing values at the probabilities 0, 1/m, ..., 1:
                        a delay is Q(u) for u uniform in [0, 1], Q piecewise linear
                        through them (inverse-transform sampling of a measured
                        distribution, its tail included)

    bernoulli:P         each message lost with probability P, independently
    ge:P,R[,H,K]        Gilbert-Elliott: a two-state Markov chain, good -> bad with
                        probability P and bad -> good with R per message; a message
                        is lost with probability 1 - K in the good state (default
                        K = 1: none) and 1 - H in the bad state (default H = 0: all).
                        Stationary loss rate (R (1 - K) + P (1 - H)) / (P + R); mean
                        burst length (H = 0, K = 1) 1 / R messages.

Messages whose random delays cross arrive out of order: that is how reordering
is injected.
"""

import math

import numpy as np

from blf_core.errors import ConfigError, short_repr
from blf_core.limits import MAX_DELAY


def _numbers(spec, text, count, what):
    parts = text.split(",") if text else []
    if len(parts) not in count:
        want = " or ".join(str(c) for c in count)
        raise ConfigError(f"{what} {short_repr(spec)}: expected {want} comma-separated numbers after ':'")
    try:
        values = [float(p) for p in parts]
    except ValueError:
        raise ConfigError(f"{what} {short_repr(spec)}: not a number in {short_repr(text)}") from None
    if not all(math.isfinite(v) for v in values):
        raise ConfigError(f"{what} {short_repr(spec)}: values must be finite")
    return values


def _split(spec, what, kinds):
    if not isinstance(spec, str) or ":" not in spec:
        raise ConfigError(f"{what} {short_repr(spec)}: expected KIND:VALUES with KIND one of {', '.join(kinds)}")
    kind, text = spec.split(":", 1)
    kind = kind.strip().lower()
    if kind not in kinds:
        raise ConfigError(f"{what} {short_repr(spec)}: unknown kind {short_repr(kind)} (one of {', '.join(kinds)})")
    return kind, text.strip()


class Delay:
    """A delay distribution (s), from a specification (module docstring).

    Parameters
    ----------
    spec : str
        ``fixed:D``, ``uniform:LO,HI``, ``normal:MEAN,STD``, ``exponential:MEAN`` or
        ``quantiles:Q0,...,Qm``.
    seed : int or numpy.random.SeedSequence
        Seed of this link's generator.

    Raises
    ------
    ConfigError naming the specification and what is wrong with it.
    """

    KINDS = ("fixed", "uniform", "normal", "exponential", "quantiles")
    MAX_QUANTILES = 1001
    """The most values a ``quantiles:`` specification takes (per mille steps)."""

    def __init__(self, spec, seed=0):
        self.spec = spec
        self.kind, text = _split(spec, "delay", self.KINDS)
        if self.kind == "quantiles":
            n = range(2, self.MAX_QUANTILES + 1)
            if not 2 <= len(text.split(",")) <= self.MAX_QUANTILES:
                most = self.MAX_QUANTILES
                raise ConfigError(f"delay {short_repr(spec)}: expected 2 to {most} comma-separated numbers after ':'")
        else:
            n = {"fixed": (1,), "uniform": (2,), "normal": (2,), "exponential": (1,)}[self.kind]
        self.args = _numbers(spec, text, n, "delay")
        if any(v < 0 for v in self.args):
            raise ConfigError(f"delay {short_repr(spec)}: values must be >= 0 s")
        if any(v > MAX_DELAY for v in self.args):
            raise ConfigError(f"delay {short_repr(spec)}: values must be <= {MAX_DELAY:g} s")
        if self.kind == "uniform" and self.args[0] > self.args[1]:
            raise ConfigError(f"delay {short_repr(spec)}: LO must not exceed HI")
        if self.kind == "quantiles":
            q = np.asarray(self.args)
            if np.any(np.diff(q) < 0):
                k = int(np.argmax(np.diff(q) < 0))
                raise ConfigError(
                    f"delay {short_repr(spec)}: quantiles must not decrease (value {k + 1} is {q[k + 1]:g} < {q[k]:g})"
                )
            self._q, self._u = q, np.linspace(0.0, 1.0, q.size)
        self.rng = np.random.default_rng(seed)

    def sample(self):
        """The next delay, s (>= 0)."""
        a = self.args
        if self.kind == "fixed":
            return a[0]
        if self.kind == "uniform":
            return float(self.rng.uniform(a[0], a[1]))
        if self.kind == "normal":
            return max(0.0, float(self.rng.normal(a[0], a[1])))
        if self.kind == "quantiles":
            return float(np.interp(self.rng.random(), self._u, self._q))
        return float(self.rng.exponential(a[0])) if a[0] > 0 else 0.0

    @property
    def mean(self):
        """The distribution's mean, s (the normal one before truncation)."""
        a = self.args
        if self.kind == "quantiles":
            return float(np.mean((self._q[1:] + self._q[:-1]) / 2))
        return (a[0] + a[1]) / 2 if self.kind == "uniform" else a[0]


class Loss:
    """A packet-loss process, from a specification (module docstring).

    Parameters
    ----------
    spec : str
        ``bernoulli:P`` or ``ge:P,R[,H,K]``; empty or ``none``: nothing is lost.
    seed : int or numpy.random.SeedSequence

    Raises
    ------
    ConfigError naming the specification and what is wrong with it.
    """

    KINDS = ("bernoulli", "ge")

    def __init__(self, spec, seed=0):
        self.spec = spec
        self.rng = np.random.default_rng(seed)
        self.bad = False
        if spec in ("", "none", None):
            self.kind, self.args = "none", []
            return
        self.kind, text = _split(spec, "loss", self.KINDS)
        self.args = _numbers(spec, text, (1,) if self.kind == "bernoulli" else (2, 3, 4), "loss")
        if not all(0.0 <= v <= 1.0 for v in self.args):
            raise ConfigError(f"loss {short_repr(spec)}: probabilities must be in [0, 1]")
        if self.kind == "ge":
            p, r = self.args[:2]
            if p + r == 0:
                raise ConfigError(f"loss {short_repr(spec)}: P and R are both 0 (the chain never moves)")
            self.h = self.args[2] if len(self.args) > 2 else 0.0
            self.k = self.args[3] if len(self.args) > 3 else 1.0

    def lost(self):
        """Whether the next message is lost (advances the Gilbert-Elliott chain)."""
        if self.kind == "none":
            return False
        u = self.rng.random()
        if self.kind == "bernoulli":
            return bool(u < self.args[0])
        p, r = self.args[:2]
        if self.bad:
            self.bad = not (u < r)
        else:
            self.bad = u < p
        return bool(self.rng.random() >= (self.h if self.bad else self.k))

    @property
    def rate(self):
        """The stationary loss probability."""
        if self.kind == "none":
            return 0.0
        if self.kind == "bernoulli":
            return self.args[0]
        p, r = self.args[:2]
        return (r * (1 - self.k) + p * (1 - self.h)) / (p + r)


def link_seeds(seed, n):
    """*n* independent seeds for the links of one run from one seed (numpy SeedSequence.spawn)."""
    return np.random.SeedSequence(int(seed)).spawn(int(n))
