"""Link models (blf_core.model.links): delay distributions and losses, seeded and checked against theory."""

import numpy as np
import pytest

from blf_core.errors import ConfigError
from blf_core.model.links import Delay, Loss, link_seeds

N = 200_000


def test_a_seed_fixes_the_sequence_and_links_differ():
    a, b = Delay("uniform:0.01,0.03", 7), Delay("uniform:0.01,0.03", 7)
    assert [a.sample() for _ in range(50)] == [b.sample() for _ in range(50)]
    s1, s2 = link_seeds(7, 2)
    x, y = Loss("bernoulli:0.5", s1), Loss("bernoulli:0.5", s2)
    assert [x.lost() for _ in range(64)] != [y.lost() for _ in range(64)]  # two links, two sequences


def test_same_seed_same_losses():
    a, b = Loss("ge:0.05,0.3", link_seeds(3, 1)[0]), Loss("ge:0.05,0.3", link_seeds(3, 1)[0])
    assert [a.lost() for _ in range(500)] == [b.lost() for _ in range(500)]


@pytest.mark.parametrize(
    "spec, mean, lo, hi",
    [
        ("fixed:0.02", 0.02, 0.02, 0.02),
        ("uniform:0.01,0.03", 0.02, 0.01, 0.03),
        ("exponential:0.01", 0.01, 0.0, np.inf),
    ],
)
def test_delay_distributions_have_their_mean_and_support(spec, mean, lo, hi):
    d = Delay(spec, 1)
    x = np.array([d.sample() for _ in range(N)])
    assert x.min() >= lo and x.max() <= hi
    assert d.mean == pytest.approx(mean)
    # 5 standard errors of the sample mean (the sequence is fixed by the seed)
    assert abs(x.mean() - mean) <= 5 * max(x.std(), 1e-12) / np.sqrt(N)


def test_normal_delay_is_truncated_at_zero():
    d = Delay("normal:0.01,0.01", 2)
    x = np.array([d.sample() for _ in range(N)])
    assert x.min() == 0.0
    assert abs(np.mean(x == 0.0) - 0.1587) < 0.005  # P(Z < -1)


def test_a_quantile_delay_draws_from_the_quantile_function_it_is_given():
    """Inverse-transform sampling: the samples' own quantiles at the given probabilities are
    the given values (a heavy tail included), and the mean is the integral of the piecewise
    linear quantile function."""
    q = [0.001, 0.002, 0.002, 0.003, 0.010, 0.040]  # at 0, 0.2, 0.4, 0.6, 0.8, 1
    d = Delay("quantiles:" + ",".join(map(str, q)), 3)
    x = np.array([d.sample() for _ in range(N)])
    assert x.min() >= 0.001 and x.max() <= 0.040
    np.testing.assert_allclose(np.quantile(x, [0.2, 0.6, 0.8, 0.9]), [0.002, 0.003, 0.010, 0.025], atol=3e-4)
    assert np.mean(x == 0.002) > 0.19  # the flat piece is an atom of probability 0.2
    assert d.mean == pytest.approx((0.0015 + 0.002 + 0.0025 + 0.0065 + 0.025) / 5)
    assert abs(x.mean() - d.mean) <= 5 * x.std() / np.sqrt(N)


MOST = Delay.MAX_QUANTILES


@pytest.mark.parametrize("count, ok", [(1, False), (2, True), (MOST, True), (MOST + 1, False)])
def test_a_quantile_delay_takes_2_to_max_values(count, ok):
    spec = "quantiles:" + ",".join(["0.01"] * count)
    if ok:
        assert Delay(spec).sample() == 0.01
    else:
        with pytest.raises(ConfigError, match="expected 2 to"):
            Delay(spec)


@pytest.mark.parametrize(
    "spec, match",
    [
        ("quantiles:0.01,0.005", r"must not decrease \(value 1 is 0.005 < 0.01\)"),
        ("quantiles:-0.01,0.005", ">= 0 s"),
        ("quantiles:0.01,nan", "finite"),
        ("quantiles:", "expected 2 to"),
    ],
)
def test_a_bad_quantile_delay_is_refused(spec, match):
    with pytest.raises(ConfigError, match=match):
        Delay(spec)


def test_bernoulli_loss_rate():
    loss = Loss("bernoulli:0.05", 4)
    x = np.array([loss.lost() for _ in range(N)])
    assert loss.rate == 0.05 and abs(x.mean() - 0.05) <= 5 * np.sqrt(0.05 * 0.95 / N)


def test_gilbert_elliott_rate_and_burst_length():
    """Stationary loss rate P / (P + R) for H = 0, K = 1, and bursts of mean length 1 / R."""
    p, r = 0.02, 0.25
    loss = Loss(f"ge:{p},{r}", 5)
    x = np.array([loss.lost() for _ in range(N)])
    assert loss.rate == pytest.approx(p / (p + r))
    assert abs(x.mean() - p / (p + r)) < 0.01
    edges = np.flatnonzero(np.diff(np.concatenate([[0], x.astype(int), [0]])))
    bursts = edges[1::2] - edges[0::2]
    assert abs(bursts.mean() - 1 / r) < 0.15 * (1 / r)
    # losses are bursty: far more consecutive pairs than independent losses at that rate give
    pairs = np.mean(x[1:] & x[:-1])
    assert pairs > 5 * x.mean() ** 2


def test_gilbert_elliott_with_partial_losses_in_both_states():
    p, r, h, k = 0.1, 0.4, 0.3, 0.9  # bad state: 70 % lost, good state: 10 % lost
    loss = Loss(f"ge:{p},{r},{h},{k}", 6)
    x = np.array([loss.lost() for _ in range(N)])
    expected = (r * (1 - k) + p * (1 - h)) / (p + r)
    assert loss.rate == pytest.approx(expected) and abs(x.mean() - expected) < 0.01


def test_no_loss_model_loses_nothing():
    assert not any(Loss("", 0).lost() for _ in range(1000)) and Loss("none").rate == 0.0


@pytest.mark.parametrize(
    "cls, spec, message",
    [
        (Delay, "uniform:0.03,0.01", "LO must not exceed HI"),
        (Delay, "fixed:-1", "values must be >= 0 s"),
        (Delay, "gamma:1,2", "unknown kind 'gamma'"),
        (Delay, "0.02", "expected KIND:VALUES"),
        (Delay, "uniform:0.01", "expected 2 comma-separated numbers"),
        (Delay, "fixed:abc", "not a number"),
        (Delay, "fixed:nan", "values must be finite"),
        (Loss, "bernoulli:1.5", "probabilities must be in [0, 1]"),
        (Loss, "ge:0,0", "P and R are both 0"),
        (Loss, "ge:0.1", "expected 2 or 3 or 4 comma-separated numbers"),
    ],
)
def test_bad_specifications_name_the_problem(cls, spec, message):
    with pytest.raises(ConfigError) as e:
        cls(spec)
    assert message in str(e.value) and repr(spec) in str(e.value), str(e.value)
